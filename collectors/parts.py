"""A (schedule, write filter) pair by part name: the parts seed 000 §5's algorithms combine
(:data:`pipeline.config.algorithms.ALGORITHMS` names them per row)."""

from collectors.filters import DisagreementFilter, EntropyFilter, KeepAll, WriteFilter
from collectors.schedules import Schedule, make_schedule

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
