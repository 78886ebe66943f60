"""Pieces that run inside agent-node worker processes: env wrapping, status and error reports.

Each node keeps two small files under ``<run_dir>/nodes/``:

* ``node-<i>.status.json`` — rewritten at every reset: node, env seed, episode, layout id;
* ``node-<i>.error.json`` — written once if the worker raises: the traceback plus the status.

The main process (:class:`collectors.nodes.AgentNodes`) watches them; files survive a worker
that dies without Python getting a chance to report (then only the status is known). Progress
goes through shared memory instead (a file write per step would cost too much): the node's
row of ``heartbeat.bin``, counters that every process maps (:func:`heartbeat_counts`) and the
node bumps at every env step (:class:`~collectors.watchdog.Heartbeat` reads them).
"""

from __future__ import annotations

import ctypes
import ctypes.util
import json
import os
import select
import signal
import threading
import time
import traceback
from pathlib import Path

import torch
from tensordict import TensorDictBase
from torchrl.collectors import Collector
from torchrl.data import Unbounded
from torchrl.envs import EnvBase
from torchrl.envs.transforms import InitTracker, Transform

from collectors.start import GL_THREAD_VARIABLES

#: Set in each worker by :class:`WorkerInit`; read by :class:`ReportingCollector`.
_WORKER = {"status_dir": None}


def status_path(status_dir: str | Path, node: int) -> Path:
    return Path(status_dir) / f"node-{node}.status.json"


def error_path(status_dir: str | Path, node: int) -> Path:
    return Path(status_dir) / f"node-{node}.error.json"


def read_json(path: Path) -> dict | None:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None


def write_json(path: Path, payload: dict) -> None:
    """Write atomically (rename), so a reader never sees half a file."""
    tmp = path.with_suffix(f".{os.getpid()}.tmp")
    tmp.write_text(json.dumps(payload))
    os.replace(tmp, path)




class WorkerInit:
    """Runs first in each worker: caps torch threads and records the status dir.

    Args:
        status_dir: where the node's status and error files go.
        threads: torch threads per worker (the renderer/BLAS caps come from
            :func:`child_environment`; set here too for anything loaded later).
        nice: CPU niceness added to the worker (0: as the main process).
    """

    def __init__(self, status_dir: str | Path, threads: int = 1, nice: int = 0):
        self.status_dir, self.threads, self.nice = str(status_dir), int(threads), int(nice)
        self.parent = os.getpid()

    def __call__(self) -> None:
        die_with_parent(self.parent)
        # A terminal's Ctrl-C reaches the whole process group: the main process stops the nodes.
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        if self.nice:
            os.nice(self.nice)
        for name in GL_THREAD_VARIABLES:
            os.environ.setdefault(name, str(self.threads))
        torch.set_num_threads(self.threads)
        _WORKER["status_dir"] = self.status_dir


def die_with_parent(parent: int) -> None:
    """Make this worker exit when the main process ``parent`` dies (even by ``kill -9``), on
    Linux.

    Otherwise orphaned nodes would go on writing into the dataset of a dead run, which a
    resumed run reopens. A spawned worker's parent is the main process: the kernel's
    parent-death signal does it. A fork-server child's parent is the server, which stays up
    while any child holds its "alive" pipe (each child does): such a child watches the main
    process itself (a pidfd, or a poll every 0.5 s where there is none). Elsewhere a no-op.
    """
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        libc.prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        return
    if os.getppid() == parent:
        return
    if not _alive(parent):  # the parent died before this could take effect
        os._exit(1)
    threading.Thread(target=_exit_when_gone, args=(parent,), daemon=True,
                     name="mindagger-parent-watch").start()


def _exit_when_gone(pid: int) -> None:
    try:
        fd = os.pidfd_open(pid)
    except ProcessLookupError:
        fd = None
    except (AttributeError, OSError):  # no pidfd (kernel < 5.3): poll
        while _alive(pid):
            time.sleep(0.5)
        fd = None
    if fd is not None:
        select.select([fd], [], [])  # readable once the process has exited
    os.kill(os.getpid(), signal.SIGKILL)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


#: Columns of a node's heartbeat row: env steps in all, steps into the current run, resets, and
#: when it last moved (``time.monotonic_ns()``: one clock for every process of the host).
STEPS, RUN_STEP, RESETS, MOVED_NS = 0, 1, 2, 3
_COLUMNS = 4
_STEP, _RESET = torch.tensor([1, 1, 0, 0]), torch.tensor([0, 0, 1, 0])
_MAPPED: dict[tuple[str, int], torch.Tensor] = {}


