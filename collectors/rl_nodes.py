"""Collector workers of the reinforcement-learning family, on the agent-node machinery.

:class:`RLNodes` is :class:`collectors.AgentNodes` (worker processes that die with the main
process, a watchdog turning a worker's traceback into an :class:`~collectors.AgentNodeError`,
bounded shutdown, timed weight pushes, per-frame policy-version stamps) with two differences:
any TensorDict policy acts (epsilon-greedy DQN, the recurrent NavA3C+D1D2 actor), and the
workers' batches come back to the learner (``for batch in nodes.batches()``) with their next
observations instead of being written into the imitation dataset. A TorchRL
``MultiAsyncCollector`` yields each worker's ``frames_per_batch`` consecutive steps as soon as
they are ready; the worker then goes on with the weights it has (shared memory), so the
learner trains on data at most a few weight versions old: :meth:`lag` measures it.

:meth:`RLNodes.batches` drives the workers itself (TorchRL's ``MultiAsyncCollector`` protocol:
ask a worker with ``"continue"``, take its batch from the queue, ask again) so that it never
blocks for long: with ``idle`` it yields ``None`` when no batch came for that many seconds,
and the caller checks its budget; a worker that was asked for a batch and makes no progress
for ``stall_seconds`` is reported (:class:`~collectors.watchdog.Heartbeat`).
"""

from __future__ import annotations

import queue
from typing import Callable, Iterator

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase

from collectors.nodes import AgentNodes


#: Seconds between two looks at the nodes while the learner waits for a batch.
POLL_SECONDS = 0.5


def arriving(get: Callable[[float], object], check: Callable[[], None],
             idle: float | None) -> Iterator[object]:
    """What ``get(POLL_SECONDS)`` returns, as it comes (it raises ``queue.Empty`` or
    ``TimeoutError`` when nothing came); ``check()`` raises a node's failure and runs at
    every look. With ``idle`` (seconds), ``None`` is yielded whenever nothing came for that
    long, so the caller can check its budget."""
    waited = 0.0
    while True:
        try:
            item = get(POLL_SECONDS)
        except (queue.Empty, TimeoutError):
            check()
            waited += POLL_SECONDS
            if idle is not None and waited >= idle:
                waited = 0.0
                yield None
            continue
        waited = 0.0
        check()
        yield item


def tally(frames: list[int], episodes: list[int], node: int, batch: TensorDictBase) -> None:
    """Count a node's batch: its steps and its finished episodes."""
    frames[node] += batch.numel()
    episodes[node] += int(batch.get(("next", "done")).sum())


def without_private(batch: TensorDictBase) -> TensorDictBase:
    """``batch`` without the collector's private entries (keys starting with ``_``)."""
    private = [k for k in batch.keys() if isinstance(k, str) and k.startswith("_")]
    return batch.exclude(*private) if private else batch


class EvalModePolicy(TensorDictModuleBase):
    """Runs ``module`` in eval mode (batch-norm statistics, no dropout) and restores its modes.

    The workers act with it, while the learner trains the very same parameters in train mode.
    ``epsilon``: when given, the epsilon-greedy module (``module[-1]``, TorchRL's
    ``EGreedyModule``) acts with this value whatever the loaded weights hold (an evaluation's
    fixed epsilon, where the nodes' copy carries the learner's schedule).
    """

    def __init__(self, module: TensorDictModuleBase, epsilon: float | None = None):
        super().__init__()
        self.module = module
        self.in_keys, self.out_keys = module.in_keys, module.out_keys
        self.epsilon = epsilon
        self._modules_list: list | None = None

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        if self.epsilon is not None:
            self.module[-1].eps.fill_(self.epsilon)
        if self._modules_list is None:  # listed once: modules are not added after the first step
            self._modules_list = list(self.module.modules())
        modes = [m.training for m in self._modules_list]
        if not any(modes):  # a worker's acting copy: already in eval mode
            return self.module(tensordict)
        self.module.eval()
        try:
            return self.module(tensordict)
        finally:
            for m, mode in zip(self._modules_list, modes):
                m.training = mode


