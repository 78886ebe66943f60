"""Faults of the agent nodes, on the real maze env (course-test, 16x32, 2-second runs) and real
worker processes: a node killed by SIGBUS mid-write (a full disk) while it holds the dataset
lock, a node that hangs (SIGSTOP), an RL learner waiting for a batch from a hung worker."""

import functools
import os
import signal
import time

import pytest
import torch
from tests.helpers.tiny_nets import PixelMeanNet

import envs
from collectors import (AgentNodeError, AgentNodes, KeepAll, MixturePolicy, make_dataset,
                        make_parts)
from collectors._worker import MOVED_NS, STEPS
from collectors.rl_nodes import EvalModePolicy, RLNodes
from collectors.watchdog import Heartbeat
from losses import make_egreedy_policy, make_q_network
from pipeline.build.parts import WorldFactory

SIZE = (16, 32)
ENV = functools.partial(envs.make_env, suite="course-test", image_size=SIZE, depth=False,
                        time_limit=2.0)
ROW_BYTES = SIZE[0] * SIZE[1] * 3


def build(tmp_path, num_nodes, **kwargs):
    schedule, _ = make_parts("beta-decay", "all")
    dataset = make_dataset(tmp_path, SIZE, write_filter=KeepAll(), capacity=5_000, seed=0)
    policy = MixturePolicy(PixelMeanNet(), schedule, seed=1)
    return AgentNodes(ENV, policy, dataset, num_nodes=num_nodes, seed=3, **kwargs), dataset


def whole(rows) -> bool:
    """Rows a node wrote completely: its id, a run, a rendered (non-black) frame."""
    return bool(((rows["node_id"] >= 0) & (rows["episode_id"] >= 0)
                 & (rows["pixels"].flatten(1).amax(1) > 0)).all())


@pytest.mark.serial
def test_a_node_killed_by_sigbus_mid_write_is_named_and_the_dataset_resumes_whole(tmp_path):
    nodes, dataset = build(tmp_path, num_nodes=1)
    pixels = tmp_path / "dataset" / "storage" / "pixels.memmap"
    size = pixels.stat().st_size
    try:
        nodes.start()
        nodes.wait_until(lambda: len(dataset) >= 20, timeout=60)
        with dataset.read_write_lock:  # the disk fills up just after the committed rows
            kept = len(dataset)
            os.truncate(pixels, -(-kept * ROW_BYTES // 4096) * 4096)
        start = time.monotonic()
        with pytest.raises(AgentNodeError) as failure:
            while time.monotonic() - start < 10:  # the reporting deadline
                assert whole(dataset.sample(8))  # the learner samples on, never blocked
                nodes.check()
        assert time.monotonic() - start < 10
        assert len(dataset) == kept and whole(dataset[:kept])  # its cut run is not counted
    finally:
        nodes.shutdown()
    line = str(failure.value).splitlines()[0]
    assert failure.value.node == 0 and "SIGBUS" in line
    assert f"{tmp_path / 'dataset'}" in line and "disk" in line and "RUN=" in line
    os.truncate(pixels, size)  # space freed
    reopened = make_dataset(tmp_path, SIZE, capacity=5_000)  # RESUME=
    assert len(reopened) == kept and whole(reopened.sample(64))
    reopened.extend(dataset[:5])
    assert len(reopened) == kept + 5


@pytest.mark.serial
def test_a_hung_node_is_reported_with_its_layout_and_step_and_stopped(tmp_path):
    nodes, dataset = build(tmp_path, num_nodes=2, stall_seconds=4)
    try:
        nodes.start()
        nodes.wait_until(lambda: min(nodes.heartbeat.counts[:, 0].tolist()) >= 25, timeout=60)
        hung = nodes.collector.procs[1]
        os.kill(hung.pid, signal.SIGSTOP)  # as a GL deadlock would: alive, no progress
        start = time.monotonic()
        with pytest.raises(AgentNodeError) as failure:
            while time.monotonic() - start < 4 + 10:
                nodes.update_policy_weights_()  # the learner goes on: no push timeout first
                time.sleep(0.2)
                nodes.check()
        waited = time.monotonic() - start
        hung.join(5)
        assert not hung.is_alive()  # killed: the dataset lock it may have held is free
        assert whole(dataset.sample(8))
    finally:
        nodes.shutdown()
    error = failure.value
    assert error.node == 1 and 4 <= waited < 4 + 10
    assert "made no progress for 4 s" in str(error) and "step" in str(error)
    assert f"layout {error.status['layout_id']}" in str(error)


@pytest.mark.serial
def test_an_rl_learner_waiting_for_a_hung_worker_keeps_its_budget_then_gets_the_error(tmp_path):
    factory = WorldFactory("course-test", "static", {"image_size": (16, 16), "depth": False})
    policy = EvalModePolicy(make_egreedy_policy(make_q_network(in_hw=(16, 16))))
    nodes = RLNodes(factory, policy, num_nodes=1, run_dir=tmp_path, frames_per_batch=8,
                    stall_seconds=4)
    try:
        batches = nodes.start().batches(idle=0.5)
        assert next(b for b in batches if b is not None).numel() == 8  # the worker runs
        os.kill(nodes.collector.procs[0].pid, signal.SIGSTOP)
        budget_end = time.monotonic() + 2
        for _ in batches:  # the loop of pipeline.loops.rl: a look at its budget at least each 0.5 s
            if time.monotonic() >= budget_end:
                break
        assert time.monotonic() - budget_end < 1.5  # it stopped at its budget
        with pytest.raises(AgentNodeError, match="made no progress for 4 s"):
            for _ in batches:  # waiting on: the watchdog names the hung worker
                pass
    finally:
        nodes.shutdown()
    assert nodes.heartbeat.steps(0) >= 8  # the worker counted its steps in shared memory


def test_the_watchdog_blames_the_node_that_moved_last_first_when_one_poll_sees_several_stalled(
        tmp_path):
    """A node blocked behind a hung one stalls too; one poll may see both still. The one whose
    own stamp of its last move is older is the hung one, whatever its number."""
    beat = Heartbeat(tmp_path / "heartbeat.bin", 3, stall_seconds=4)
    t = time.monotonic()
    beat.counts[:, STEPS] = torch.tensor([40, 30, 50])
    beat.counts[:, MOVED_NS] = torch.tensor([t - 0.1, t - 0.5, t]).mul(1e9).long()
    everyone = lambda node: True  # noqa: E731
    assert beat.longest_stalled(everyone, now=t) is None  # this poll sees them all move
    beat.counts[2, STEPS] += 1
    beat.counts[2, MOVED_NS] = int((t + 3) * 1e9)
    assert beat.longest_stalled(everyone, now=t + 3) is None  # under 4 s
    assert beat.longest_stalled(everyone, now=t + 5) == 1  # 0 and 1 stalled, 1 stopped first
    assert beat.longest_stalled(lambda node: node != 1, now=t + 8) == 0  # 1 owes nothing now
