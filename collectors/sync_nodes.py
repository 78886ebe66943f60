"""Agent nodes that take turns in the learner's process: the reproducible mode.

:class:`AgentNodes` and :class:`~collectors.rl_nodes.RLNodes` run each node in its own process,
free-running: what a node collects depends on how fast it runs beside the learner, so two runs
of one seed differ. The classes here run the same nodes (same env factory, seeds, node stamps,
schedules, filters) one after the other in this process, each on a TorchRL synchronous
``Collector``, at points fixed by the learner's update count. Everything is then a function
of the seed: two runs write identical datasets and identical metrics.

* :class:`SyncAgentNodes` (imitation): in a turn each node takes ``frames_per_batch`` env
  steps; every run it finishes goes into the dataset whole (``trajs_per_batch=1``, as the
  workers do). A turn is due each ``updates_per_turn`` learner updates
  (``check(learner_updates)``), and :meth:`SyncAgentNodes.wait` takes a turn at once while the
  dataset is too small to sample.
* :class:`SyncRLNodes` (reinforcement learning): :meth:`SyncRLNodes.batches` yields
  ``frames_per_batch`` steps of each node in turn.

The policy acts with the learner's own modules (no copy to push): a weight "push" only counts a
version, which the next runs are stamped with.
"""

from __future__ import annotations

from typing import Iterator

import torch
from tensordict import TensorDictBase
from torchrl.collectors import Collector
from torchrl.data import Unbounded
from torchrl.envs.transforms import Transform

from collectors import _worker
from collectors.dataset import save_dataset
from collectors.nodes import AgentNodes, node_seeds
from collectors.rl_nodes import RLNodes


class VersionStamp(Transform):
    """Stamps ``"policy_version"`` (the count of weight pushes so far) on every state, as
    TorchRL's ``track_policy_version`` does in the workers. ``version``: a shared 0-d tensor."""

    def __init__(self, version: torch.Tensor):
        super().__init__(in_keys=[], out_keys=["policy_version"])
        self.version = version

    def _stamp(self, tensordict: TensorDictBase) -> TensorDictBase:
        tensordict.set("policy_version", self.version.expand(tensordict.batch_size).clone())
        return tensordict

    def _step(self, tensordict, next_tensordict):
        return self._stamp(next_tensordict)

    def _reset(self, tensordict, tensordict_reset):
        return self._stamp(tensordict_reset)

    def transform_observation_spec(self, observation_spec):
        observation_spec["policy_version"] = Unbounded(
            shape=observation_spec.shape, dtype=torch.int64, device=observation_spec.device)
        return observation_spec


class _Turns:
    """What both kinds share: per-node collectors in this process, versions, shutdown."""

    def _build(self, env_factory, policy, num_nodes, seed, status_dir, frames_per_batch,
               max_steps_per_run, delivery: dict) -> None:
        self.num_nodes, self.seeds = int(num_nodes), node_seeds(seed, int(num_nodes))
        self._version = torch.zeros((), dtype=torch.int64)
        self._closed, self._failure = False, None
        self.collectors = [
            Collector(_worker.NodeEnvFactory(env_factory, i, s, status_dir)()
                      .append_transform(VersionStamp(self._version)),
                      self._node_policy(policy), frames_per_batch=frames_per_batch,
                      total_frames=-1, max_frames_per_traj=max_steps_per_run, **delivery)
            for i, s in enumerate(self.seeds)]
        self._iterators = [iter(c) for c in self.collectors]

    @staticmethod
    def _node_policy(policy):
        return policy

    def _next(self, node: int) -> TensorDictBase | None:
        return next(self._iterators[node])

    def start(self):
        return self

    def check(self, learner_updates: int | None = None) -> None:
        """Nothing runs beside the learner, so nothing can have failed."""

    def update_policy_weights_(self, weights=None) -> None:
        """The nodes act with the learner's own modules: count the version only."""
        if weights is not None:
            raise ValueError("the nodes of the reproducible mode act with the learner's own "
                             "modules; push without weights")
        self._version += 1  # in place: the stamps of every node read it

    @property
    def collecting(self) -> bool:
        return not self._closed

    @property
    def policy_version(self) -> int:
        return int(self._version)

    def shutdown(self, save: bool = True) -> None:
        if self._closed:
            return
        self._closed = True
        for collector in self.collectors:
            collector.shutdown()

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.shutdown()


class SyncAgentNodes(_Turns, AgentNodes):
    """:class:`AgentNodes` taking turns in this process (module docstring).

    Args:
        env_factory, policy, dataset, num_nodes, seed, run_dir, frames_per_batch,
            max_steps_per_run: as for :class:`AgentNodes` (``worker_*`` options are ignored).
        updates_per_turn: learner updates per turn (``frames_per_batch`` steps of every node).
    """

    def __init__(self, env_factory, policy, dataset, *, num_nodes: int = 2, seed: int = 0,
                 run_dir=None, frames_per_batch: int = 32, max_steps_per_run: int | None = None,
                 updates_per_turn: int = 5, **ignored):
        self._check_args(env_factory, policy, dataset, num_nodes)
        if int(updates_per_turn) < 1:
            raise ValueError(f"updates_per_turn must be at least 1, got {updates_per_turn}")
        self.policy, self.dataset = policy, dataset
        self.status_dir = self._status_dir(run_dir, dataset)
        self.updates_per_turn, self._turns = int(updates_per_turn), 0
        self._build(env_factory, policy, num_nodes, seed, self.status_dir, frames_per_batch,
                    max_steps_per_run, self._delivery_kwargs())

    @staticmethod
    def _node_policy(policy):
        return policy.node_copy()  # its own run state, the one learner

    def turn(self) -> None:
        """Every node takes ``frames_per_batch`` steps; finished runs go into the dataset."""
        for node in range(self.num_nodes):
            self._next(node)
        self._turns += 1

    def check(self, learner_updates: int | None = None) -> None:
        """Take the turns due after ``learner_updates`` updates (one per ``updates_per_turn``)."""
        if learner_updates is not None and not self._closed:
            while self._turns <= int(learner_updates) // self.updates_per_turn:
                self.turn()

    def wait(self) -> None:
        """The dataset is too small to sample: take a turn now."""
        if self._closed:
            raise RuntimeError("the nodes were shut down before the dataset could be sampled")
        self.turn()

    def shutdown(self, save: bool = True) -> None:
        closed = self._closed
        _Turns.shutdown(self)
        if save and not closed:
            save_dataset(self.dataset)


class SyncRLNodes(_Turns, RLNodes):
    """:class:`~collectors.rl_nodes.RLNodes` taking turns in this process (module docstring)."""

    def __init__(self, env_factory, policy, *, num_nodes: int = 2, seed: int = 0, run_dir=None,
                 frames_per_batch: int = 32, **ignored):
        self._check_args(env_factory, policy, None, num_nodes)
        self.policy, self.dataset = policy, None
        self.status_dir = self._status_dir(run_dir, None)
        self._build(env_factory, policy, num_nodes, seed, self.status_dir, frames_per_batch,
                    None, {})
        self.frames = [0] * self.num_nodes
        self.episodes = [0] * self.num_nodes

    def batches(self, idle: float | None = None) -> Iterator[TensorDictBase]:
        """``frames_per_batch`` steps of node 0, then node 1, ... and again (``idle`` is
        accepted for :meth:`RLNodes.batches`'s signature: a turn never waits)."""
        while True:
            for node in range(self.num_nodes):
                batch = self._next(node)
                self.frames[node] += batch.numel()
                self.episodes[node] += int(batch.get(("next", "done")).sum())
                yield batch

