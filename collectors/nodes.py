"""Agent nodes (seed 000 Figure 3): a TorchRL ``MultiAsyncCollector`` writing into the dataset.

Each worker process is one agent node. It runs the :class:`~collectors.policy.MixturePolicy`
on its own env (own seed, a random training layout each run), refreshes the learner's weights
at the start of each run, and writes every finished run's kept states straight into the
central replay buffer (``trajs_per_batch=1``: Algorithm 1 appends D_n after the run).
The learner pushes weights with :meth:`AgentNodes.update_policy_weights_`; every stored state
carries the version of the weights that acted (``track_policy_version``).

Failures: a watchdog thread polls the workers; a worker that raises, dies (the signal named:
SIGBUS from a memmap write on a full disk says so) or makes no progress for ``stall_seconds``
(:class:`~collectors.watchdog.Heartbeat`; it is then killed, which frees the dataset lock it
may hold) is reported as an :class:`AgentNodeError` (reason + layout/seed of its run,
traceback) by :meth:`AgentNodes.check`, by :meth:`AgentNodes.wait_until` and by the weight
push, within ``watchdog_interval`` seconds. A node that dies mid-write leaves the dataset
consistent (:mod:`collectors.store`). Shutdown is bounded by ``shutdown_timeout`` (graceful,
then terminate, then kill).
"""

from __future__ import annotations

import logging
import tempfile
import threading
import time
from pathlib import Path
from typing import Callable

import numpy as np
from torchrl.collectors import MultiAsyncCollector
from torchrl.data import ReplayBuffer
from torchrl.envs import EnvBase
from torchrl.weight_update import SharedMemWeightSyncScheme

from collectors import _worker
from collectors import start as _start
from collectors.dataset import dataset_dir, save_dataset, write_filter_of
from collectors.policy import MixturePolicy
from collectors.watchdog import AgentNodeError, Heartbeat, death_reason

log = logging.getLogger(__name__)


def node_seeds(seed: int, num_nodes: int) -> list[int]:
    """Independent env seeds for ``num_nodes`` nodes, derived from one run seed."""
    states = np.random.SeedSequence(int(seed)).spawn(num_nodes)
    return [int(s.generate_state(1, np.uint32)[0]) for s in states]


