"""Agent nodes on Ray (``nodes.backend=ray``): TorchRL ``RayCollector`` workers on any machine
of a Ray cluster, the central dataset where the learner is.

Each node is one remote TorchRL ``Collector`` (a Ray actor, ``ray.num_cpus_per_node`` CPUs)
running the :class:`~collectors.policy.MixturePolicy` on its own env: node ``i`` gets env seed
``node_seeds(seed, n)[i]``, as with local nodes. At the end of each run (``trajs_per_batch=1``:
Algorithm 1 appends D_n after the run) the node puts the run through a copy of the dataset's
write path (:class:`NodeCollector`): the write filter keeps MinDagger's disagreements and the
record keeps the stored columns only, so a node sends its kept states and the count of states
it saw, nothing else. A thread of the learner's process extends the dataset with them as they
come; the filter there counts them per node (:data:`~collectors.filters.FILTERED_ON_NODE`) and
keeps them as they are. Weights travel through TorchRL's Ray weight sync
(``RayCollector.update_policy_weights_``); each state carries the version of the weights that
acted.

The schedule's run counters (α per node, or per pass through the training mazes over all
nodes) live in one small Ray actor (:class:`RunCounter`): the nodes count their runs there, and
the learner's copy of the counters is refreshed from it, so checkpoints and ``agent_runs``
hold what the nodes did. A node whose actor raises or dies is reported by :meth:`check` as an
:class:`~collectors.watchdog.AgentNodeError` naming the node, with Ray's traceback.
"""

from __future__ import annotations

import contextlib
import logging
import os
import pickle
import time

import torch
from tensordict import TensorDict
from torchrl.collectors import Collector

from collectors.dataset import save_dataset, write_filter_of
from collectors.filters import FILTERED_ON_NODE
from collectors.nodes import AgentNodes
from collectors.ray_cluster import (RayNodeSet, connect, node_environment,  # noqa: F401
                                    on_this_machine, ray_module)

log = logging.getLogger(__name__)

class RunCounter:
    """The runs each node has started (a Ray actor: one for all nodes)."""

    def __init__(self, runs):
        self.runs = [int(r) for r in runs]

    def count(self, node: int) -> tuple[int, int]:
        own, total = self.runs[node], sum(self.runs)
        self.runs[node] += 1
        return own, total

    def counts(self) -> list[int]:
        return list(self.runs)

    def load(self, runs) -> None:
        self.runs = [int(r) for r in runs]


class RemoteRuns:
    """A schedule's :attr:`~collectors.schedules.Schedule.counter` in the nodes: counts each
    run in the :class:`RunCounter` actor (one call per run)."""

    def __init__(self, actor):
        self.actor = actor

    def count(self, node: int) -> tuple[int, int]:
        import ray

        return tuple(ray.get(self.actor.count.remote(int(node))))


class NodeCollector(Collector):
    """A node's TorchRL ``Collector``: each run it hands back has been through ``write_path``
    (a copy of the dataset's record + write filter): ``{"states": kept rows in the stored
    schema, "seen": states of the run, "wire_bytes": the reply's pickled size}``."""

    def __init__(self, *args, write_path=None, niceness: int = 5, **kwargs):
        try:  # Ray starts its workers at niceness 15: below the learner, and below anything else
            os.setpriority(os.PRIO_PROCESS, 0, int(niceness))
        except OSError:  # raising a process's priority needs privileges: keep Ray's
            pass
        super().__init__(*args, **kwargs)
        self.write_path = write_path

    def ray_node(self) -> dict:
        """Where this actor runs: its Ray node id, host name and process id."""
        import socket

        import ray

        return {"node_id": ray.get_runtime_context().get_node_id(),
                "host": socket.gethostname(), "pid": os.getpid()}

    def next(self):
        run = super().next()
        return run if run is None or self.write_path is None else node_reply(run,
                                                                             self.write_path)


