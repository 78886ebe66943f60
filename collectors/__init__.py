"""mindagger `collectors` package: agent nodes and the MinDagger dataset (seed 000 §3).

Public API (imported lazily, so ``import collectors.start`` stays torch-free):

* :class:`MixturePolicy` — α·π_t + (1 − α)·π_n as a TensorDict module;
* schedules — :class:`MinDaggerSchedule`, :class:`DaggerSchedule`, :class:`ExpertSchedule`,
  :class:`DeepActiveSchedule`, :class:`LearnerSchedule` (α ≡ 0, for evaluation),
  :func:`make_schedule`;
* write-path filters — :class:`DisagreementFilter`, :class:`KeepAll`, :class:`EntropyFilter`;
* the dataset — :func:`make_dataset`, :func:`save_dataset`, :class:`ImitationBuffer`,
  :class:`ImitationRecord`, :class:`DatasetStateError` (a missing or damaged saved state);
* agent nodes — :class:`AgentNodes` / :func:`make_agent_nodes`, :class:`AgentNodeError`;
* :func:`make_parts` — a (schedule, write filter) pair by part name (seed 000 §5's algorithms
  are rows of :data:`pipeline.config.algorithms.ALGORITHMS` naming them).
"""

import importlib

#: Each public name -> the module that defines it.
_HOMES = {
    **dict.fromkeys(("ImitationBuffer", "ImitationRecord", "make_dataset", "save_dataset",
                     "write_filter_of"), "collectors.dataset"),
    "DatasetStateError": "collectors.store",
    **dict.fromkeys(("DisagreementFilter", "EntropyFilter", "KeepAll", "WriteFilter"),
                    "collectors.filters"),
    **dict.fromkeys(("AgentNodeError", "AgentNodes", "make_agent_nodes", "node_seeds"),
                    "collectors.nodes"),
    "MixturePolicy": "collectors.policy",
    **dict.fromkeys(("DaggerSchedule", "DeepActiveSchedule", "ExpertSchedule", "LearnerSchedule",
                     "MinDaggerSchedule", "Schedule", "make_schedule"), "collectors.schedules"),
    **dict.fromkeys(("WRITE_FILTERS", "make_parts"), "collectors.parts"),
}
__all__ = sorted(_HOMES)


def __getattr__(name):
    if name in _HOMES:
        return getattr(importlib.import_module(_HOMES[name]), name)
    raise AttributeError(f"module 'collectors' has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(_HOMES))
