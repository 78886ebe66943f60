"""Control schedules: who drives the agent, π_t (the training policy) or the learner π_n.

One small interface for the four algorithms of seed 000 §5:

* :meth:`Schedule.start_run` is called by :class:`~collectors.policy.MixturePolicy` when a
  node begins a run (an episode on one maze). It returns the run index ``t`` on that node and
  the control value for the run (α or β), and advances the node's counter.
* :meth:`Schedule.expert_mask` decides per step, for a batch of states, whether π_t's action is
  executed (``True``) or the learner's (``False``).
* :meth:`Schedule.state_dict` / :meth:`Schedule.load_state_dict` checkpoint the per-node run
  counters, so α keeps decaying from where it was after a restore.

The counters live in a shared-memory tensor (one slot per node): the copies of a schedule
held by collector worker processes update the same slots, and the main process reads them.
Each node writes only its own slot, so no lock is needed.
"""

from __future__ import annotations

import math

import torch

DEFAULT_MAX_NODES = 64


def policy_entropy(probs: torch.Tensor) -> torch.Tensor:
    """Entropy ``H = -Σ p log p`` in nats over the last dimension (0·log 0 counts as 0)."""
    return -(probs * torch.log(probs.clamp_min(1e-12))).sum(-1)


class Schedule:
    """Base class: per-node run counters plus a per-step control rule.

    Args:
        max_nodes: number of node slots in the shared run counter. Node ids must be in
            ``[0, max_nodes)``; raise it for more agent nodes than the default 64.
    """

    #: Short name used by :func:`make_schedule` and in logs.
    name = "schedule"
    #: Where the nodes count their runs instead of :attr:`runs` (nodes on other machines share
    #: no memory: :class:`collectors.ray_nodes.RemoteRuns`); ``None``: the shared tensor.
    counter = None

    def __init__(self, max_nodes: int = DEFAULT_MAX_NODES):
        if int(max_nodes) < 1:
            raise ValueError(f"max_nodes must be >= 1, got {max_nodes}.")
        self.runs = torch.zeros(int(max_nodes), dtype=torch.int64).share_memory_()

    @property
    def max_nodes(self) -> int:
        return self.runs.numel()

    def value(self, t: int) -> float:
        """Probability that π_t drives during run ``t`` (0-based) of a node."""
        raise NotImplementedError

    def runs_finished(self, node: int = 0) -> int:
        """Runs started so far on ``node`` (all but the current one are finished)."""
        return int(self.runs[self._check_node(node)])

    def start_run(self, node: int = 0) -> tuple[int, float]:
        """Begin a run on ``node``: return ``(t, value(t))`` and count the run."""
        t, _ = self._count_run(self._check_node(node))
        return t, float(self.value(t))

    def _count_run(self, node: int) -> tuple[int, int]:
        """Count a run starting on ``node``: (runs ``node`` had started, runs all had)."""
        if self.counter is not None:
            return self.counter.count(node)
        own, total = int(self.runs[node]), int(self.runs.sum())
        self.runs[node] = own + 1
        return own, total

    def expert_mask(self, value: float, probs: torch.Tensor,
                    generator: torch.Generator | None = None) -> torch.Tensor:
        """Per-state bool mask (shape ``probs.shape[:-1]``): ``True`` where π_t's action runs.

        The default draws one Bernoulli(``value``) per state from ``generator``.
        """
        draw = torch.rand(probs.shape[:-1], generator=generator, device=probs.device)
        return draw < value

    def state_dict(self) -> dict:
        return {"name": self.name, "runs": self.runs.clone()}

    def load_state_dict(self, state_dict: dict) -> None:
        if state_dict.get("name", self.name) != self.name:
            raise ValueError(f"Cannot load a {state_dict['name']!r} schedule state into a "
                             f"{self.name!r} schedule; build the schedule the checkpoint used.")
        runs = torch.as_tensor(state_dict["runs"], dtype=torch.int64)
        if runs.numel() > self.max_nodes:
            raise ValueError(f"The state has {runs.numel()} node slots but this schedule has "
                             f"{self.max_nodes}; build it with max_nodes={runs.numel()}.")
        self.runs.zero_()
        self.runs[: runs.numel()] = runs  # in place: worker copies share this memory

    def _check_node(self, node: int) -> int:
        node = int(node)
        if not 0 <= node < self.max_nodes:
            raise ValueError(f"Node id {node} is outside [0, {self.max_nodes}); build the "
                             f"schedule with max_nodes > {node}.")
        return node

    def __repr__(self) -> str:
        return f"{type(self).__name__}(runs={self.runs[self.runs > 0].tolist()})"


