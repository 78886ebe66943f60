"""mindagger `pipeline` package: one option tree, one run harness, one loop per family, the CLI.

Public API (imported lazily, so ``import pipeline`` stays light):

* :func:`make_config` — an algorithm's options with overrides, checked (:mod:`pipeline.options`);
* :data:`ALGORITHMS` — the table of algorithms and their parts (:mod:`pipeline.algorithms`);
* :func:`train` — train a :class:`~pipeline.rundir.RunDir` with its family's loop;
* :func:`load_agent` — drive with a trained run (:mod:`pipeline.agent`);
* :class:`RunDir` — a run directory: create, resume, read (:mod:`pipeline.rundir`).
"""

__all__ = ["ALGORITHMS", "RunDir", "load_agent", "make_config", "train"]

_HOMES = {"ALGORITHMS": "pipeline.algorithms", "load_agent": "pipeline.agent",
          "make_config": "pipeline.config", "train": "pipeline.families", "RunDir": "pipeline.rundir"}


def __getattr__(name):
    if name in _HOMES:
        import importlib

        return getattr(importlib.import_module(_HOMES[name]), name)
    raise AttributeError(f"module 'pipeline' has no attribute {name!r}")
