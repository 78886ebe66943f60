"""The Ray nodes' weight pusher (``collectors.ray_weights``) on a stand-in for TorchRL's
``RayCollector``: only the new gloo group's rendezvous stops the nodes' stall clock."""

import threading

from collectors.ray_weights import WeightPusher


class Collector:
    """A ``RayCollector`` whose weight sync is new and whose push waits for ``release``."""

    _weight_sync_schemes = None

    def __init__(self):
        self._weight_sync_initialized = False
        self.connected_while, self.sending, self.release = [], threading.Event(), threading.Event()
        self.pusher = None

    def _lazy_initialize_weight_sync(self):
        self.connected_while.append(self.pusher.connecting)
        self._weight_sync_initialized = True

    def update_policy_weights_(self, weights):
        self.sending.set()
        assert self.release.wait(10), "the test never released the push"


def test_the_stall_clock_stops_only_while_the_group_connects_not_while_a_push_waits():
    collector, stop = Collector(), threading.Event()
    pusher = collector.pusher = WeightPusher(collector, stop)
    pusher.thread.start()
    try:
        pusher.push({"w": 1})
        assert collector.sending.wait(10)
        # a node that stops now (the push waits for it) must still be found by its clock
        assert collector.connected_while == [True] and not pusher.connecting
        assert pusher.connected_at >= pusher.connecting_since > 0
        collector.release.set()
        collector.sending.clear()
        pusher.push({"w": 2})  # the group is connected: no rendezvous, the clock runs on
        assert collector.sending.wait(10)
        assert collector.connected_while == [True] and not pusher.connecting
    finally:
        collector.release.set()
        stop.set()
        pusher.wake()
        pusher.thread.join(5)
    assert not pusher.thread.is_alive()
