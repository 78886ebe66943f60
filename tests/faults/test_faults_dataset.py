"""Faults around the central dataset: crafted state files, a writer that dies holding the lock or
mid-write, missing or damaged state, kill -9 at random moments (real files, real processes)."""

import json
import multiprocessing
import os
import pickle
import random
import signal
import threading
import time

import pytest
import torch
from tensordict import TensorDict

from collectors import KeepAll, make_dataset, save_dataset
from collectors.frame_replay import FrameReplay
from collectors.store import WRITES, DatasetStateError

SIZE = (16, 32)
FORK = multiprocessing.get_context("fork")  # writers that start in ms (a node is spawned)


def marked_run(episode: int, steps: int, node: int = 0) -> TensorDict:
    """One run's rows as a collector writes them; every column of a row carries its
    (episode, step), so a row mixing two writes, or never written, fails :func:`complete`."""
    step = torch.arange(steps)
    marker = ((episode * 7 + step) % 251 + 1).to(torch.uint8)
    done = torch.zeros(steps, 1, dtype=torch.bool)
    done[-1] = True
    return TensorDict({
        "pixels": marker.view(-1, 1, 1, 1).expand(steps, *SIZE, 3).clone(),
        "expert_action": step % 4, "node_id": torch.full((steps,), node),
        "episode_id": torch.full((steps,), episode), "layout_id": torch.full((steps,), episode),
        "policy_version": torch.full((steps,), steps),  # the run's length
        "next": {"policy_version": step, "done": done}}, [steps])


def complete(rows: TensorDict) -> torch.Tensor:
    """Per row: all its columns come from one completely written row of :func:`marked_run`."""
    episode, step = rows["episode_id"], rows["next", "policy_version"]
    marker = ((episode * 7 + step) % 251 + 1).to(torch.uint8)
    pixels = rows["pixels"].flatten(1)
    return ((pixels == marker[:, None]).all(1) & (rows["layout_id"] == episode)
            & (rows["expert_action"] == step % 4) & (step >= 0)
            & (step < rows["policy_version"]) & (episode >= 0))


def committed_rows(dataset) -> TensorDict:
    """The committed rows, oldest first (the window may wrap around the ring)."""
    return TensorDict({key: dataset.column(key) for key in
                       ("pixels", "expert_action", "episode_id", "layout_id", "policy_version",
                        ("next", "policy_version"))}, [len(dataset)])


class Payload:
    """Unpickling this creates ``path``: what a crafted file in a run directory could run."""

    def __init__(self, path):
        self.path = str(path)

    def __reduce__(self):
        return (open, (self.path, "w"))


def replay_batch(steps=8, hw=(4, 5)):
    pixels = torch.randint(0, 255, (steps + 1, *hw, 3), dtype=torch.uint8)
    flags = torch.zeros(steps, 1, dtype=torch.bool)
    return TensorDict({"pixels": pixels[:-1], "action": torch.zeros(steps, 1, dtype=torch.int64),
                       "collector": {"traj_ids": torch.zeros(steps, dtype=torch.int64)},
                       "next": {"pixels": pixels[1:], "reward": torch.zeros(steps, 1),
                                "terminated": flags, "truncated": flags, "done": flags}},
                      [steps])


def test_crafted_buffer_state_files_are_never_unpickled(tmp_path):
    marker = tmp_path / "created-by-unpickling"
    dataset = make_dataset(tmp_path, SIZE, capacity=50)
    dataset.extend(marked_run(0, 10))
    save_dataset(dataset)
    replay = FrameReplay(tmp_path / "replay", (4, 5), capacity=64)
    replay.extend(replay_batch())
    replay.save()
    for folder in (tmp_path / "dataset", tmp_path / "replay"):  # what ReplayBuffer.loads reads
        for name in ("prefetch.pkl", "transform.t", "index.pt"):
            (folder / name).write_bytes(pickle.dumps(Payload(marker)))
    assert len(make_dataset(tmp_path, SIZE, capacity=50)) == 10
    assert len(FrameReplay(tmp_path / "replay", (4, 5), capacity=64)) == len(replay) > 0
    # a column whose tensordict metadata points at a pickle sidecar
    storage = tmp_path / "dataset" / "storage"
    (storage / "extra").mkdir()
    (storage / "extra" / "meta.json").write_text(json.dumps(
        {"_type": "<class 'tensordict.tensorclass.NonTensorData'>", "_is_non_tensor": True,
         "_metadata": None}))
    (storage / "extra" / "other.pickle").write_bytes(pickle.dumps({"data": Payload(marker)}))
    meta = json.loads((storage / "meta.json").read_text())
    (storage / "meta.json").write_text(json.dumps({**meta, "extra": {"type": "NonTensorData"}}))
    with pytest.raises(DatasetStateError, match="storage"):
        make_dataset(tmp_path, SIZE, capacity=50)
    assert not marker.exists()


