"""What every family's agent nodes on Ray share (``nodes.backend=ray``): joining the cluster,
one TorchRL ``RayCollector`` whose remote ``Collector`` workers are the nodes, a thread that
asks each node for its next batch and hands each reply to the family (:meth:`RayNodeSet._take`),
weight pushes that never block the learner, and the replacement of a node that died
(``nodes.restart=true``).

**Weights.** TorchRL's Ray weight sync (``RayWeightSyncScheme``) sends a push as a Ray call on
each node's actor plus a gloo transfer; the actor runs it after the batch it is collecting (an
actor runs one call at a time, and a node's env renders on the actor's own thread, so the
push cannot run beside it). :meth:`RayNodeSet.update_policy_weights_` therefore only takes a
copy of the weights; a pusher thread sends the newest copy as soon as the previous push has
landed everywhere. A node starts each batch with the newest weights that reached it (seed
000's nodes pull the weights at the start of each run); the learner never waits for a node.

**A node that dies** (its Ray actor is gone: killed, out of memory, its machine lost) is seen
by the collecting thread as soon as Ray fails the node's pending call (well within 10 s when
its raylet notices the process exit; an unreachable machine takes Ray's health check,
about 30 s by default). Without ``restart`` the error is kept and raised by :meth:`check` as
an :class:`~collectors.watchdog.AgentNodeError` naming the node, with Ray's traceback. With it
the node gets a new actor with the current weights and a new env seed (``seed + restarts x
RESEED``), the weight sync is rebuilt over the new set of actors (a new gloo group: the old
one holds the dead rank), and collection goes on; what the dead node had sent is kept, the
batch it was collecting is lost. A node that *raised* is a bug in its code or its world and is
reported, never restarted.
"""

from __future__ import annotations

import logging
import os
import threading
import time
import traceback

from tensordict import TensorDict

from collectors._worker import NodeEnvFactory
from collectors.nodes import node_seeds
from collectors.watchdog import AgentNodeError

log = logging.getLogger(__name__)

#: A replaced node's env seed moves on by this much per restart (a fresh stream of worlds).
RESEED = 1_000_003
#: Restarts one node may take; one more death is reported as a failure.
MAX_RESTARTS = 5
#: Seconds a node's first batch may take beyond ``stall_seconds``: Ray starts its actor, which
#: builds its env (about 20 s on a loaded 2-core machine).
STARTUP_SECONDS = 120.0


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


