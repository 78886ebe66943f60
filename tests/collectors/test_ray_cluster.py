"""Agent nodes on a Ray cluster of two raylets simulated on this machine
(``ray.cluster_utils.Cluster``): the learner and its dataset on the head, every node's actor on
the second raylet, runs and weights crossing between them, and that raylet lost at the end.
Serial: two raylets need the CPUs to come up in time."""

import time

import pytest

from collectors import AgentNodeError
from collectors.dataset import dataset_runs

import ray  # the ray extra, which `make setup` installs: missing fails, not skips
from ray import cluster_utils


@pytest.fixture
def two_raylets(ray_temp_dir):
    """Two raylets on this machine, their files under ``ray_temp_dir`` (not /tmp/ray)."""
    if ray.is_initialized():
        ray.shutdown()
    # the head (the learner's machine) offers no CPU to actors, the second raylet two; the
    # GPUs are Ray's resource counts only (none is used)
    cluster = cluster_utils.Cluster(initialize_head=True, head_node_args={
        "num_cpus": 0, "num_gpus": 1, "include_dashboard": False})
    worker = cluster.add_node(num_cpus=2, num_gpus=2)
    cluster.wait_for_nodes()
    yield cluster, worker
    if ray.is_initialized():
        ray.shutdown()
    cluster.shutdown()


@pytest.mark.serial
def test_nodes_on_the_second_raylet_fill_the_dataset_on_the_first(tmp_path, two_raylets):
    from tests.helpers.tiny_ray import imitation_nodes, newest_version

    cluster, worker = two_raylets
    cfg, dataset, nodes = imitation_nodes(tmp_path, **{"ray.address": cluster.address})
    try:
        nodes.start()
        head = ray.get_runtime_context().get_node_id()  # this process: learner and dataset
        where = ray.get([a.ray_node.remote() for a in nodes.collector.remote_collectors])
        assert head == cluster.head_node.node_id
        assert {w["node_id"] for w in where} == {worker.node_id}
        nodes.wait_until(lambda: (dataset_runs(dataset)[:2] >= 1).all(), timeout=120)
        nodes.update_policy_weights_()  # weights cross to the second raylet (gloo over TCP)
        nodes.wait_until(lambda: newest_version(dataset) >= 1, timeout=60)
        stats = nodes.stats()
        assert sum(stats["states_kept"]) == len(dataset) > 0
        assert stats["bytes_received"] > 0
        learner_gpus_are_reserved_on_the_head(head)
        # the nodes' machine is lost: reported within 10 s, naming a node; the run counters
        # live on the learner's machine and survive it
        cluster.remove_node(worker, allow_graceful=False)
        start = time.monotonic()
        with pytest.raises(AgentNodeError, match=r"Agent node \d died"):
            nodes.wait_until(lambda: False, timeout=30)
        assert time.monotonic() - start < 10
        nodes.refresh_runs()
        assert (nodes.policy.schedule.runs[:2] >= 1).all()
    finally:
        nodes.shutdown()
    assert not ray.is_initialized()  # it joined the cluster, so it left it


def learner_gpus_are_reserved_on_the_head(head):
    """ray.num_gpus_learner: the reservation lands on the learner's raylet, and asking for more
    than that raylet has is an error naming the option, though the cluster has them elsewhere."""
    from collectors.ray_learner import LearnerGpus

    gpus = LearnerGpus(1, timeout=30)
    assert ray.get(gpus.actor.node.remote()) == head and gpus.devices == [int(gpus.granted[0])]
    gpus.release()
    with pytest.raises(RuntimeError, match=r"ray.num_gpus_learner=2: the learner's Ray node"):
        LearnerGpus(2, timeout=3)
