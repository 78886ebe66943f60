"""mindagger `collectors` package: agent nodes and the MinDagger dataset (seed 000 §3).

Public API:

* :class:`MixturePolicy` — α·π_t + (1 − α)·π_n as a TensorDict module;
* schedules — :class:`MinDaggerSchedule`, :class:`DaggerSchedule`, :class:`ExpertSchedule`,
  :class:`DeepActiveSchedule`, :func:`make_schedule`;
* write-path filters — :class:`DisagreementFilter`, :class:`KeepAll`, :class:`EntropyFilter`;
* the dataset — :func:`make_dataset`, :func:`save_dataset`, :class:`ImitationBuffer`,
  :class:`ImitationRecord`;
* agent nodes — :class:`AgentNodes` / :func:`make_agent_nodes`, :class:`AgentNodeError`;
* :func:`algorithm_parts` — the (schedule, filter) pair of each algorithm of seed 000 §5.
"""

from collectors.dataset import (ImitationBuffer, ImitationRecord, make_dataset, save_dataset,
                                 write_filter_of)
from collectors.filters import DisagreementFilter, EntropyFilter, KeepAll, WriteFilter
from collectors.nodes import AgentNodeError, AgentNodes, make_agent_nodes, node_seeds
from collectors.policy import MixturePolicy
from collectors.schedules import (DaggerSchedule, DeepActiveSchedule, ExpertSchedule,
                                  MinDaggerSchedule, Schedule, make_schedule)

_FILTERS = {"mindagger": DisagreementFilter, "expert_mindagger": DisagreementFilter,
            "dagger": KeepAll, "deep_active_dagger": EntropyFilter}


def algorithm_parts(name: str, **schedule_kwargs) -> tuple[Schedule, WriteFilter]:
    """The schedule and write filter of an algorithm of seed 000 §5.

    ``name`` is one of ``"mindagger"``, ``"expert_mindagger"``, ``"dagger"``,
    ``"deep_active_dagger"``; ``schedule_kwargs`` go to the schedule (for Deep Active DAgger
    the filter uses the same ``threshold``).
    """
    schedule = make_schedule(name, **schedule_kwargs)
    cls = _FILTERS[name]
    if cls is EntropyFilter:
        return schedule, EntropyFilter(schedule.threshold, max_nodes=schedule.max_nodes)
    return schedule, cls(max_nodes=schedule.max_nodes)


__all__ = ["AgentNodeError", "AgentNodes", "DaggerSchedule", "DeepActiveSchedule",
           "DisagreementFilter", "EntropyFilter", "ExpertSchedule", "ImitationBuffer", "ImitationRecord", "KeepAll",
           "MinDaggerSchedule", "MixturePolicy", "Schedule", "WriteFilter", "algorithm_parts",
           "make_agent_nodes", "make_dataset", "make_schedule", "node_seeds", "save_dataset",
           "write_filter_of"]