class RayNodeSet:
    """N nodes as the remote ``collector_class`` workers of one TorchRL ``RayCollector``.

    A family subclasses it with :meth:`_take` (what to do with one node's reply, in the
    collecting thread) and, if the nodes must not be asked for more, :meth:`_holding`.

    Args:
        env_factory: picklable callable returning a TorchRL ``EnvBase`` (``seed=`` keyword).
        policy: the nodes' TensorDict policy (the learner's acting copy).
        num_nodes, seed: node ``i`` gets env seed ``node_seeds(seed, num_nodes)[i]``.
        address: the Ray cluster ('local': start one here; 'auto'; 'host:port').
        num_cpus_per_node: CPUs Ray reserves for each node's actor.
        restart: replace a node whose actor died (see the module's text).
        stall_seconds: a node whose batch takes longer is hung or unreachable: reported, or
            with ``restart`` killed and replaced.
        shutdown_timeout: bound on :meth:`shutdown` in seconds.
        collector_kwargs: keyword arguments of each node's ``collector_class``.
        frames_per_batch, max_steps_per_run: of each node's collector.
    """

    collector_class = None  # set by the family

    def __init__(self, env_factory, policy, *, num_nodes: int, seed: int, address: str,
                 num_cpus_per_node: float, restart: bool, shutdown_timeout: float,
                 collector_kwargs: dict, frames_per_batch: int,
                 max_steps_per_run: int | None = None, stall_seconds: float = 60.0):
        ray = ray_module()
        self.env_factory, self.policy, self.num_nodes = env_factory, policy, int(num_nodes)
        self.seeds = node_seeds(seed, self.num_nodes)
        self.restart, self.restarts = bool(restart), [0] * self.num_nodes
        self.shutdown_timeout, self.stall_seconds = shutdown_timeout, float(stall_seconds)
        self._owns_ray = connect(address)
        self._failure: AgentNodeError | None = None
        self._closed = self._started = False
        self._version = 0
        self._remote_config = {"num_cpus": num_cpus_per_node, "num_gpus": 0,
                               "memory": 2 * 1024 ** 3,
                               "runtime_env": {"env_vars": node_environment()}}
        from torchrl.collectors.distributed import RayCollector

        with self._pickling():
            self.collector = RayCollector(
                [NodeEnvFactory(env_factory, i, s) for i, s in enumerate(self.seeds)], policy,
                collector_class=self.collector_class, frames_per_batch=frames_per_batch,
                total_frames=2 ** 62, max_frames_per_traj=max_steps_per_run, sync=False,
                num_collectors=self.num_nodes, remote_configs=self._remote_config,
                collector_kwargs=collector_kwargs)
        self._stop, self._paused = threading.Event(), threading.Event()
        self._push_wanted, self._push_lock = threading.Event(), threading.Lock()
        self._weights, self._rewire = None, False
        self._drain = threading.Thread(target=self._serve, name="ray-nodes", daemon=True)
        self._pusher = threading.Thread(target=self._push, name="ray-weights", daemon=True)

    def _pickling(self):
        """A context in which the policy is pickled for a node (the family may swap parts)."""
        import contextlib

        return contextlib.nullcontext()

    # -- the family's part ------------------------------------------------------------------
    def _take(self, node: int, reply) -> None:
        raise NotImplementedError

    def _holding(self) -> bool:
        """True while no node may be asked for a new batch."""
        return self._paused.is_set()

    # -- running ----------------------------------------------------------------------------
    def start(self):
        self.check()
        if not self._started:
            self._started = True
            self._drain.start()
            self._pusher.start()
        return self

    def _serve(self) -> None:
        """Ask every node for its next batch; hand each to :meth:`_take` as it comes."""
        import ray

        actors = self.collector.remote_collectors
        pending: dict = {}  # the call under way -> (node, when it may be called stalled)
        fresh = set(range(self.num_nodes))  # nodes whose actor has not sent yet

        def ask(node: int) -> None:
            grace = STARTUP_SECONDS if node in fresh else 0.0  # Ray starts it, it builds its env
            pending[actors[node].next.remote()] = (node, time.monotonic() + grace)

        for node in range(self.num_nodes):
            ask(node)
        idle: list[int] = []
        while not self._stop.is_set():
            while idle and not self._holding():
                ask(idle.pop())
            if not pending:
                time.sleep(0.05)
                continue
            ready, _ = ray.wait(list(pending), num_returns=1, timeout=0.5)
            if not ready and not self._stalled(pending):
                return
            for ref in ready:
                node, _ = pending.pop(ref)
                try:
                    reply = ray.get(ref)
                except Exception as err:  # RayTaskError (it raised) or RayActorError (it died)
                    if self._stop.is_set() or not self._lost(node, err):
                        return
                    fresh.add(node)
                    ask(node)  # its replacement
                    continue
                fresh.discard(node)
                if self._stop.is_set():
                    return
                try:
                    self._take(node, reply)
                except Exception as err:  # the learner's side: reported, never a silent stop
                    self._failure = AgentNodeError(node, f"sent a batch the learner refused "
                                                   f"({type(err).__name__}: {err})", None,
                                                   traceback.format_exc())
                    log.error("%s", self._failure)
                    return
                if self._holding():
                    idle.append(node)
                else:
                    ask(node)

    def _stalled(self, pending: dict) -> bool:
        """A node that sent nothing for ``stall_seconds`` is hung or unreachable: with
        ``restart`` its actor is killed (and so replaced); else the failure is kept (False)."""
        import ray

        now = time.monotonic()
        for node, asked in pending.values():
            if now - asked < self.stall_seconds:
                continue
            if self.restart and self.restarts[node] < MAX_RESTARTS:
                log.warning("Agent node %d sent nothing for %.0f s; killing its actor to "
                            "replace it", node, now - asked)
                ray.kill(self.collector.remote_collectors[node], no_restart=True)
                continue  # its call now fails as a death: _lost replaces it
            self._failure = AgentNodeError(node, f"sent nothing for {now - asked:.0f} s "
                                           "(hung, or its machine is unreachable)",
                                           self._status(node))
            log.error("%s", self._failure)
            return False
        return True

    def _status(self, node: int) -> dict | None:
        """Where the node was (:class:`AgentNodeError`'s status); the family may know."""
        return None

    def _lost(self, node: int, err: Exception) -> bool:
        """A node's call failed: replace it (True) or keep the failure for :meth:`check`."""
        import ray

        died = isinstance(err, ray.exceptions.RayActorError)
        reason = "died (its Ray actor is gone)" if died else f"raised {type(err).__name__}"
        if died and self.restart and self.restarts[node] < MAX_RESTARTS:
            self.seeds[node] += RESEED
            self.collector.remote_collectors[node] = self._spawn(node)
            with self._push_lock:  # the next push goes to the new set of actors
                self._rewire = True
                self.restarts[node] += 1
            self._push_wanted.set()
            log.warning("Agent node %d %s; replaced (restart %d), env seed %d: %s", node, reason,
                        self.restarts[node], self.seeds[node], err)
            return True
        if died and self.restart:
            reason += f" after {MAX_RESTARTS} restarts"
        self._failure = AgentNodeError(node, reason, self._status(node), str(err))
        log.error("%s", self._failure)
        return False

    def _spawn(self, node: int):
        """A new actor for node ``node``: its collector with the current weights."""
        collector = self.collector
        kwargs = dict(collector.collector_kwargs[node], worker_idx=node)
        remote = collector.collector_class.as_remote(self._remote_config).remote
        with self._pickling():
            return collector._make_collector(
                remote, env_maker=NodeEnvFactory(self.env_factory, node, self.seeds[node]),
                policy=self.policy, other_params=kwargs)

    def pause(self):
        """Within the block no node starts a new batch (the ones under way still arrive)."""
        import contextlib

        @contextlib.contextmanager
        def paused():
            self._paused.set()
            try:
                yield
            finally:
                self._paused.clear()

        return paused()

    # -- weights ----------------------------------------------------------------------------
    def update_policy_weights_(self, weights=None) -> None:
        """Queue the learner's weights for every node (the pusher thread sends the newest)."""
        self.check()
        if weights is None:
            weights = TensorDict.from_module(self.collector.policy).data.clone()
        with self._push_lock:
            self._version += 1
            self._weights = (weights, self._version)
        self._push_wanted.set()

    def _push(self) -> None:
        """The pusher thread: rebuild the weight sync after a replacement, send the newest."""
        while not self._stop.is_set():
            if not self._push_wanted.wait(0.5):
                continue
            self._push_wanted.clear()
            with self._push_lock:
                weights, rewire = self._weights, self._rewire
                self._weights, self._rewire = None, False
            try:
                if rewire:
                    self._rebuild_weight_sync()
                if weights is not None:
                    self._send(*weights)
            except Exception as err:  # a node died under it: the collecting thread sees it
                if self._stop.is_set():
                    return
                log.warning("a weight push failed (%s: %s); it is sent again to the nodes "
                            "then alive", type(err).__name__, err)
                with self._push_lock:  # unless newer weights came meanwhile
                    self._weights = self._weights or weights
                time.sleep(1.0)

    def _send(self, weights, version: int) -> None:
        """One push; the nodes stamp what they collect with ``version`` (the learner's count of
        pushes, so a push that a newer one overtook leaves no gap in the lag)."""
        scheme = (self.collector._weight_sync_schemes or {}).get("policy")
        if hasattr(scheme, "_set_model_version"):
            scheme._set_model_version(version)
        self.collector.update_policy_weights_(weights)

    def _rebuild_weight_sync(self) -> None:
        """A new ``RayWeightSyncScheme`` over the current actors (a new gloo group)."""
        import ray
        from torchrl.weight_update import RayWeightSyncScheme

        collector = self.collector
        old = (collector._weight_sync_schemes or {}).get("policy")
        scheme = RayWeightSyncScheme()
        actors = list(collector.remote_collectors)
        scheme.init_on_sender(model_id="policy", remote_collectors=actors,
                              model=collector.policy, context=collector)
        ray.get([a.register_scheme_receiver.remote({"policy": scheme}, synchronize_weights=False)
                 for a in actors])
        collector._weight_sync_schemes = {"policy": scheme}
        collector._weight_sync_initialized = False  # the next push connects the new group
        if old is not None:
            try:
                old.shutdown()
            except Exception as err:
                log.debug("closing the old weight sync: %s", err)

    @property
    def collecting(self) -> bool:
        return not self._closed

    @property
    def policy_version(self) -> int:
        return self._version

    def check(self, learner_updates: int | None = None) -> None:
        """Raise a node's failure (:class:`AgentNodeError`)."""
        if self._failure is not None:
            raise self._failure

    # -- shutdown ---------------------------------------------------------------------------
    def _stop_nodes(self) -> bool:
        """Stop both threads and the actors; False if already stopped."""
        if self._closed:
            return False
        self._closed = True
        self._stop.set()
        self._push_wanted.set()
        for thread in (self._drain, self._pusher):
            if thread.is_alive():
                thread.join(self.shutdown_timeout)
        try:
            self.collector.shutdown(timeout=self.shutdown_timeout)
        except Exception as err:
            log.warning("shutting the Ray nodes down: %s", err)
        return True

    def _leave(self) -> None:
        if self._owns_ray:
            ray_module().shutdown()

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.shutdown()
