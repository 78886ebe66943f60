"""The families and their loops: :func:`train` runs a run with its algorithm's family loop."""

from __future__ import annotations

import importlib

from pipeline.algorithms import algorithm

#: family -> the module whose ``train(run)`` is that family's one loop.
FAMILIES = {"imitation": "pipeline.imitation", "rl": "pipeline.rl"}


def train(run) -> dict:
    """Train ``run`` (a :class:`~pipeline.rundir.RunDir`) until its budget is spent; the last
    metrics row."""
    from pipeline.safety import stops_on_full_disk

    loop = importlib.import_module(FAMILIES[algorithm(run.config.algo).family])
    with stops_on_full_disk(run.path):  # one line naming the run directory, not a traceback
        return loop.train(run)
