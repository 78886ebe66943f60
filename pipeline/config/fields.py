"""The option-field helper every group of the option tree declares its leaves with."""

from __future__ import annotations

from dataclasses import field

from pipeline.config.algorithms import ALL


def _opt(default, help: str, *, choices=None, algos=ALL, lo=None, hi=None, lo_open=False,
         hi_open=False):
    """A documented leaf: ``algos`` it applies to, ``choices`` or a range [lo, hi]."""
    meta = {"help": help, "choices": choices, "algos": tuple(algos), "lo": lo, "hi": hi,
            "lo_open": lo_open, "hi_open": hi_open}
    return field(default=default, metadata=meta)
