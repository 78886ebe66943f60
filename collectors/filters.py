"""Write-path filters: replay-buffer transforms that choose which states enter the dataset.

They run on ``ReplayBuffer.extend`` (TorchRL's inverse path, like ``PolicyAgeFilter``): an
``inv`` that returns fewer rows writes fewer rows, and ``None`` writes none. On the read path
(``sample``) they are the identity.

* :class:`DisagreementFilter` — keeps states where ``learner_action != expert_action``
  (MinDagger, Expert MinDagger; Algorithm 1 step 2), optionally also those the learner gets
  right with less than ``margin`` probability.
* :class:`KeepAll` — keeps every state (DAgger).
* :class:`EntropyFilter` — keeps states whose learner entropy exceeds a threshold (Deep Active
  DAgger: the states where π_t took over).

Each counts states seen and kept, per node (``"node_id"`` of the rows; rows without one, or
with -1, count on slot 0), in
shared-memory buffers: the copies held by collector workers update the same counters, and
``ReplayBuffer.dumps`` saves them with the dataset. A batch that lacks the filter's key (such as
the zero-filled start-up batch of multi-process collectors) passes unfiltered and uncounted,
with a one-time warning; ``strict=True`` raises instead. Rows with a :data:`FILTERED_ON_NODE`
entry were filtered where they were collected (Ray nodes): they are counted and kept.
"""

from __future__ import annotations

import warnings

import torch
from tensordict import TensorDictBase
from torchrl.envs.transforms import Transform

from collectors.schedules import DEFAULT_MAX_NODES, policy_entropy

#: Entry of rows a remote node already filtered (collectors.ray_nodes): ``"seen"``, the states
#: each row stands for, and ``"runs"``, the runs it ends (the first kept row of a reply carries
#: the reply's counts, the others 0). The filter counts them and keeps the rows as they are.
FILTERED_ON_NODE = "on_node"


class WriteFilter(Transform):
    """Base class: subclasses implement :meth:`keep_mask`.

    Args:
        max_nodes: number of per-node counter slots (node ids must be below it).
        strict: raise on a batch without the filter's key instead of letting it through.
    """

    #: Keys :meth:`keep_mask` can work from (any one suffices); a batch with none of them
    #: passes unfiltered (see the module docstring). Empty: no input needed.
    needs_keys: tuple[str, ...] = ()

    def __init__(self, max_nodes: int = DEFAULT_MAX_NODES, *, strict: bool = False):
        super().__init__(in_keys=[], out_keys=[])
        self.strict = bool(strict)
        self._warned = False
        self.register_buffer("seen", torch.zeros(int(max_nodes), dtype=torch.int64))
        self.register_buffer("kept", torch.zeros(int(max_nodes), dtype=torch.int64))
        self.share_memory_()

    def share_memory_(self) -> "WriteFilter":
        """Move the counters to shared memory (``ReplayBuffer.share`` calls this)."""
        self.seen.share_memory_()
        self.kept.share_memory_()
        return self

    def keep_mask(self, tensordict: TensorDictBase) -> torch.Tensor:
        """Bool mask over the rows of ``tensordict`` (1-D batch) of the states to keep."""
        raise NotImplementedError

    @property
    def states_seen(self) -> int:
        return int(self.seen.sum())

    @property
    def states_kept(self) -> int:
        return int(self.kept.sum())

    def _has_inputs(self, tensordict: TensorDictBase) -> bool:
        keys = tensordict.keys()
        if not self.needs_keys or any(key in keys for key in self.needs_keys):
            return True
        needed = " or ".join(repr(key) for key in self.needs_keys)
        if self.strict:
            raise KeyError(f"{type(self).__name__}: the batch has no {needed} entry; write it "
                           "with collectors.MixturePolicy, or pass strict=False to let such "
                           "batches through unfiltered.")
        if not self._warned:
            warnings.warn(f"{type(self).__name__}: a batch without {needed} was written "
                          "unfiltered (expected only for a collector's start-up batch).",
                          stacklevel=3)
            self._warned = True
        return False

    def _inv_call(self, tensordict: TensorDictBase) -> TensorDictBase | None:
        if self.parent is not None:  # attached to an env: nothing to filter
            return tensordict
        if tensordict.batch_dims == 0:
            tensordict = tensordict.unsqueeze(0)
        tensordict = tensordict.reshape(-1)
        if FILTERED_ON_NODE in tensordict.keys():  # a remote node kept these: count them
            seen = tensordict.get((FILTERED_ON_NODE, "seen")).reshape(-1).to(torch.int64)
            tensordict = tensordict.exclude(FILTERED_ON_NODE)
            self._count(tensordict, torch.ones(tensordict.shape, dtype=torch.bool), seen)
            return tensordict
        if tensordict.numel() == 0 or not self._has_inputs(tensordict):
            return tensordict
        keep = self.keep_mask(tensordict).reshape(-1).to(torch.bool)
        self._count(tensordict, keep)
        if bool(keep.all()):
            return tensordict
        if not bool(keep.any()):
            return None
        return tensordict[keep]

    def _count(self, tensordict: TensorDictBase, keep: torch.Tensor,
               seen: torch.Tensor | None = None) -> None:
        """Count the rows seen (``seen``: how many states each row stands for; default one)
        and those kept, on their nodes' slots."""
        node = tensordict.get("node_id", None)
        node = (torch.zeros_like(keep, dtype=torch.int64) if node is None
                else node.reshape(-1).to(torch.int64).clamp_min(0))  # -1 (unknown) -> slot 0
        if int(node.max()) >= self.seen.numel():
            raise ValueError(f"node_id {int(node.max())} is outside the {self.seen.numel()} "
                             "counter slots; build the filter with a larger max_nodes.")
        # In place, so copies of this filter in worker processes update the shared counters.
        self.seen.index_add_(0, node, torch.ones_like(node) if seen is None else seen)
        self.kept.index_add_(0, node, keep.to(torch.int64))

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        return tensordict  # read path: identity

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        return next_tensordict

    def extra_repr(self) -> str:
        return f"seen={self.states_seen}, kept={self.states_kept}"