def take_the_lock_and_die(dataset, taken, release, last_alive) -> None:
    """Hold the lock until ``release`` is set, stamp ``last_alive`` (the system-wide monotonic
    clock), then die holding it."""
    dataset.read_write_lock.__enter__()
    taken.set()
    release.wait(60)
    last_alive.value = time.monotonic()
    os.kill(os.getpid(), signal.SIGKILL)


def test_a_learner_sampling_outlives_a_process_that_dies_holding_the_lock(tmp_path):
    dataset = make_dataset(tmp_path, SIZE, capacity=50)
    dataset.extend(marked_run(0, 10))
    spawn = multiprocessing.get_context("spawn")  # as the agent nodes start
    taken, release, last_alive = spawn.Event(), spawn.Event(), spawn.Value("d", 0.0)
    holder = spawn.Process(target=take_the_lock_and_die,
                           args=(dataset, taken, release, last_alive))
    holder.start()
    assert taken.wait(60)
    calling, samples, returned = threading.Event(), [], []

    def learn():
        calling.set()
        samples.append(dataset.sample(2))
        returned.append(time.monotonic())

    learner = threading.Thread(target=learn, daemon=True)
    learner.start()
    assert calling.wait(15)
    learner.join(1.0)  # a sample of 2 rows takes milliseconds when nothing holds the lock
    assert learner.is_alive() and not samples, "the learner sampled while the holder held the lock"
    assert holder.is_alive()
    release.set()  # the holder dies holding the lock
    holder.join(15)
    assert holder.exitcode == -signal.SIGKILL
    learner.join(15)
    assert not learner.is_alive() and complete(samples[0]).all()  # not blocked forever
    assert returned[0] > last_alive.value > 0  # it returned once the holder had died


def write_then_die(dataset, rows: TensorDict, written: int) -> None:
    """A writer killed mid-write: the first ``written`` rows are in, the rest never come."""
    torch.set_num_threads(1)  # a forked child must not use the parent's OpenMP pool
    storage, real_set = dataset.storage, dataset.storage.set

    def set_then_die(cursor, data, **kwargs):
        real_set(cursor[:written], data[:written], **kwargs)
        os.kill(os.getpid(), signal.SIGKILL)

    storage.set = set_then_die
    dataset.extend(rows)


@pytest.mark.parametrize("full", [False, True], ids=["filling", "full-ring"])
def test_a_write_cut_by_a_kill_is_rolled_back_for_the_learner_and_on_resume(tmp_path, full):
    capacity, runs = 30, (6 if full else 2)
    dataset = make_dataset(tmp_path, SIZE, capacity=capacity)
    for episode in range(runs):
        dataset.extend(marked_run(episode, 7))
    before = committed_rows(dataset)
    writer = FORK.Process(target=write_then_die, args=(dataset, marked_run(99, 12), 5))
    writer.start()
    writer.join(20)
    assert writer.exitcode == -signal.SIGKILL
    sample = dataset.sample(500)  # the learner takes the lock after the dead writer
    assert complete(sample).all() and not (sample["episode_id"] == 99).any()
    expected = min(7 * runs, capacity - 12)  # a full ring first gives up the rows it overwrites
    assert len(dataset) == expected
    assert (committed_rows(dataset) == before[-expected:]).all()
    reopened = make_dataset(tmp_path, SIZE, capacity=capacity)  # RESUME= after it
    assert len(reopened) == expected and complete(reopened.sample(500)).all()
    reopened.extend(marked_run(100, 7))  # and writing goes on
    assert complete(committed_rows(reopened)).all() and len(reopened) == min(expected + 7, 30)


