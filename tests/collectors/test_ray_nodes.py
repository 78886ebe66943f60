"""Agent nodes on Ray (``nodes.backend=ray``): TorchRL RayCollector workers on a local Ray
instance the tests start once, the dataset with its write filter where the learner is.
Serial: Ray's agents need the CPUs to come up in time."""

import contextlib
import time

import numpy as np
import pytest
import torch

from collectors import AgentNodeError, make_dataset
from collectors.dataset import dataset_runs, stored_bytes_per_state
from pipeline.build import networks, parts
from pipeline.config.resolve import make_config
from pipeline.config.errors import ConfigError

import ray  # the ray extra, which `make setup` installs: missing fails, not skips

from tests.helpers.tiny_ray import TINY, imitation_nodes, newest_version


@pytest.fixture(scope="module")
def local_ray(ray_temp_dir):
    """The tests' Ray, its files under ``ray_temp_dir`` (not /tmp/ray)."""
    from collectors.ray_nodes import connect

    started = connect("local")
    yield
    if started:
        ray.shutdown()


@pytest.mark.serial
def test_ray_nodes_fill_the_dataset_count_runs_take_weights_and_report_a_killed_node(tmp_path,
                                                                                    local_ray):
    cfg = make_config("mindagger", {**TINY, "nodes": "1"})
    kind, options = networks.network_spec(cfg)
    schedule, write_filter = parts.schedule_and_filter(cfg)
    dataset = make_dataset(tmp_path, cfg.observed_size, write_filter=write_filter,
                           capacity=20_000, seed=0)
    policy = parts.PolicyFactory(cfg, "nodes", schedule).wrap(networks.build_network(kind, options))
    nodes = parts.agent_nodes(cfg, policy, dataset, seed=0)
    try:
        nodes.start()
        nodes.wait_until(lambda: int(dataset_runs(dataset)[0]) >= 1, timeout=120)
        nodes.update_policy_weights_()
        nodes.wait_until(lambda: newest_version(dataset) >= 1, timeout=60)  # weights arrived
        nodes.check()
        # every run a node stored was counted where the schedule reads (α per pass), and the
        # learner's copy of the counters holds it once refreshed (it lags by up to 0.5 s; the
        # dataset is read first: a node counts a run when it starts it, before storing it)
        stored = dataset_runs(dataset)[:1]
        nodes.refresh_runs()
        stats = nodes.stats()
        assert (torch.tensor(stats["runs"]) >= stored).all() and schedule.runs[0] > 0
        assert stats["states_kept"] <= stats["states_seen"]  # per node, MinDagger's filter ran
        assert sum(stats["states_kept"]) == len(dataset)
        assert "pixels" not in dataset[:1]["next"].keys()  # the next frame never crossed
        # what crossed: the stored columns of the kept states, and a small reply per run taken
        # (an empty reply pickles to ~2.7 kB; the next frame would add a view per state)
        assert stats["bytes_received"] <= (len(dataset) * stored_bytes_per_state(dataset)
                                           + 4096 * int(stats["replies"][0]))
        ray.kill(nodes.collector.remote_collectors[0])
        start = time.monotonic()
        with pytest.raises(AgentNodeError, match="Agent node 0 died"):
            nodes.wait_until(lambda: False, timeout=30)
        assert time.monotonic() - start < 10
        size = len(dataset)
    finally:
        nodes.shutdown()
    assert ray.is_initialized()  # the nodes joined the tests' Ray: they leave it running
    again = make_dataset(tmp_path, cfg.observed_size, capacity=20_000, expected_size=size)
    assert len(again) == size  # nothing written before the failure was lost


