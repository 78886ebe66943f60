"""The families and their loops: :func:`train` runs a run with its algorithm's family loop."""

from __future__ import annotations

from pipeline.config.algorithms import algorithm
from pipeline.loops import imitation, rl
from pipeline.runs.safety import stops_on_full_disk

#: family -> its one loop, ``train(run) -> the last metrics row``.
LOOPS = {"imitation": imitation.train, "rl": rl.train}


def train(run) -> dict:
    """Train ``run`` (a :class:`~pipeline.runs.rundir.RunDir`) until its budget is spent; the last
    metrics row."""
    loop = LOOPS[algorithm(run.config.algo).family]
    with stops_on_full_disk(run.path):  # one line naming the run directory, not a traceback
        return loop(run)
