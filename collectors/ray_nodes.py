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
import threading
import time
import traceback

import torch
from tensordict import TensorDict
from torchrl.collectors import Collector

from collectors._worker import NodeEnvFactory
from collectors.dataset import example_record, save_dataset, write_filter_of
from collectors.filters import FILTERED_ON_NODE
from collectors.nodes import AgentNodes, node_seeds
from collectors.watchdog import AgentNodeError

log = logging.getLogger(__name__)
def ray_module():
    try:
        import ray
    except ImportError as err:
        raise ImportError("nodes.backend=ray needs Ray: pip install -e '.[ray]'") from err
    return ray


def connect(address: str = "local") -> bool:
    """Join the Ray cluster at ``address`` ('auto', 'host:port') or start one on this machine
    ('local'); True if this call started or joined it (so it should shut it down)."""
    ray = ray_module()
    if ray.is_initialized():
        return False
    kwargs = {"include_dashboard": False, "log_to_driver": False}
    if address != "local":
        ray.init(address=address, **kwargs)
        return True
    for attempt in (1, 2):
        try:
            ray.init(num_cpus=os.cpu_count() or 1, **kwargs)
            return True
        except Exception as err:  # on a loaded machine Ray's raylet can give up on its agents
            ray.shutdown()  # within 15 s (ray-project/ray#65983); a second start usually works
            if attempt == 2:
                raise RuntimeError(f"Ray did not start on this machine ({err}); its logs are "
                                   "in /tmp/ray/session_latest/logs") from err
            log.warning("Ray did not start (%s); trying once more", err)


def node_environment() -> dict:
    """The variables a node's actor starts with: the renderer of this process (``MUJOCO_GL``)
    and the thread caps of local nodes (llvmpipe draws in the node's own thread, torch uses
    one), unless the user set them."""
    from collectors._worker import GL_THREAD_VARIABLES

    out = {name: "0" if name == "LP_NUM_THREADS" else "1" for name in GL_THREAD_VARIABLES}
    out.update({k: v for k, v in os.environ.items() if k in GL_THREAD_VARIABLES})
    out["MUJOCO_GL"] = os.environ.get("MUJOCO_GL", "egl")
    return out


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
        kept = example_record(record.image_size, record.depth, record.target)[:0]
    kept = kept.clone()  # its own storage: a view would pickle the whole collected batch
    out = TensorDict({"states": kept, "seen": torch.tensor(run.numel())}, batch_size=[])
    out.set("wire_bytes", torch.tensor(len(pickle.dumps(out, protocol=5)) + 16))
    return out


