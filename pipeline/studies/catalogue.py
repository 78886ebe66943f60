"""Every study ``make study NAME=...`` knows, by name (one module of specs per seed paper)."""

from __future__ import annotations

from pipeline.config.errors import ConfigError
from pipeline.studies import seed000

CATALOGUE = {s.name: s for s in (seed000.STATIC, seed000.RANDOM)}


def study_spec(name: str):
    """The study called ``name``; an error listing the known ones otherwise."""
    try:
        return CATALOGUE[name]
    except KeyError:
        raise ConfigError(f"study {name!r} is unknown; use one of {', '.join(CATALOGUE)} "
                          "(make study NAME=seed000-static)") from None