def node_reply(run, write_path) -> TensorDict:
    """What a node sends for one run: ``{"states": the rows ``write_path`` (the dataset's
    record + write filter) keeps, in the stored columns; "seen": the run's states;
    "wire_bytes": the reply's pickled size}``."""
    run = run.reshape(-1)
    kept = write_path.inv(run)
    if kept is None:  # nothing kept: no row of the stored columns
        record = write_path[0]
        kept = record.example()[:0]
    kept = kept.clone()  # its own storage: a view would pickle the whole collected batch
    out = TensorDict({"states": kept, "seen": torch.tensor(run.numel())}, batch_size=[])
    out.set("wire_bytes", torch.tensor(len(pickle.dumps(out, protocol=5)) + 16))
    return out


class RayAgentNodes(RayNodeSet):
    """N imitation agent nodes as TorchRL ``RayCollector`` workers writing into ``dataset`` (at
    the learner); the interface of :class:`~collectors.nodes.AgentNodes` (start, weight push,
    check, stats, state, shutdown).

    Args:
        env_factory, policy, dataset, num_nodes, seed, frames_per_batch, max_steps_per_run:
            as for :class:`~collectors.nodes.AgentNodes`.
        address, num_cpus_per_node, restart, shutdown_timeout, stall_seconds: see
            :class:`~collectors.ray_cluster.RayNodeSet`.
        worker_nice: the niceness each node's actor sets itself to (``nodes.nice``; Ray starts
            workers at 15, which starves them beside any other work).
    """

    collector_class = NodeCollector

    def __init__(self, env_factory, policy, dataset, *, num_nodes: int = 2, seed: int = 0,
                 address: str = "local", num_cpus_per_node: float = 1.0,
                 frames_per_batch: int = 32, max_steps_per_run: int | None = None,
                 worker_nice: int = 5, restart: bool = False, shutdown_timeout: float = 10.0,
                 stall_seconds: float = 60.0):
        ray = ray_module()
        self.dataset, self._refreshed = dataset, 0.0
        self._runs_in, self._layout = [0] * num_nodes, [None] * num_nodes
        self._pending = [[0, 0] for _ in range(num_nodes)]  # seen, runs not yet counted
        self.bytes_received, self._odd_reply_seen = 0, False
        owns_ray = connect(address)  # the counter's actor needs the cluster first
        self.counter = ray.remote(num_cpus=0)(RunCounter).options(
            scheduling_strategy=on_this_machine()).remote(
                policy.schedule.runs[:num_nodes].tolist())
        super().__init__(env_factory, policy, num_nodes=num_nodes, seed=seed, address=address,
                         num_cpus_per_node=num_cpus_per_node, restart=restart,
                         shutdown_timeout=shutdown_timeout, frames_per_batch=frames_per_batch,
                         stall_seconds=stall_seconds,
                         max_steps_per_run=max_steps_per_run, collector_kwargs={
                             "trajs_per_batch": 1, "traj_format": "cat",
                             "track_policy_version": True, "write_path": dataset.transform,
                             "niceness": worker_nice})
        self._owns_ray = owns_ray or self._owns_ray

    @contextlib.contextmanager
    def _pickling(self):
        """The nodes' copies of the schedule count their runs in the :class:`RunCounter`."""
        schedule = self.policy.schedule
        schedule.counter = RemoteRuns(self.counter)
        try:
            yield
        finally:
            schedule.counter = None  # the learner's copy reads the actor (refresh_runs)

    def _take(self, node: int, reply) -> None:
        """Write one run's kept states; their first row carries the states the node saw and
        the runs it finished since its last stored state (runs that kept none included)."""
        self._pending[node][0] += int(reply["seen"])
        self._pending[node][1] += 1
        self.bytes_received += int(reply["wire_bytes"])
        self._runs_in[node] += 1
        states = reply["states"]
        rows = int(states["layout_id"].reshape(-1).shape[0]) if states.batch_dims == 1 else 0
        if not rows:
            if states.batch_dims != 1 and not self._odd_reply_seen:
                self._odd_reply_seen = True  # once: which shape a node sent, for a report
                log.warning("node %d sent a run whose kept states have batch %s (counted, "
                            "nothing stored): %s", node, tuple(states.batch_size), states)
            return
        self._layout[node] = int(states["layout_id"][-1])
        counts = torch.zeros(states.shape[0], 2, dtype=torch.int64)
        counts[0] = torch.tensor(self._pending[node])
        self._pending[node] = [0, 0]
        states.set(FILTERED_ON_NODE, TensorDict({"seen": counts[:, 0], "runs": counts[:, 1]},
                                                batch_size=states.shape))
        self.dataset.extend(states)

    def _status(self, node: int) -> dict | None:
        return None if not self._runs_in[node] else {
            "layout_id": self._layout[node], "seed": self.seeds[node],
            "episode": self._runs_in[node]}  # the run after the last one it sent

    def _commit_pending(self) -> None:
        """Count the states seen and runs finished that left nothing to store (their node
        kept no state since), so the dataset's counters hold every run the nodes finished."""
        write_filter = write_filter_of(self.dataset)
        seen = torch.tensor([p[0] for p in self._pending], dtype=torch.int64)
        runs = torch.tensor([p[1] for p in self._pending], dtype=torch.int64)
        self._pending = [[0, 0] for _ in range(self.num_nodes)]
        if not runs.any() or write_filter is None or not hasattr(self.dataset, "ledger"):
            return
        with self.dataset.read_write_lock:
            write_filter.seen[: self.num_nodes] += seen
            slots = self.dataset.ledger.slots
            self.dataset.ledger.commit(write_filter, torch.nn.functional.pad(
                runs, (0, slots - self.num_nodes)))
            self.dataset.save_state()

    wait_until = AgentNodes.wait_until  # the same waits as local nodes (they call check)
    wait = AgentNodes.wait

    def check(self, learner_updates: int | None = None) -> None:
        """Raise a node's failure (:class:`AgentNodeError`); refresh the run counters."""
        super().check()
        if not self._closed and time.monotonic() - self._refreshed > 0.5:
            self.refresh_runs()

    def refresh_runs(self) -> None:
        """Copy the nodes' run counters into the learner's schedule."""
        import ray

        counts = ray.get(self.counter.counts.remote())
        self.policy.schedule.runs[: len(counts)] = self.policy.schedule.runs.new_tensor(counts)
        self._refreshed = time.monotonic()

    def stats(self) -> dict:
        """Local nodes' stats, the bytes received, the replies (runs) taken from each node so
        far (ahead of ``runs``, which the run counter refreshes every 0.5 s) and restarts."""
        return {**AgentNodes.stats(self), "bytes_received": self.bytes_received,
                "replies": list(self._runs_in), "restarts": list(self.restarts)}

    # -- checkpoint -----------------------------------------------------------------------
    def state_dict(self) -> dict:
        if not self._closed:
            self.refresh_runs()
        return {"schedule": self.policy.schedule.state_dict(),
                "policy_version": self.policy_version}

    def load_state_dict(self, state_dict: dict) -> None:
        import ray

        self.policy.schedule.load_state_dict(state_dict["schedule"])
        runs = self.policy.schedule.runs[: self.num_nodes].tolist()
        ray.get(self.counter.load.remote(runs))

    # -- shutdown -------------------------------------------------------------------------
    def shutdown(self, save: bool = True) -> None:
        """Stop the nodes, keep their run counts, save the dataset; never raises for a node."""
        if self._closed:
            return
        import ray

        try:
            self.refresh_runs()
        except Exception:  # the counter's actor is gone with its cluster: keep the last copy
            pass
        self._stop_nodes()
        ray.kill(self.counter)
        self._commit_pending()
        if save:
            try:
                save_dataset(self.dataset)
            except ValueError:
                pass
        self._leave()