class RayAgentNodes:
    """N agent nodes as TorchRL ``RayCollector`` workers; the interface of
    :class:`~collectors.nodes.AgentNodes` (start, weight push, check, stats, state, shutdown).

    Args:
        env_factory, policy, dataset, num_nodes, seed, frames_per_batch, max_steps_per_run:
            as for :class:`~collectors.nodes.AgentNodes`.
        address: the Ray cluster ('local': start one here; 'auto'; 'host:port').
        num_cpus_per_node: CPUs Ray reserves for each node's actor.
        worker_nice: the niceness each node's actor sets itself to (``nodes.nice``; Ray starts
            workers at 15, which starves them beside any other work).
        shutdown_timeout: bound on :meth:`shutdown` in seconds.
    """

    def __init__(self, env_factory, policy, dataset, *, num_nodes: int = 2, seed: int = 0,
                 address: str = "local", num_cpus_per_node: float = 1.0,
                 frames_per_batch: int = 32, max_steps_per_run: int | None = None,
                 worker_nice: int = 5, shutdown_timeout: float = 10.0):
        ray = ray_module()
        self.niceness = int(worker_nice)
        self.policy, self.dataset, self.num_nodes = policy, dataset, int(num_nodes)
        self.seeds = node_seeds(seed, self.num_nodes)
        self.shutdown_timeout = shutdown_timeout
        self._owns_ray = connect(address)
        self._failure: AgentNodeError | None = None
        self._closed = self._started = False
        self._version, self._refreshed = 0, 0.0
        self._runs_in, self._layout = [0] * self.num_nodes, [None] * self.num_nodes
        self._pending = [[0, 0] for _ in range(self.num_nodes)]  # seen, runs not yet counted
        self.bytes_received = 0
        schedule = policy.schedule
        self.counter = ray.remote(num_cpus=0)(RunCounter).remote(
            schedule.runs[: self.num_nodes].tolist())
        schedule.counter = RemoteRuns(self.counter)  # the copies the nodes get count there
        try:
            self.collector = self._make_collector(env_factory, frames_per_batch,
                                                  max_steps_per_run, num_cpus_per_node)
        finally:
            schedule.counter = None  # the learner's copy reads the actor (refresh_runs)
        self._stop, self._paused = threading.Event(), threading.Event()
        self._drain = threading.Thread(target=self._write_runs, name="ray-node-drain",
                                       daemon=True)

    def _make_collector(self, env_factory, frames_per_batch, max_steps_per_run, cpus):
        from torchrl.collectors.distributed import RayCollector

        return RayCollector(
            [NodeEnvFactory(env_factory, i, s) for i, s in enumerate(self.seeds)], self.policy,
            collector_class=NodeCollector, frames_per_batch=frames_per_batch, total_frames=2 ** 62,
            max_frames_per_traj=max_steps_per_run, sync=False,
            num_collectors=self.num_nodes,
            remote_configs={"num_cpus": cpus, "num_gpus": 0, "memory": 2 * 1024 ** 3,
                            "runtime_env": {"env_vars": node_environment()}},
            collector_kwargs={"trajs_per_batch": 1, "traj_format": "cat",
                              "track_policy_version": True,
                              "write_path": self.dataset.transform, "niceness": self.niceness})

    # -- running --------------------------------------------------------------------------
    def start(self) -> RayAgentNodes:
        self.check()
        self._started = True
        self._drain.start()
        return self

    def _write_runs(self) -> None:
        """Ask every node for its next run; extend the dataset with each as it comes."""
        import ray

        actors = self.collector.remote_collectors
        pending = {actor.next.remote(): node for node, actor in enumerate(actors)}
        idle: list[int] = []
        while not self._stop.is_set():
            while idle and not self._paused.is_set():
                node = idle.pop()
                pending[actors[node].next.remote()] = node
            if not pending:
                time.sleep(0.05)
                continue
            ready, _ = ray.wait(list(pending), num_returns=1, timeout=0.5)
            for ref in ready:
                node = pending.pop(ref)
                try:
                    batch = ray.get(ref)
                except Exception as err:  # RayTaskError (it raised) or RayActorError (it died)
                    self._fail(node, err)
                    return
                if self._stop.is_set():
                    return
                try:
                    self._store(node, batch)
                except Exception as err:  # the learner's side: reported, never a silent stop
                    self._failure = AgentNodeError(node, f"sent a run the dataset refused "
                                                   f"({type(err).__name__}: {err})", None,
                                                   traceback.format_exc())
                    log.error("%s", self._failure)
                    return
                if self._paused.is_set():
                    idle.append(node)
                else:
                    pending[actors[node].next.remote()] = node

    def _store(self, node: int, reply) -> None:
        """Write one run's kept states; their first row carries the states the node saw and
        the runs it finished since its last stored state (runs that kept none included)."""
        self._pending[node][0] += int(reply["seen"])
        self._pending[node][1] += 1
        self.bytes_received += int(reply["wire_bytes"])
        self._runs_in[node] += 1
        states = reply["states"]
        if not states.numel():
            return
        self._layout[node] = int(states["layout_id"][-1])
        counts = torch.zeros(states.shape[0], 2, dtype=torch.int64)
        counts[0] = torch.tensor(self._pending[node])
        self._pending[node] = [0, 0]
        states.set(FILTERED_ON_NODE, TensorDict({"seen": counts[:, 0], "runs": counts[:, 1]},
                                                batch_size=states.shape))
        self.dataset.extend(states)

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

    def _fail(self, node: int, err: Exception) -> None:
        import ray

        reason = ("died (its Ray actor is gone)" if isinstance(err, ray.exceptions.RayActorError)
                  else f"raised {type(err).__name__}")
        status = None if not self._runs_in[node] else {
            "layout_id": self._layout[node], "seed": self.seeds[node],
            "episode": self._runs_in[node]}  # the run after the last one it sent
        self._failure = AgentNodeError(node, reason, status, str(err))
        log.error("%s", self._failure)

    @contextlib.contextmanager
    def pause(self):
        """Within the block no node starts a new run (the runs under way still arrive)."""
        self._paused.set()
        try:
            yield
        finally:
            self._paused.clear()

    def update_policy_weights_(self, weights=None) -> None:
        """Push the learner's weights to every node (their next run acts with them)."""
        self.check()
        self.collector.update_policy_weights_(weights)
        self._version += 1

    @property
    def collecting(self) -> bool:
        return not self._closed

    @property
    def policy_version(self) -> int:
        return self._version

    wait_until = AgentNodes.wait_until  # the same waits as local nodes (they call check)
    wait = AgentNodes.wait

    def check(self, learner_updates: int | None = None) -> None:
        """Raise a node's failure (:class:`AgentNodeError`); refresh the run counters."""
        if self._failure is not None:
            raise self._failure
        if not self._closed and time.monotonic() - self._refreshed > 0.5:
            self.refresh_runs()

    def refresh_runs(self) -> None:
        """Copy the nodes' run counters into the learner's schedule."""
        import ray

        counts = ray.get(self.counter.counts.remote())
        self.policy.schedule.runs[: len(counts)] = self.policy.schedule.runs.new_tensor(counts)
        self._refreshed = time.monotonic()

    def stats(self) -> dict:
        write_filter = write_filter_of(self.dataset)
        n = self.num_nodes
        return {
            "states_seen": None if write_filter is None else write_filter.seen[:n].tolist(),
            "states_kept": None if write_filter is None else write_filter.kept[:n].tolist(),
            "runs": self.policy.schedule.runs[:n].tolist(),
            "dataset_size": len(self.dataset), "policy_version": self.policy_version,
            "bytes_received": self.bytes_received}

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
        self._closed = True
        self._stop.set()
        if self._drain.is_alive():
            self._drain.join(self.shutdown_timeout)
        try:
            self.collector.shutdown(timeout=self.shutdown_timeout)
        except Exception as err:
            log.warning("shutting the Ray nodes down: %s", err)
        ray.kill(self.counter)
        self._commit_pending()
        if save:
            try:
                save_dataset(self.dataset)
            except ValueError:
                pass
        if self._owns_ray:
            ray.shutdown()

    def __enter__(self) -> RayAgentNodes:
        return self

    def __exit__(self, *exc) -> None:
        self.shutdown()
