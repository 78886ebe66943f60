"""mindagger `pipeline` package: one option tree, one run harness, one loop per family, the CLI.

Public API (imported lazily, so ``import pipeline`` stays light):

* :func:`make_config` — an algorithm's options with overrides, checked
  (:mod:`pipeline.config.resolve`);
* :data:`ALGORITHMS` — the table of algorithms and their parts (:mod:`pipeline.config.algorithms`);
* :func:`train` — train a :class:`RunDir` with its family's loop (:mod:`pipeline.loops.train`);
* :func:`load_agent` — drive with a trained run (:mod:`pipeline.eval.agent`);
* :class:`RunDir` — a run directory: create, resume, read (:mod:`pipeline.runs.rundir`);
* :func:`evaluate_run` — a trained run evaluated again from its files (:mod:`pipeline.eval.trained`);
* :func:`evaluate` — any policy (a callable, a Stable-Baselines3 model, an ``imitation`` policy,
  a run directory) scored on a preset's held-out world as ``pipeline eval`` scores a run
  (:mod:`pipeline.interop.scoring`);
* :func:`make_env` — an algorithm's training world as a TorchRL env, as one agent node drives it
  (:mod:`pipeline.interop.presets`; the Gymnasium ids take ``algo=`` for the same world).

The stages live in sub-packages (``config``, ``build``, ``runs``, ``eval``, ``interop``,
``loops``, ``studies``, ``worlds``, ``reporting``; docs/architecture.md). The module paths of 0.1.0
(``pipeline.rundir``, ``pipeline.evaluation``, ...) still import, with a DeprecationWarning
naming the new path, until 0.3.0: :data:`MOVED` maps each to its new home.
"""

import importlib
import importlib.abc
import importlib.util
import sys
import warnings

__all__ = ["ALGORITHMS", "RunDir", "evaluate", "evaluate_run", "load_agent", "make_config",
           "make_env", "train"]

_HOMES = {"ALGORITHMS": "pipeline.config.algorithms", "load_agent": "pipeline.eval.agent",
          "make_config": "pipeline.config.resolve", "train": "pipeline.loops.train",
          "RunDir": "pipeline.runs.rundir", "evaluate_run": "pipeline.eval.trained",
          "evaluate": "pipeline.interop.scoring", "make_env": "pipeline.interop.presets"}

#: 0.1.0 module path -> where it lives now.
MOVED = {
    "pipeline.algorithms": "pipeline.config.algorithms", "pipeline.options": "pipeline.config.options",
    "pipeline.options_wire": "pipeline.config.options_wire", "pipeline.checks": "pipeline.config.validate",
    "pipeline.errors": "pipeline.config.errors", "pipeline.parts": "pipeline.build.parts",
    "pipeline.augment": "pipeline.build.augment", "pipeline.parts_wire": "pipeline.worlds.buzzwire.parts",
    "pipeline.rundir": "pipeline.runs.rundir", "pipeline.safety": "pipeline.runs.safety",
    "pipeline.evaluation": "pipeline.eval.session", "pipeline.evaluator": "pipeline.eval.process",
    "pipeline.agent": "pipeline.eval.agent", "pipeline.weights": "pipeline.eval.weights",
    "pipeline.trained": "pipeline.eval.trained", "pipeline.harness": "pipeline.loops.harness",
    "pipeline.imitation": "pipeline.loops.imitation", "pipeline.rl": "pipeline.loops.rl",
    "pipeline.learners": "pipeline.loops.learners", "pipeline.families": "pipeline.loops.train",
    "pipeline.compare": "pipeline.studies.compare", "pipeline.compare_target": "pipeline.studies.compare_target",
    "pipeline.robustness": "pipeline.studies.robustness", "pipeline.fenet": "pipeline.worlds.buzzwire.fenet",
}


def __getattr__(name):
    if name in _HOMES:
        return getattr(importlib.import_module(_HOMES[name]), name)
    raise AttributeError(f"module 'pipeline' has no attribute {name!r}")


class _Moved(importlib.abc.MetaPathFinder, importlib.abc.Loader):
    """Imports a 0.1.0 module path as its new module (the same object), with a warning."""

    def find_spec(self, fullname, path=None, target=None):
        if fullname in MOVED:
            return importlib.util.spec_from_loader(fullname, self)
        return None

    def create_module(self, spec):
        warnings.warn(f"{spec.name} moved to {MOVED[spec.name]}; import it from there (the old "
                      "path goes in 0.3.0)", DeprecationWarning, stacklevel=3)
        return importlib.import_module(MOVED[spec.name])

    def exec_module(self, module):
        pass


if not any(isinstance(f, _Moved) for f in sys.meta_path):
    sys.meta_path.append(_Moved())