class MinDaggerSchedule(Schedule):
    """MinDagger: α = decay^t (seed 000 §5).

    Args:
        decay: decay of α per step of ``t`` (0.975 in seed 000).
        pass_runs: what ``t`` counts. ``None``: the runs this node has finished. ``N``: passes
            through a training set of ``N`` mazes, i.e. runs finished over all nodes ``// N``
            -- seed 000 decays α per iteration through its 20 training mazes (Figure 5's x
            axis), so after 30 iterations π_t still drives about half the steps.
        max_nodes: see :class:`Schedule`.
    """

    name = "alpha-decay"

    def __init__(self, decay: float = 0.975, max_nodes: int = DEFAULT_MAX_NODES,
                 pass_runs: int | None = None):
        if not 0.0 < decay <= 1.0:
            raise ValueError(f"decay must be in (0, 1], got {decay}.")
        if pass_runs is not None and int(pass_runs) < 1:
            raise ValueError(f"pass_runs must be >= 1 (runs per pass) or None, got {pass_runs}.")
        super().__init__(max_nodes)
        self.decay, self.pass_runs = float(decay), pass_runs

    def value(self, t: int) -> float:
        return self.decay ** t

    def start_run(self, node: int = 0) -> tuple[int, float]:
        """Begin a run on ``node``: ``(t, α)`` with ``t`` as ``pass_runs`` defines it."""
        if self.pass_runs is None:
            return super().start_run(node)
        _, total = self._count_run(self._check_node(node))
        t = total // int(self.pass_runs)
        return t, float(self.value(t))


class DaggerSchedule(Schedule):
    """DAgger with β decay: β = β0·γ^k, decayed after each agent run (seed 001 §4.4, §5.5).

    Args:
        beta0: β of the first agent run (0.9 in seed 001).
        gamma: decay factor applied after each agent run (0.95 in seed 001).
        pass_runs: seed 001's T, the agent runs of one iteration (its "trajectories"): β
            restarts at β0 every T runs of a node, so β = β0·γ^(t mod T) (seed 001 §5.5: with a
            low T β "never goes low"). ``None`` or 0: β decays for the whole run, β0·γ^t.
            ``trajectories=`` is its old name (a DeprecationWarning; it goes in 0.3.0).
        max_nodes: see :class:`Schedule`.
    """

    name = "beta-decay"

    def __init__(self, beta0: float = 0.9, gamma: float = 0.95,
                 max_nodes: int = DEFAULT_MAX_NODES, pass_runs: int | None = None,
                 trajectories: int | None = None):
        if not 0.0 <= beta0 <= 1.0:
            raise ValueError(f"beta0 must be in [0, 1], got {beta0}.")
        if not 0.0 < gamma <= 1.0:
            raise ValueError(f"gamma must be in (0, 1], got {gamma}.")
        if trajectories is not None:
            import warnings

            warnings.warn("DaggerSchedule(trajectories=) is now pass_runs=; the old name goes "
                          "in 0.3.0", DeprecationWarning, stacklevel=2)
            pass_runs = trajectories if pass_runs is None else pass_runs
        if pass_runs is not None and int(pass_runs) < 0:
            raise ValueError(f"pass_runs must be >= 0 (T per iteration; 0 = no restart), "
                             f"got {pass_runs}.")
        super().__init__(max_nodes)
        self.beta0, self.gamma = float(beta0), float(gamma)
        self.pass_runs = int(pass_runs or 0)

    def value(self, t: int) -> float:
        k = t % self.pass_runs if self.pass_runs else t
        return self.beta0 * self.gamma ** k


class ExpertSchedule(Schedule):
    """Expert MinDagger: α ≡ 1, π_t always drives (seed 000 §5)."""

    name = "expert"

    def value(self, t: int) -> float:
        return 1.0

    def expert_mask(self, value, probs, generator=None):
        return torch.ones(probs.shape[:-1], dtype=torch.bool, device=probs.device)


class DeepActiveSchedule(Schedule):
    """Deep Active DAgger: the learner drives; π_t takes over where H(π_n(s)) > threshold.

    Args:
        threshold: entropy threshold in nats (0.9 in seed 000 §5; the maximum for 4 actions
            is ln 4 ≈ 1.386).
        max_nodes: see :class:`Schedule`.
    """

    name = "entropy-gate"

    def __init__(self, threshold: float = 0.9, max_nodes: int = DEFAULT_MAX_NODES):
        if not threshold >= 0.0 or math.isinf(threshold):
            raise ValueError(f"threshold must be a finite entropy >= 0 (nats), got {threshold}.")
        super().__init__(max_nodes)
        self.threshold = float(threshold)

    def value(self, t: int) -> float:
        return 0.0  # the learner drives except where the entropy gate opens

    def expert_mask(self, value, probs, generator=None):
        return policy_entropy(probs) > self.threshold


class LearnerSchedule(Schedule):
    """The learner alone drives: α ≡ 0 (held-out evaluation of π_n, seed 000 §5)."""

    name = "learner"

    def value(self, t: int) -> float:
        return 0.0

    def expert_mask(self, value, probs, generator=None):
        return torch.zeros(probs.shape[:-1], dtype=torch.bool, device=probs.device)


SCHEDULES = {cls.name: cls for cls in
             (MinDaggerSchedule, DaggerSchedule, ExpertSchedule, DeepActiveSchedule,
              LearnerSchedule)}


def make_schedule(name: str, **kwargs) -> Schedule:
    """Build a schedule by its part name (one of :data:`SCHEDULES`), forwarding ``kwargs``."""
    try:
        cls = SCHEDULES[name]
    except KeyError:
        raise ValueError(f"Unknown schedule {name!r}; choose one of {sorted(SCHEDULES)}.") from None
    return cls(**kwargs)
