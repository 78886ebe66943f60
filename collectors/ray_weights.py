"""Weight pushes to the Ray nodes that never block the learner (``nodes.backend=ray``).

TorchRL's Ray weight sync (``RayWeightSyncScheme``) sends a push as a Ray call on each node's
actor plus a gloo transfer, and waits until every node has applied it. A node's actor runs
one call at a time, so a push waits for the batch each node is collecting. :class:`WeightPusher`
takes the learner's copy of the weights and sends the newest one from its own thread as soon
as the previous push has landed; pushes that a newer one overtook are skipped. Each push
carries the learner's count of pushes, which the nodes stamp on every step they collect.

After a node was replaced (:meth:`WeightPusher.rewire`) the weight sync is rebuilt over the
new set of actors before the next push: a new scheme and a new gloo group, since the old one
holds the dead node's rank.
"""

from __future__ import annotations

import logging
import threading
import time

log = logging.getLogger(__name__)


class WeightPusher:
    """Sends the newest weights to every actor of a TorchRL ``RayCollector``.

    Args:
        collector: the ``RayCollector`` whose ``update_policy_weights_`` sends a push.
        stop: set when the nodes stop; the thread then ends.
    """

    def __init__(self, collector, stop: threading.Event):
        self.collector, self._stop = collector, stop
        self._wanted, self._lock = threading.Event(), threading.Lock()
        self._weights, self._rewire = None, False
        self.version = 0  # pushes the learner made
        # while the weight sync connects, the nodes wait for each other in its rendezvous (and
        # send nothing): the stall clock stops then (see RayNodeSet._stalled)
        self.connecting, self.connecting_since, self.connected_at = False, 0.0, 0.0
        self.thread = threading.Thread(target=self._run, name="ray-weights", daemon=True)

    def push(self, weights) -> None:
        """Queue ``weights`` (a TensorDict the learner no longer changes) as the newest."""
        with self._lock:
            self.version += 1
            self._weights = (weights, self.version)
        self._wanted.set()

    def rewire(self) -> None:
        """An actor was replaced: rebuild the weight sync before the next push."""
        with self._lock:
            self._rewire = True
        self._wanted.set()

    def wake(self) -> None:
        self._wanted.set()

    def _run(self) -> None:
        while not self._stop.is_set():
            if not self._wanted.wait(0.5):
                continue
            self._wanted.clear()
            with self._lock:
                weights, rewire = self._weights, self._rewire
                self._weights, self._rewire = None, False
            try:
                if rewire:
                    self._rebuild()
                if weights is not None:
                    self._send(*weights)
            except Exception as err:  # a node died under it: the collecting thread sees it
                if self._stop.is_set():
                    return
                log.warning("a weight push failed (%s: %s); it is sent again to the nodes "
                            "then alive", type(err).__name__, err)
                with self._lock:  # unless newer weights came meanwhile
                    self._weights = self._weights or weights
                self._wanted.set()
                time.sleep(1.0)

    def _connect(self) -> None:
        """Connect the weight sync's gloo group if it is new (the first push, or the first
        after :meth:`rewire`). Only this part makes the nodes wait for each other, so only it
        stops the stall clock: a node that stops while a push waits for it is found as
        usual (and its death fails the push, which is sent again)."""
        if getattr(self.collector, "_weight_sync_initialized", True):
            return
        self.connecting_since, self.connecting = time.monotonic(), True
        try:
            self.collector._lazy_initialize_weight_sync()
        finally:
            self.connecting, self.connected_at = False, time.monotonic()

    def _send(self, weights, version: int) -> None:
        """One push; the nodes stamp what they collect with ``version``."""
        scheme = (self.collector._weight_sync_schemes or {}).get("policy")
        if hasattr(scheme, "_set_model_version"):
            scheme._set_model_version(version)
        self._connect()  # a new group gets the version too: its first weights carry it
        self.collector.update_policy_weights_(weights)

    def _rebuild(self) -> None:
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
