"""mindagger `collectors` package: agent nodes and the MinDagger dataset (seed 000 §3).

Public API:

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

from collectors.dataset import (ImitationBuffer, ImitationRecord, make_dataset, save_dataset,
                                 write_filter_of)
from collectors.store import DatasetStateError
from collectors.filters import DisagreementFilter, EntropyFilter, KeepAll, WriteFilter
from collectors.nodes import AgentNodeError, AgentNodes, make_agent_nodes, node_seeds
from collectors.policy import MixturePolicy
from collectors.schedules import (DaggerSchedule, DeepActiveSchedule, ExpertSchedule,
                                  LearnerSchedule, MinDaggerSchedule, Schedule, make_schedule)

#: Write filters by part name (the algorithm table of :mod:`pipeline.config.algorithms` names them).
WRITE_FILTERS = {"disagreement": DisagreementFilter, "all": KeepAll, "entropy": EntropyFilter}


def make_parts(schedule: str, write_filter: str, *, margin: float = 0.0,
               agreeing: float = 0.0, seed: int = 0, **schedule_kwargs) -> tuple[Schedule, WriteFilter]:
    """A schedule and a write filter by part name, sized for the same node slots.

    ``schedule`` is one of :data:`collectors.schedules.SCHEDULES` (``"alpha-decay"``: MinDagger's
    alpha = decay^t, ``"beta-decay"``: DAgger, ``"expert"``: pi_t always drives,
    ``"entropy-gate"``: Deep Active DAgger, ``"learner"``: the learner alone);
    ``write_filter`` one of :data:`WRITE_FILTERS`. ``schedule_kwargs`` go to the schedule;
    the entropy filter uses the schedule's ``threshold`` (or ``threshold=``, default 0.9);
    ``margin``, ``agreeing`` and ``seed`` go to the disagreement filter
    (:class:`DisagreementFilter`).
    """
    schedule_part = make_schedule(schedule, **schedule_kwargs)
    try:
        cls = WRITE_FILTERS[write_filter]
    except KeyError:
        raise ValueError(f"write filter {write_filter!r} is unknown; use one of "
                         f"{sorted(WRITE_FILTERS)}") from None
    if cls is EntropyFilter:
        threshold = getattr(schedule_part, "threshold", schedule_kwargs.get("threshold", 0.9))
        return schedule_part, EntropyFilter(threshold, max_nodes=schedule_part.max_nodes)
    if cls is DisagreementFilter:
        return schedule_part, cls(margin, max_nodes=schedule_part.max_nodes,
                                  agreeing=agreeing, seed=seed)
    if margin or agreeing:
        raise ValueError(f"margin={margin}, agreeing={agreeing} apply to the 'disagreement' filter only, not to "
                         f"{write_filter!r}")
    return schedule_part, cls(max_nodes=schedule_part.max_nodes)


__all__ = ["AgentNodeError", "AgentNodes", "DaggerSchedule", "DatasetStateError", "DeepActiveSchedule",
           "DisagreementFilter", "EntropyFilter", "ExpertSchedule", "ImitationBuffer", "ImitationRecord", "KeepAll",
           "LearnerSchedule", "MinDaggerSchedule", "MixturePolicy", "Schedule", "WriteFilter", "make_parts", "WRITE_FILTERS",
           "make_agent_nodes", "make_dataset", "make_schedule", "node_seeds", "save_dataset",
           "write_filter_of"]