@pytest.mark.serial
def test_with_restart_a_killed_or_hung_node_is_replaced_and_no_finished_run_is_lost(tmp_path,
                                                                                    local_ray):
    import os
    import signal

    cfg, dataset, nodes = imitation_nodes(tmp_path, **{"nodes.restart": "true",
                                                       "nodes.stall_seconds": "4"})
    pid = None
    try:
        nodes.start()
        nodes.wait_until(lambda: (dataset_runs(dataset)[:2] >= 1).all(), timeout=120)
        before = dataset_runs(dataset).clone()
        size, seed = len(dataset), nodes.seeds[0]
        ray.kill(nodes.collector.remote_collectors[0])
        # the replacement's runs arrive, with weights pushed after it came (a new gloo group)
        nodes.wait_until(lambda: nodes.restarts[0] == 1, timeout=10)
        nodes.update_policy_weights_()
        nodes.wait_until(lambda: int(dataset_runs(dataset)[0]) >= int(before[0]) + 1
                         and newest_version(dataset, node=0) >= 1, timeout=120)
        nodes.check()  # no failure was kept
        assert nodes.seeds[0] != seed and nodes.stats()["restarts"] == [1, 0]
        assert len(dataset) >= size and (dataset_runs(dataset)[:2] >= before[:2]).all()
        # node 1 stopped: alive to Ray, silent to the learner, replaced after stall_seconds
        pid = ray.get(nodes.collector.remote_collectors[1].ray_node.remote())["pid"]
        os.kill(pid, signal.SIGSTOP)
        start, runs = time.monotonic(), int(dataset_runs(dataset)[1])
        nodes.update_policy_weights_()  # a push that waits for the stopped node (version 2)
        # found after stall_seconds=4, although a push waits for it and node 0 replies so
        # often that the collecting thread never waits 0.5 s for a reply (it once took 50 s)
        nodes.wait_until(lambda: nodes.restarts[1] == 1, timeout=60)
        assert time.monotonic() - start < 4 + 10
        # the push failed on the dead actor and went again, over a new group, to its successor
        nodes.wait_until(lambda: int(dataset_runs(dataset)[1]) > runs
                         and newest_version(dataset, node=1) >= 2, timeout=120)
    finally:
        nodes.shutdown()
        if pid is not None:
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGKILL)


@pytest.mark.serial
def test_dqn_trains_on_ray_nodes_with_their_weights_and_lag(tmp_path, local_ray, monkeypatch):
    from collectors.ray_rl_nodes import RayRLNodes
    from pipeline.loops.train import train
    from pipeline.runs.rundir import RunDir

    stamped, lag = [], RayRLNodes.lag  # per batch: its newest stamp, the learner's pushes

    def recorded(self, batch):
        stamped.append((int(batch.get("policy_version").max()), self.policy_version))
        return lag(self, batch)

    monkeypatch.setattr(RayRLNodes, "lag", recorded)

    cfg = make_config("dqn", {
        "nodes.backend": "ray", "nodes": "2", "image_size": "24,32", "frames_per_batch": "16",
        "time_limit": "3", "eval.episodes": "2", "replay.capacity": "2000",
        "replay.min_size": "32", "batch_size": "16", "learner_updates": "30", "minutes": "0",
        "eval.every_minutes": "10", "eval.layouts": "1", "log.progress": "false",
        "log.every_updates": "5", "runs_dir": str(tmp_path), "run_name": "dqn-ray"})
    from pipeline.runs.files import read_metrics

    run = RunDir.create(cfg)
    row = train(run)
    assert row["learner_updates"] == 30 and row["weight_pushes"] > 0
    lags = read_metrics(run.metrics_csv)["policy_lag_max"]
    lags = lags[np.isfinite(lags)]
    # every step carries the push count of the weights that acted: never newer than the
    # learner's, and the nodes acted with pushed weights (else the lag would grow unbounded)
    assert lags.size and (lags >= 0).all() and lags.min() < row["weight_pushes"]
    # pushed weights reached the nodes: a batch was stamped with a push after the first
    assert stamped and all(0 <= mine <= pushed for mine, pushed in stamped), stamped
    assert 0 < max(mine for mine, _ in stamped) <= row["weight_pushes"], stamped