class RLNodes(AgentNodes):
    """``num_nodes`` collector workers running ``policy`` on ``env_factory(seed=...)`` envs.

    Args:
        env_factory: picklable callable returning a TorchRL ``EnvBase`` (called with
            ``seed=<node seed>`` in each worker; ``InitTracker`` and ``node_id`` are added).
        policy: a TensorDict module writing ``"action"``; its parameters and buffers (e.g.
            epsilon) are what :meth:`update_policy_weights_` pushes.
        num_nodes, seed, run_dir, frames_per_batch, worker_threads, stall_seconds,
            shutdown_timeout: as for :class:`collectors.AgentNodes`.
    """

    def __init__(self, env_factory, policy, *, num_nodes: int = 2, seed: int = 0, run_dir=None,
                 frames_per_batch: int = 32, **kwargs):
        super().__init__(env_factory, policy, None, num_nodes=num_nodes, seed=seed,
                         run_dir=run_dir, frames_per_batch=frames_per_batch, **kwargs)
        self.frames = [0] * self.num_nodes
        self.episodes = [0] * self.num_nodes
        self._asked: list[int | None] = [None] * self.num_nodes  # steps when last asked

    @staticmethod
    def _check_args(env_factory, policy, dataset, num_nodes) -> None:
        if not callable(env_factory):
            raise TypeError("env_factory must be a picklable callable returning a TorchRL EnvBase")
        if not isinstance(policy, TensorDictModuleBase):
            raise TypeError(f"policy must be a TensorDict module writing 'action', got "
                            f"{type(policy).__name__}")
        if int(num_nodes) < 1:
            raise ValueError(f"num_nodes must be at least 1, got {num_nodes}")

    def _delivery_kwargs(self) -> dict:
        """Batches come back to the learner, with their next observations."""
        return {}

    def start(self) -> "RLNodes":
        """Nothing to start: the workers collect while :meth:`batches` is iterated."""
        self.check()
        return self

    def batches(self, idle: float | None = None) -> Iterator[TensorDictBase | None]:
        """Worker batches ``[frames_per_batch]`` as they arrive; a failed or stalled worker
        raises :class:`~collectors.AgentNodeError`. With ``idle`` (seconds), ``None`` is
        yielded whenever no batch came for that long (check the budget, then go on)."""
        collector = self.collector
        for node in range(self.num_nodes):
            self._ask(node)

        def get(timeout: float):
            try:
                return collector._get_from_queue(timeout=timeout)
            except (queue.Empty, TimeoutError):
                raise
            except Exception:
                self._poll()
                self.check()  # the worker's own traceback, if it left one
                raise

        for item in arriving(get, self.check, idle):
            if item is None:
                yield None
                continue
            node, _, batch = item
            tally(self.frames, self.episodes, node, batch)
            self._ask(node)  # its next batch is collected while the learner uses this one
            yield without_private(batch) if collector._exclude_private_keys else batch

    def _ask(self, node: int) -> None:
        """Send ``"continue"``: node ``node`` owes a batch from its current step count on."""
        self._asked[node] = self.heartbeat.steps(node)  # first: the worker idles until asked
        self.collector.pipes[node].send((node, "continue"))

    def _owes(self, node: int) -> bool:
        asked = self._asked[node]
        return asked is not None and self.heartbeat.steps(node) - asked < self.frames_per_batch

    def lag(self, batch: TensorDictBase) -> torch.Tensor:
        """Weight pushes between the weights that collected each step and the newest ones."""
        return self.policy_version - batch.get("policy_version").reshape(-1)

    def stats(self) -> dict:
        """Frames and finished episodes per worker (the keys :class:`pipeline.reporting.progress.Progress`
        reads: ``states_seen``, ``runs``, ``dataset_size``)."""
        return {"states_seen": list(self.frames), "runs": list(self.episodes),
                "dataset_size": sum(self.frames), "policy_version": self.policy_version}

    def state_dict(self) -> dict:
        return {"policy_version": self.policy_version}

    def load_state_dict(self, state_dict: dict) -> None:
        """Nothing to restore: workers start fresh episodes and count pushes from 0."""

    def shutdown(self, save: bool = False) -> None:
        super().shutdown(save=False)