class AgentNodes:
    """N agent-node worker processes around a TorchRL ``MultiAsyncCollector``.

    Args:
        env_factory: callable returning a TorchRL ``EnvBase``, called in each worker as
            ``env_factory(seed=<node seed>)``; it should draw a random training layout at each
            reset (``envs.make_env(layout=None, ...)`` does). Wrap options with
            ``functools.partial``.
        policy: the :class:`~collectors.policy.MixturePolicy` (its learner is the module
            whose weights are pushed).
        dataset: the central replay buffer (:func:`collectors.make_dataset`), already
            initialised; workers write into it directly.
        num_nodes: number of worker processes.
        seed: run seed; node ``i`` gets env seed ``node_seeds(seed, num_nodes)[i]`` and the
            policy draws from a generator seeded with ``(policy.seed, i)``.
        run_dir: where node status/error files go (``run_dir/nodes``); default: the dataset's
            run directory, or a temporary directory for other buffers.
        frames_per_batch: env steps a worker takes between two looks at its control pipe (a
            smaller value makes pause/shutdown more responsive; runs span several chunks).
        max_steps_per_run: cut a run after this many steps (``None``: the env's own limit).
        worker_threads: torch/BLAS threads per worker (``OMP_NUM_THREADS`` etc.); the renderer
            draws in the worker's own thread (``LP_NUM_THREADS=0`` unless the user set it).
        worker_nice: CPU niceness added to each worker process: above 0, the workers yield
            the CPU to the learner (nice 0) when something else (an evaluation) wants it too.
        watchdog_interval: seconds between two health checks of the workers.
        stall_seconds: a node that owes env steps and takes none for this long is reported
            (:class:`~collectors.watchdog.Heartbeat`) and killed.
        shutdown_timeout: bound on :meth:`shutdown` in seconds.
        weight_push_timeout: bound on one weight push; a push that does not return in time
            raises the failure of a dead node, or ``TimeoutError``.
        **collector_kwargs: passed to ``MultiAsyncCollector``, e.g. ``num_threads``: the torch
            threads of the main process (the learner) while the nodes run; TorchRL's default
            is max(1, current torch threads − workers), i.e. 1 on 2 cores with 2 nodes.
    """

    def __init__(self, env_factory: Callable[..., EnvBase], policy: MixturePolicy,
                 dataset: ReplayBuffer, *, num_nodes: int = 2, seed: int = 0,
                 run_dir: str | Path | None = None, frames_per_batch: int = 32,
                 max_steps_per_run: int | None = None, worker_threads: int = 1,
                 worker_nice: int = 0, watchdog_interval: float = 0.5,
                 stall_seconds: float = 60.0, shutdown_timeout: float = 10.0,
                 weight_push_timeout: float = 30.0, **collector_kwargs):
        self._check_args(env_factory, policy, dataset, num_nodes)
        self.policy, self.dataset, self.num_nodes = policy, dataset, int(num_nodes)
        self.status_dir = self._status_dir(run_dir, dataset)
        self.seeds = node_seeds(seed, self.num_nodes)
        self.shutdown_timeout, self.weight_push_timeout = shutdown_timeout, weight_push_timeout
        self.frames_per_batch = int(frames_per_batch)
        self.heartbeat = Heartbeat(self.status_dir / "heartbeat.bin", self.num_nodes,
                                   stall_seconds)
        self._failure: AgentNodeError | None = None
        self._closed = self._started = False
        self._version = 0
        self.worker_nice = int(worker_nice)
        self.collector = self._make_collector(env_factory, frames_per_batch, max_steps_per_run,
                                              worker_threads, collector_kwargs)
        self._stop, self._poll_lock = threading.Event(), threading.Lock()
        self._watchdog = threading.Thread(target=self._watch, args=(watchdog_interval,),
                                          name="agent-node-watchdog", daemon=True)
        self._watchdog.start()

    def _make_collector(self, env_factory, frames_per_batch, max_steps_per_run, worker_threads,
                        collector_kwargs) -> MultiAsyncCollector:
        # A sampling generator set on the buffer (make_dataset(seed=...)) is held by its
        # storage, sampler and writer, which torch fails to pickle into spawned workers
        # ("unable to resize file"); workers never sample, so detach it while they start.
        # ReplayBuffer has set_rng() but no getter, hence the private read.
        rng = getattr(self.dataset, "_rng", None)
        if rng is not None:
            self.dataset.set_rng(None)
        scheme = self._scheme = SharedMemWeightSyncScheme()
        try:
            with _start.global_start_method(), _start.child_environment(worker_threads):
                return self._spawn(env_factory, frames_per_batch, max_steps_per_run,
                                   worker_threads, scheme, collector_kwargs)
        except BaseException:
            # Shut the scheme down now: left to the garbage collector at interpreter exit,
            # torchrl 0.14.1's scheme starts a queue thread there and the process hangs.
            scheme.shutdown()
            raise
        finally:
            if rng is not None:
                self.dataset.set_rng(rng)

    def _spawn(self, env_factory, frames_per_batch, max_steps_per_run, worker_threads, scheme,
               collector_kwargs) -> MultiAsyncCollector:
        return MultiAsyncCollector(
            [_worker.NodeEnvFactory(env_factory, i, s, self.status_dir, self.heartbeat.path)
             for i, s in enumerate(self.seeds)],
            self.policy, frames_per_batch=frames_per_batch, total_frames=-1,
            max_frames_per_traj=max_steps_per_run, track_policy_version=True,
            init_fn=_worker.WorkerInit(self.status_dir, worker_threads, self.worker_nice),
            collector_class=_worker.ReportingCollector, weight_sync_schemes={"policy": scheme},
            auto_register_policy_transforms=False, **self._delivery_kwargs(), **collector_kwargs)

    def _delivery_kwargs(self) -> dict:
        """Where batches go: whole runs, compact, straight into the dataset."""
        return {"replay_buffer": self.dataset, "trajs_per_batch": 1, "compact_obs": True}

    # -- construction helpers -------------------------------------------------------------
    @staticmethod
    def _check_args(env_factory, policy, dataset, num_nodes) -> None:
        if not callable(env_factory):
            raise TypeError("env_factory must be a callable returning a TorchRL EnvBase "
                            "(e.g. functools.partial(envs.make_env, image_size=(60, 160))).")
        if not isinstance(policy, MixturePolicy):
            raise TypeError(f"policy must be a collectors.MixturePolicy, got "
                            f"{type(policy).__name__}.")
        if not isinstance(dataset, ReplayBuffer) or not getattr(dataset.storage, "initialized",
                                                                 True):
            raise ValueError("dataset must be an initialised TorchRL ReplayBuffer; build it with "
                             "collectors.make_dataset(run_dir, image_size, ...).")
        if int(num_nodes) < 1 or int(num_nodes) > policy.schedule.max_nodes:
            raise ValueError(f"num_nodes must be in [1, {policy.schedule.max_nodes}] (the "
                             f"schedule's max_nodes), got {num_nodes}.")

    @staticmethod
    def _status_dir(run_dir, dataset) -> Path:
        if run_dir is None:
            try:
                run_dir = dataset_dir(dataset).parent
            except ValueError:
                run_dir = tempfile.mkdtemp(prefix="agent-nodes-")
        status_dir = Path(run_dir) / "nodes"
        status_dir.mkdir(parents=True, exist_ok=True)
        for old in status_dir.glob("node-*.json"):  # reports of a previous session
            old.unlink()
        return status_dir

    # -- running --------------------------------------------------------------------------
    def start(self) -> AgentNodes:
        """Let the nodes run free, writing into the dataset until :meth:`shutdown`."""
        self.check()
        self.collector.start()
        self._started = True
        return self

    def update_policy_weights_(self, weights=None) -> None:
        """Push the learner's current weights (or ``weights``) to every node.

        Nodes pick them up at the start of their next run. Raises :class:`AgentNodeError`
        if a node has failed, also one that hangs while the push waits for it (the wait
        outlasts ``stall_seconds``), else ``TimeoutError`` after ``weight_push_timeout``.
        """
        self.check()
        error: list[BaseException] = []

        def push():
            try:
                self.collector.update_policy_weights_(weights)
            except BaseException as err:  # re-raised in the caller's thread
                error.append(err)

        pusher = threading.Thread(target=push, name="agent-node-weight-push", daemon=True)
        pusher.start()
        wait = max(self.weight_push_timeout, self.heartbeat.stall_seconds + 1.0)
        deadline = time.monotonic() + wait
        while pusher.is_alive() and time.monotonic() < deadline:
            pusher.join(0.25)
            self.check()  # a node that died or hangs while we wait for its acknowledgement
        if pusher.is_alive():
            self._poll()
            self.check()
            raise TimeoutError(f"The weight push did not finish in {wait:g} s.")
        if error:
            raise error[0]
        self._version += 1

    @property
    def collecting(self) -> bool:
        """Whether the nodes still run (false after :meth:`shutdown`)."""
        return not self._closed

    @property
    def policy_version(self) -> int:
        """Number of weight pushes so far: the version nodes stamp once they have the weights.

        (The parent-side ``collector.policy_version`` of TorchRL does not count pushes to
        process workers; each worker bumps its own stamp once per push.)
        """
        return self._version

    def wait_until(self, condition: Callable[[], bool], timeout: float,
                   interval: float = 0.05) -> None:
        """Block until ``condition()`` is true; raise a node failure or ``TimeoutError``."""
        deadline = time.monotonic() + timeout
        while not condition():
            self.check()
            if time.monotonic() > deadline:
                raise TimeoutError(f"Condition not met within {timeout} s: {self.stats()}.")
            time.sleep(interval)
        self.check()

    def stats(self) -> dict:
        """States seen/kept per node, runs started per node, and the dataset size."""
        write_filter = write_filter_of(self.dataset)
        n = self.num_nodes
        return {
            "states_seen": None if write_filter is None else write_filter.seen[:n].tolist(),
            "states_kept": None if write_filter is None else write_filter.kept[:n].tolist(),
            "runs": self.policy.schedule.runs[:n].tolist(),
            "dataset_size": len(self.dataset), "policy_version": self.policy_version}

    # -- checkpoint -----------------------------------------------------------------------
    def state_dict(self) -> dict:
        """Schedule counters and policy version (the dataset saves itself: save_dataset)."""
        return {"schedule": self.policy.schedule.state_dict(),
                "policy_version": self.policy_version}

    def load_state_dict(self, state_dict: dict) -> None:
        """Restore the schedule counters (in place: running workers see them at once).

        Policy versions are not restored: worker stamps count the weight pushes of the
        current session, from 0 (``episode_id``/``node_id`` tell sessions' states apart).
        """
        self.policy.schedule.load_state_dict(state_dict["schedule"])

    # -- failures -------------------------------------------------------------------------
    def check(self, learner_updates: int | None = None) -> None:
        """Raise the first node failure seen (:class:`AgentNodeError`), if any.

        ``learner_updates`` is for the nodes of the reproducible mode
        (:class:`collectors.sync_nodes.SyncAgentNodes`), which take their turns there; free-running
        nodes ignore it."""
        if self._failure is None and not self._closed:
            self._poll()
        if self._failure is not None:
            raise self._failure

    def wait(self) -> None:
        """Give the nodes a moment to write (the learner has too few states to sample)."""
        self.check()
        if self._closed:
            raise RuntimeError("the nodes were shut down before the dataset could be sampled")
        time.sleep(0.1)

    def _watch(self, interval: float) -> None:
        while not self._stop.wait(interval):
            if self._poll():
                return

    def _poll(self) -> bool:
        with self._poll_lock:  # the watchdog and the caller's thread both poll
            if self._failure is not None:
                return True
            failure = next(filter(None, map(self._node_failure, range(self.num_nodes))), None)
            failure = failure or self._stall()
            if failure is not None:
                self._failure = failure
                log.error("%s", failure)
            return failure is not None

    def _node_failure(self, node: int) -> AgentNodeError | None:
        report = _worker.read_json(_worker.error_path(self.status_dir, node))
        if report is not None:
            return AgentNodeError(node, f"raised {report['exception']}", report.get("status"),
                                  report.get("traceback", ""))
        proc = self._proc(node)
        if proc is None or self._closed or _alive(proc):
            return None
        time.sleep(0.2)  # an error file may still be on its way
        report = _worker.read_json(_worker.error_path(self.status_dir, node))
        if report is not None:
            return self._node_failure(node)
        status = _worker.read_json(_worker.status_path(self.status_dir, node))
        return AgentNodeError(node, death_reason(proc.exitcode, self._data_dir()), status)

    def _stall(self) -> AgentNodeError | None:
        """The node stalled longest (others may only wait for the lock it holds), killed."""
        if self._closed:
            return None
        node = self.heartbeat.longest_stalled(self._owes)
        if node is None:
            return None
        proc = self._proc(node)
        if proc is not None and _alive(proc):
            proc.kill()  # the kernel frees the dataset lock it may hold; SIGKILL ends SIGSTOP
        status = _worker.read_json(_worker.status_path(self.status_dir, node))
        return AgentNodeError(node, self.heartbeat.reason(node), status)

    def _owes(self, node: int) -> bool:
        """Whether node ``node`` should be stepping now (free-running nodes: once started)."""
        return self._started

    def _proc(self, node: int):
        procs = getattr(self.collector, "procs", [])
        return procs[node] if node < len(procs) else None

    def _data_dir(self) -> Path:
        """The directory the nodes write (named in a failure that may be a full disk)."""
        try:
            return dataset_dir(self.dataset)
        except (ValueError, AttributeError):
            return self.status_dir.parent

    # -- shutdown -------------------------------------------------------------------------
    def shutdown(self, save: bool = True) -> None:
        """Stop the workers (bounded by ``shutdown_timeout``) and save the dataset state.

        Idempotent; never raises for a failed node (call :meth:`check` for that).
        """
        if self._closed:
            return
        self._poll()
        self._closed = True
        self._stop.set()
        self.collector.shutdown(timeout=self.shutdown_timeout, raise_on_error=False)
        # Shut the weight-sync scheme down now: left to the garbage collector at interpreter
        # exit, torchrl 0.14.1's scheme starts a queue thread there and the process hangs.
        self._scheme.shutdown()
        if save:
            try:
                save_dataset(self.dataset)
            except ValueError:  # not a make_dataset buffer: nothing to save
                pass

    def __enter__(self) -> AgentNodes:
        return self

    def __exit__(self, *exc) -> None:
        self.shutdown()


def _alive(proc) -> bool:
    try:
        return proc.is_alive()
    except ValueError:  # the process object was closed by the collector: it is gone
        return True  # ...after a report the collector already handled; not a new failure


def make_agent_nodes(env_factory, policy, dataset, **kwargs) -> AgentNodes:
    """Build :class:`AgentNodes` (same arguments); ``.collector`` is the MultiAsyncCollector."""
    return AgentNodes(env_factory, policy, dataset, **kwargs)