class DisagreementFilter(WriteFilter):
    """Keeps states where the learner's argmax differs from π_t's label (MinDagger).

    Uses ``"disagree"`` when present, else compares ``"learner_action"`` with
    ``"expert_action"``.

    Args:
        margin: also keep the states where the learner agrees with π_t but gives π_t's action
            a probability below ``margin`` (``"probs"`` at ``"expert_action"``): the states it
            gets right by a narrow margin, which a pure disagreement filter never stores and
            the learner can forget. 0 (the default) is seed 000's rule, disagreements only.
        agreeing: the share of the other agreeing states kept at random, so that the dataset
            also holds states the learner gets right (0, the default: none). The draws come
            from a generator seeded by ``seed`` and the batch's first node id, made in the
            process that filters: the same seed gives the same draws.
        max_nodes, strict: see :class:`WriteFilter`.
    """

    needs_keys = ("disagree", "learner_action")

    def __init__(self, margin: float = 0.0, max_nodes: int = DEFAULT_MAX_NODES, *,
                 strict: bool = False, agreeing: float = 0.0, seed: int = 0):
        super().__init__(max_nodes, strict=strict)
        for name, value in (("margin", margin), ("agreeing", agreeing)):
            if not 0.0 <= float(value) <= 1.0:
                raise ValueError(f"{name}={value!r}: give a probability in [0, 1] (0 keeps "
                                 "only the disagreements)")
        self.margin, self.agreeing, self.seed = float(margin), float(agreeing), int(seed)
        self._generator = None

    def __getstate__(self):
        state = dict(super().__getstate__())
        state["_generator"] = None  # each process draws from its own (see ``agreeing``)
        return state

    def _draws(self, tensordict) -> torch.Tensor:
        if self._generator is None:
            node = tensordict.get("node_id", None)
            first = 0 if node is None else int(node.reshape(-1)[0].clamp_min(0))
            self._generator = torch.Generator().manual_seed(self.seed * 1_000_003 + first)
        return torch.rand(tensordict.shape[0], generator=self._generator)

    def keep_mask(self, tensordict):
        disagree = tensordict.get("disagree", None)
        if disagree is None:
            disagree = tensordict.get("learner_action") != tensordict.get("expert_action")
        keep = disagree
        if self.agreeing > 0.0:
            keep = keep | (self._draws(tensordict) < self.agreeing).reshape(keep.shape)
        if self.margin <= 0.0:
            return keep
        probs, label = tensordict.get("probs", None), tensordict.get("expert_action", None)
        if probs is None or label is None:
            raise KeyError("DisagreementFilter(margin>0) needs the learner's 'probs' and "
                           "pi_t's 'expert_action' in each batch (collectors.MixturePolicy "
                           "writes both); pass margin=0 to filter on 'disagree' alone.")
        p_label = probs.gather(-1, label.reshape(*probs.shape[:-1], 1).long()).squeeze(-1)
        return keep.reshape(p_label.shape) | (p_label < self.margin)

    def extra_repr(self) -> str:
        return (f"margin={self.margin}, agreeing={self.agreeing}, "
                + super().extra_repr())


class KeepAll(WriteFilter):
    """Keeps every state (DAgger), still counting them. Args: see :class:`WriteFilter`."""

    def keep_mask(self, tensordict):
        return torch.ones(tensordict.batch_size, dtype=torch.bool)


class EntropyFilter(WriteFilter):
    """Keeps states whose learner entropy H(π_n(s)) exceeds ``threshold`` (Deep Active DAgger).

    Uses ``"entropy"`` when present, else computes it from ``"probs"``.

    Args:
        threshold: entropy threshold in nats (0.9 in seed 000 §5); use the same value as the
            :class:`~collectors.schedules.DeepActiveSchedule` so that exactly the states where
            π_t took over are kept.
        max_nodes, strict: see :class:`WriteFilter`.
    """

    needs_keys = ("entropy", "probs")

    def __init__(self, threshold: float = 0.9, max_nodes: int = DEFAULT_MAX_NODES, *,
                 strict: bool = False):
        super().__init__(max_nodes, strict=strict)
        self.threshold = float(threshold)

    def keep_mask(self, tensordict):
        entropy = tensordict.get("entropy", None)
        if entropy is None:
            entropy = policy_entropy(tensordict.get("probs"))
        return entropy > self.threshold