def test_a_missing_or_damaged_state_file_is_named_never_an_empty_dataset(tmp_path):
    dataset = make_dataset(tmp_path, SIZE, capacity=50)
    dataset.extend(marked_run(0, 10))
    state = tmp_path / "dataset" / "state.json"
    saved = state.read_text()
    state.unlink()
    with pytest.raises(DatasetStateError, match="state.json is missing"):
        make_dataset(tmp_path, SIZE, capacity=50)
    state.write_text(saved[: len(saved) // 2])
    with pytest.raises(DatasetStateError, match="state.json is damaged"):
        make_dataset(tmp_path, SIZE, capacity=50)
    state.write_text(saved)
    pixels = tmp_path / "dataset" / "storage" / "pixels.memmap"
    size = pixels.stat().st_size
    os.truncate(pixels, 4096)
    with pytest.raises(DatasetStateError, match="pixels.memmap is truncated"):
        make_dataset(tmp_path, SIZE, capacity=50)
    os.truncate(pixels, size)
    assert len(make_dataset(tmp_path, SIZE, capacity=50)) == 10
    with pytest.raises(DatasetStateError, match="checkpoint counts 10 states"):
        make_dataset(tmp_path / "lost", SIZE, capacity=50, expected_size=10)


def test_resume_with_a_missing_state_file_is_a_config_error(tmp_path):
    from pipeline.config.resolve import make_config
    from pipeline.config.errors import ConfigError
    from pipeline.loops.imitation import _open_dataset
    from pipeline.runs.rundir import RunDir

    run = RunDir(tmp_path, make_config("mindagger", {"image_size": "32x32", "capacity": "100"}))
    make_dataset(tmp_path, SIZE, capacity=100).extend(marked_run(0, 10))
    (tmp_path / "dataset" / "state.json").unlink()
    with pytest.raises(ConfigError, match="resume: .*state.json is missing"):
        _open_dataset(run.config, run, KeepAll(), {"dataset_size": 10})


def write_runs_forever(dataset, report, first: int) -> None:
    """A node: runs of 5-60 states, each logged (flushed) once ``extend`` returned."""
    torch.set_num_threads(1)  # a forked child must not use the parent's OpenMP pool
    rng = random.Random(first)
    with open(report, "a") as log:
        for episode in range(first, first + 10_000):
            steps = rng.randint(5, 60)
            dataset.extend(marked_run(episode, steps))
            log.write(f"{episode} {steps}\n")
            log.flush()


def check_after_kill(dataset, reported: list[tuple[int, int]]) -> int:
    """Every committed and sampled row complete, every reported run whole; the next episode."""
    assert complete(dataset.sample(256)).all()
    rows = committed_rows(dataset)
    assert complete(rows).all()
    episodes = rows["episode_id"].unique_consecutive().tolist()
    assert episodes == list(range(episodes[0], episodes[-1] + 1))  # in order, no gap
    for episode, steps in reported:
        if episode > episodes[0]:  # older ones may have left the ring
            stored = rows["next", "policy_version"][rows["episode_id"] == episode]
            assert stored.tolist() == list(range(steps)), f"run {episode} was lost"
    assert episodes[-1] in (reported[-1][0], reported[-1][0] + 1)  # + one not yet reported
    return episodes[-1] + 1


def test_kill_9_at_random_moments_keeps_every_reported_run_and_only_whole_rows(tmp_path):
    """Item 9: a writer killed at random moments, the learner sampling meanwhile; after each, a
    resume from disk keeps every run the writer had reported. It kills 12 times at least and
    goes on until a kill landed inside a write with its rows in flight (the ledger, shared with
    the writer, still names it, its cursor ahead of the committed one) and the ring of 400 rows
    has wrapped (``writes`` past it), however few runs a loaded machine writes per window:
    at most 100 kills or 150 s (half the tests' timeout; 12 kills take ~8 s)."""
    capacity, path = 400, tmp_path / "dataset" / "state.json"
    rng, report, first = random.Random(13), tmp_path / "runs.txt", 0
    make_dataset(tmp_path, SIZE, capacity=capacity).extend(marked_run(first, 5))
    report.write_text(f"{first} 5\n")
    kills, in_write, rows_in_flight, bound = 0, 0, 0, time.monotonic() + 150
    while True:
        dataset = make_dataset(tmp_path, SIZE, capacity=capacity)  # RESUME= from what is on disk
        first = check_after_kill(dataset, [tuple(map(int, line.split()))
                                           for line in report.read_text().split("\n") if line])
        writes = json.loads(path.read_text())["writes"]
        if kills >= 12 and rows_in_flight >= 1 and writes > capacity:
            break
        assert kills < 100 and time.monotonic() < bound, (
            f"{kills} kills: {in_write} inside a write, {rows_in_flight} with its rows in "
            f"flight; {writes} rows written to a ring of {capacity}")
        writer = FORK.Process(target=write_runs_forever, args=(dataset, report, first))
        writer.start()
        deadline = time.monotonic() + rng.uniform(0.1, 0.5)
        while time.monotonic() < deadline:
            assert complete(dataset.sample(64)).all()  # the learner, while the node writes
        os.kill(writer.pid, signal.SIGKILL)
        writer.join()
        kills += 1
        ledger = dataset.ledger  # shared memory: what the writer left (nothing took the lock)
        if int(ledger.writer[0]) == writer.pid:  # killed inside extend, holding the lock
            in_write += 1
            rows_in_flight += int(ledger.live[WRITES]) != int(ledger.row[WRITES])
        assert complete(dataset.sample(256)).all()