@pytest.mark.serial
def test_make_train_mindagger_on_ray_nodes_trains_and_checkpoints_their_runs(tmp_path, local_ray):
    from pipeline.loops.train import train
    from pipeline.runs.rundir import RunDir

    cfg = make_config("mindagger", {
        **TINY, "nodes": "1", "batch_size": "16", "min_size": "16", "updates_per_push": "5",
        "learner_updates": "30", "minutes": "0", "eval.every_minutes": "10",
        "eval.layouts": "1", "eval.video": "false", "log.progress": "false",
        "log.every_updates": "5", "runs_dir": str(tmp_path), "run_name": "ray"})
    run = RunDir.create(cfg)
    row = train(run)
    assert row["learner_updates"] == 30 and row["dataset_size"] > 0 and row["weight_pushes"] > 0
    saved = torch.load(run.checkpoint_path, weights_only=True)
    assert int(saved["loop_state"]["schedule"]["runs"].sum()) == row["agent_runs"] > 0
    # resumed, the nodes' run counters go on from the checkpoint's (α reads them)
    again = train(RunDir.resume(run.path, {"learner_updates": "40"}))
    assert again["learner_updates"] == 40 and again["agent_runs"] >= row["agent_runs"]
    assert again["dataset_size"] >= row["dataset_size"]


@pytest.mark.parametrize("disagree", [[True, False, True], [False, False, False]])
def test_a_node_sends_its_kept_states_in_the_stored_columns_and_what_it_saw(tmp_path,
                                                                            disagree):
    from tensordict import TensorDict

    from collectors import DisagreementFilter
    from collectors.dataset import example_record
    from collectors.ray_nodes import node_reply

    dataset = make_dataset(tmp_path, (8, 8), write_filter=DisagreementFilter(), capacity=50)
    run = example_record((8, 8)).expand(3).clone()
    run["pixels"] = torch.randint(0, 256, run["pixels"].shape, dtype=torch.uint8)
    run.update({"learner_action": torch.tensor([1, 0, 2]), "disagree": torch.tensor(disagree),
                "next": TensorDict({"pixels": run["pixels"].clone(),
                                    "done": torch.tensor([[False], [False], [True]])}, [3])})
    reply = node_reply(run, dataset.transform)
    kept = reply["states"]
    assert int(reply["seen"]) == 3 and kept.shape[0] == sum(disagree)
    assert set(kept.keys(True, True)) == set(example_record((8, 8)).keys(True, True))
    assert torch.equal(kept["pixels"], run["pixels"][torch.tensor(disagree)])
    assert int(reply["wire_bytes"]) > kept["pixels"].numel()


@pytest.mark.parametrize("overrides, problem", [
    ({"deterministic": "true", "minutes": "0", "learner_updates": "5"},
     "deterministic=true runs the nodes in this process"),
    ({"ray.address": "not an address"}, "use local, auto or host:port"),
    ({"nodes": "65"}, "counters hold at most 64 nodes"),
    ({"nodes.backend": "local", "nodes.restart": "true"}, "add nodes.backend=ray"),
    ({"nodes.backend": "local", "ray.num_gpus_learner": "1"}, "add nodes.backend=ray"),
    ({"ray.num_gpus_learner": "1", "device": "cpu"}, "reserve GPUs it does not use"),
    ({"ray.num_gpus_learner": "64"}, r"sees \d+ CUDA device\(s\)"),
])
def test_bad_ray_options_are_refused_with_the_fix(overrides, problem):
    with pytest.raises(ConfigError, match=problem):
        make_config("mindagger", {**TINY, **overrides})


@pytest.mark.serial
def test_a_refused_gpu_reservation_names_the_option_and_leaves_no_ray_behind(local_ray):
    """LearnerGpus joins (here: starts, beside the tests' Ray) Ray itself; refused, it leaves
    what it started."""
    import subprocess
    import sys

    code = ("import ray\nfrom collectors.ray_learner import LearnerGpus\n"
            "try:\n    LearnerGpus(1, timeout=5)\nexcept RuntimeError as err:\n    print(err)\n"
            "print('ray up:', ray.is_initialized())\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=180)
    assert "ray.num_gpus_learner=1: the learner's Ray node did not grant 1" in out.stdout, \
        out.stderr[-2000:]
    assert "ray up: False" in out.stdout
