"""What every family's agent nodes on Ray share (``nodes.backend=ray``): joining the cluster,
one TorchRL ``RayCollector`` whose remote ``Collector`` workers are the nodes, a thread that
asks each node for its next batch and hands each reply to the family (:meth:`RayNodeSet._take`),
weight pushes that never block the learner, and the replacement of a node that died
(``nodes.restart=true``).

**Weights** go through TorchRL's Ray weight sync without blocking the learner
(:class:`~collectors.ray_weights.WeightPusher`): a node starts each batch with the newest
weights that reached it, as seed 000's nodes pull the weights at the start of each run.

**A node that dies** (its Ray actor is gone: killed, out of memory, its machine lost) is seen
by the collecting thread as soon as Ray fails the node's pending call (well within 10 s when
its raylet notices the process exit). A node that sends nothing for ``stall_seconds`` (hung,
or its machine unreachable, which Ray's own health check takes longer to call) counts as
dead. Without ``restart`` the error is kept and raised by :meth:`check` as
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
from collectors.ray_weights import WeightPusher
from collectors.watchdog import AgentNodeError

log = logging.getLogger(__name__)

#: A replaced node's env seed moves on by this much per restart (a fresh stream of worlds).
RESEED = 1_000_003
#: Restarts one node may take; one more death is reported as a failure.
MAX_RESTARTS = 5
#: Seconds a node's first batch may take beyond ``stall_seconds``: Ray starts its actor, which
#: builds its env (about 20 s on a loaded 2-core machine).
STARTUP_SECONDS = 120.0
#: How often the collecting thread looks at the nodes' stall clocks (a node that replies
#: often must not keep it from seeing one that went silent).
STALL_CHECK_SECONDS = 0.5
#: Calls for a batch queued on each node. With 2 a node starts its next batch while its last
#: crosses, but the bench measured no gain (105 states/s in two runs against 112.5 with 1), and
#: a push lands one batch later; so 1.
IN_FLIGHT = 1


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


def on_this_machine():
    """A scheduling strategy that keeps an actor on this process's raylet (the learner's
    machine), never elsewhere: what the run keeps in it must not leave with a node's machine."""
    ray = ray_module()
    from ray.util.scheduling_strategies import NodeAffinitySchedulingStrategy

    return NodeAffinitySchedulingStrategy(ray.get_runtime_context().get_node_id(), soft=False)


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
        self.pusher = WeightPusher(self.collector, self._stop)
        self._in_flight: dict = {}  # the calls queued on the nodes (see _serve)
        self._drain = threading.Thread(target=self._serve, name="ray-nodes", daemon=True)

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
            self.pusher.thread.start()
        return self

    def _serve(self) -> None:
        """Keep :data:`IN_FLIGHT` calls for a batch queued on every node; hand each reply to
        :meth:`_take` as it comes."""
        import ray

        actors = self.collector.remote_collectors
        pending = self._in_flight  # the call under way -> [node, its actor, stall clock start]
        fresh = set(range(self.num_nodes))  # nodes whose actor has not sent yet

        def ask(node: int) -> None:
            grace = STARTUP_SECONDS if node in fresh else 0.0  # Ray starts it, it builds its env
            actor = actors[node]
            pending[actor.next.remote()] = [node, actor, time.monotonic() + grace]

        for node in range(self.num_nodes):
            for _ in range(IN_FLIGHT):
                ask(node)
        idle: list[int] = []
        checked = time.monotonic()
        while not self._stop.is_set():
            while idle and not self._holding():
                ask(idle.pop())
            if not pending:
                time.sleep(0.05)
                continue
            ready, _ = ray.wait(list(pending), num_returns=1, timeout=STALL_CHECK_SECONDS)
            if time.monotonic() - checked >= STALL_CHECK_SECONDS:  # however busy the others
                checked = time.monotonic()
                if not self._stalled(pending):
                    return
            for ref in ready:
                node, actor, _ = pending.pop(ref)
                try:
                    reply = ray.get(ref)
                except Exception as err:  # RayTaskError (it raised) or RayActorError (it died)
                    if actor is not actors[node]:
                        continue  # a dead actor's other call: it was replaced already
                    if self._stop.is_set() or not self._lost(node, err):
                        return
                    self._forget(pending, actor)
                    fresh.add(node)
                    for _ in range(IN_FLIGHT):
                        ask(node)  # its replacement
                    continue
                fresh.discard(node)
                for entry in pending.values():  # its next call starts now: so does its clock
                    if entry[1] is actor:
                        entry[2] = max(entry[2], time.monotonic())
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

    @staticmethod
    def _forget(pending: dict, actor) -> None:
        """Drop the calls queued on a dead actor."""
        for ref in [r for r, entry in pending.items() if entry[1] is actor]:
            del pending[ref]

    def _stalled(self, pending: dict) -> bool:
        """A node that sent nothing for ``stall_seconds`` is hung or unreachable: with
        ``restart`` its actor is killed (and so replaced); else the failure is kept (False)."""
        import ray

        now = time.monotonic()
        if (self.pusher.connecting  # the nodes wait for each other in the sync's rendezvous,
                and now - self.pusher.connecting_since < self.stall_seconds + STARTUP_SECONDS):
            return True  # for one batch of each, and a new actor's start
        for node, _, asked in list(pending.values()):
            asked = max(asked, self.pusher.connected_at)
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
            self.pusher.rewire()  # first: a push made once the restart shows goes to it
            self.restarts[node] += 1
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

    def pause(self, timeout: float = 60.0):
        """Within the block no node collects: no new call is queued, and entering waits (up
        to ``timeout`` s) until the calls queued have arrived."""
        import contextlib

        @contextlib.contextmanager
        def paused():
            self._paused.set()
            try:
                end = time.monotonic() + timeout
                while self._in_flight and time.monotonic() < end and self._failure is None:
                    time.sleep(0.05)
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
        self.pusher.push(weights)

    @property
    def collecting(self) -> bool:
        return not self._closed

    @property
    def policy_version(self) -> int:
        return self.pusher.version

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
        self.pusher.wake()
        for thread in (self._drain, self.pusher.thread):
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