def heartbeat_counts(path: str | Path, num_nodes: int | None = None) -> torch.Tensor:
    """The heartbeat counters ``[nodes, 4]`` mapped (shared) from the file ``path``.

    With ``num_nodes``, the file is made first, of real zero bytes (a node's write into it
    never needs disk space). Env factories reach the workers cloudpickled, which copies
    tensors; a file mapping is shared whatever carries its path.
    """
    if num_nodes is not None:
        Path(path).write_bytes(bytes(int(num_nodes) * _COLUMNS * 8))
    size = os.path.getsize(path) // 8
    return torch.from_file(str(path), shared=True, size=size, dtype=torch.int64).view(-1, _COLUMNS)


def _heartbeat_row(path: str, node: int) -> torch.Tensor:
    row = _MAPPED.get((path, node))
    if row is None:
        row = _MAPPED[(path, node)] = heartbeat_counts(path)[node]
    return row


class NodeStamp(Transform):
    """Stamps ``"node_id"`` on every state, records the node's status at each reset and counts
    its progress.

    Args:
        node: the node id.
        seed: the env seed of this node (reported with failures).
        status_dir: where ``node-<node>.status.json`` is written (``None``: no file).
        heartbeat: the file of the heartbeat counters (:func:`heartbeat_counts`: columns
            :data:`STEPS`, :data:`RUN_STEP`, :data:`RESETS`, :data:`MOVED_NS`) whose row
            ``node`` this bumps (``None``: none).
    """

    def __init__(self, node: int, seed: int, status_dir: str | Path | None = None,
                 heartbeat: str | Path | None = None):
        super().__init__(in_keys=[], out_keys=["node_id"])
        self.node, self.seed = int(node), int(seed)
        self.status_dir = None if status_dir is None else str(status_dir)
        self.heartbeat = None if heartbeat is None else str(heartbeat)
        self.episodes = 0

    @property
    def beat(self) -> torch.Tensor | None:
        """This node's heartbeat row (mapped once per process)."""
        return None if self.heartbeat is None else _heartbeat_row(self.heartbeat, self.node)

    def _stamp(self, tensordict: TensorDictBase) -> TensorDictBase:
        tensordict.set("node_id", torch.full(tensordict.batch_size, self.node, dtype=torch.int64))
        return tensordict

    def _step(self, tensordict, next_tensordict):
        if self.heartbeat is not None:
            beat = self.beat
            beat.add_(_STEP)
            beat[MOVED_NS] = time.monotonic_ns()
        return self._stamp(next_tensordict)

    def _reset(self, tensordict, tensordict_reset):
        layout = tensordict_reset.get("layout_id", None)
        self.episodes += 1
        if self.heartbeat is not None:
            beat = self.beat
            beat[RUN_STEP] = 0
            beat.add_(_RESET)
            beat[MOVED_NS] = time.monotonic_ns()
        if self.status_dir is not None:
            write_json(status_path(self.status_dir, self.node), {
                "node": self.node, "seed": self.seed, "episode": self.episodes - 1,
                "layout_id": None if layout is None else int(layout.reshape(-1)[0]),
                "pid": os.getpid(), "time": time.time()})
        return self._stamp(tensordict_reset)

    def transform_observation_spec(self, observation_spec):
        observation_spec["node_id"] = Unbounded(shape=observation_spec.shape, dtype=torch.int64,
                                                device=observation_spec.device)
        return observation_spec


class NodeEnvFactory:
    """Builds one node's env: ``env_factory(seed=seed)`` + ``InitTracker`` + :class:`NodeStamp`.

    Args:
        env_factory: callable returning a TorchRL ``EnvBase``; called with ``seed=<int>``.
        node: node id.
        seed: env seed of this node.
        status_dir, heartbeat: see :class:`NodeStamp`.
    """

    def __init__(self, env_factory, node: int, seed: int, status_dir: str | Path | None = None,
                 heartbeat: str | Path | None = None):
        self.env_factory, self.node, self.seed = env_factory, int(node), int(seed)
        self.status_dir, self.heartbeat = status_dir, heartbeat

    def __call__(self) -> EnvBase:
        env = self.env_factory(seed=self.seed)
        if not isinstance(env, EnvBase):
            raise TypeError(f"env_factory must return a TorchRL EnvBase, got {type(env).__name__}.")
        env = env.append_transform(InitTracker())
        return env.append_transform(NodeStamp(self.node, self.seed, self.status_dir,
                                              self.heartbeat))


class ReportingCollector(Collector):
    """The workers' inner collector: writes the traceback of any error before re-raising."""

    def __iter__(self):
        try:
            yield from super().__iter__()
        except Exception as err:
            self._report(err)
            raise

    def _report(self, err: Exception) -> None:
        status_dir, node = _WORKER["status_dir"], self.worker_idx
        if status_dir is None or node is None:
            return
        try:
            write_json(error_path(status_dir, node), {
                "node": node, "exception": f"{type(err).__name__}: {err}",
                "traceback": traceback.format_exc(),
                "status": read_json(status_path(status_dir, node)), "pid": os.getpid(),
                "time": time.time()})
        except OSError:  # a full disk: the watchdog reports the exit and the free space
            pass
