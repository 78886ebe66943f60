"""The reinforcement-learning family's nodes on Ray (``nodes.backend=ray``): DQN, PPO and A3C
workers as TorchRL ``RayCollector`` actors on any machine of a Ray cluster.

The interface of :class:`~collectors.rl_nodes.RLNodes`: ``for batch in nodes.batches(idle)``
yields each node's ``frames_per_batch`` consecutive steps (with their next observations) as
they arrive, ``None`` when none came for ``idle`` seconds; :meth:`lag` counts the weight
pushes between the weights that acted and the newest. A node collects its next batch while
the learner uses the last one; at most two batches per node wait at the learner (then the
node is asked for no more until the learner catches up), so a slow learner holds the nodes
instead of filling its memory. Weights, failures and restarts are
:class:`~collectors.ray_cluster.RayNodeSet`'s.
"""

from __future__ import annotations

import queue
from typing import Iterator

import torch
from tensordict import TensorDictBase

from collectors.ray_cluster import RayNodeSet
from collectors.ray_nodes import NodeCollector
from collectors.rl_nodes import arriving, tally, without_private

#: Batches per node that may wait at the learner before the nodes are held.
BACKLOG_PER_NODE = 2


class RayRLNodes(RayNodeSet):
    """``num_nodes`` Ray collector actors running ``policy`` on ``env_factory(seed=...)`` envs.

    Args:
        env_factory, policy, num_nodes, seed, frames_per_batch: as for
            :class:`~collectors.rl_nodes.RLNodes`.
        address, num_cpus_per_node, restart, shutdown_timeout, stall_seconds: see
            :class:`~collectors.ray_cluster.RayNodeSet`.
        worker_nice: the niceness each node's actor sets itself to (``nodes.nice``).
    """

    collector_class = NodeCollector

    def __init__(self, env_factory, policy, *, num_nodes: int = 2, seed: int = 0,
                 address: str = "local", num_cpus_per_node: float = 1.0,
                 frames_per_batch: int = 32, worker_nice: int = 5, restart: bool = False,
                 shutdown_timeout: float = 10.0, stall_seconds: float = 60.0):
        self.frames, self.episodes = [0] * num_nodes, [0] * num_nodes
        self._batches: queue.Queue = queue.Queue()
        super().__init__(env_factory, policy, num_nodes=num_nodes, seed=seed, address=address,
                         num_cpus_per_node=num_cpus_per_node, restart=restart,
                         shutdown_timeout=shutdown_timeout, frames_per_batch=frames_per_batch,
                         stall_seconds=stall_seconds,
                         collector_kwargs={"track_policy_version": True,
                                           "niceness": worker_nice})

    def _holding(self) -> bool:
        return (super()._holding()
                or self._batches.qsize() >= BACKLOG_PER_NODE * self.num_nodes)

    def _take(self, node: int, batch) -> None:
        self._batches.put((node, batch))

    def batches(self, idle: float | None = None) -> Iterator[TensorDictBase | None]:
        """Node batches ``[frames_per_batch]`` as they arrive; a failed node raises
        :class:`~collectors.AgentNodeError`. With ``idle`` (seconds), ``None`` is yielded
        whenever no batch came for that long (check the budget, then go on)."""
        self.start()
        for item in arriving(lambda timeout: self._batches.get(timeout=timeout), self.check,
                             idle):
            if item is None:
                yield None
                continue
            node, batch = item
            batch = batch.reshape(-1)
            tally(self.frames, self.episodes, node, batch)
            yield without_private(batch)

    def lag(self, batch: TensorDictBase) -> torch.Tensor:
        """Weight pushes between the weights that collected each step and the newest ones."""
        return self.policy_version - batch.get("policy_version").reshape(-1)

    def stats(self) -> dict:
        """Frames and finished episodes per node (what the progress line reads)."""
        return {"states_seen": list(self.frames), "runs": list(self.episodes),
                "dataset_size": sum(self.frames), "policy_version": self.policy_version,
                "restarts": list(self.restarts)}

    def state_dict(self) -> dict:
        return {"policy_version": self.policy_version}

    def load_state_dict(self, state_dict: dict) -> None:
        """Nothing to restore: nodes start fresh episodes and count pushes from 0."""

    def shutdown(self, save: bool = False) -> None:
        if self._stop_nodes():
            self._leave()
