"""The central dataset: stored schema, write-path filtering, reopening from the run directory."""

import threading
import time

import pytest
import torch
from tensordict import TensorDict

from collectors import DisagreementFilter, KeepAll, make_dataset, save_dataset, write_filter_of
from collectors.dataset import stored_bytes_per_state

SIZE = (12, 16)


def rollout_rows(n, seed=0):
    """Rows as a collector writes them: observation, policy outputs, next, ids."""
    g = torch.Generator().manual_seed(seed)
    pixels = torch.randint(0, 256, (n, *SIZE, 3), generator=g, dtype=torch.uint8)
    expert = torch.randint(0, 4, (n,), generator=g)
    learner = torch.randint(0, 4, (n,), generator=g)
    return TensorDict({
        "pixels": pixels, "depth": torch.rand(n, *SIZE, generator=g), "expert_action": expert,
        "learner_action": learner, "disagree": learner != expert, "node_id": torch.ones(n).long(),
        "episode_id": torch.arange(n) // 5, "layout_id": torch.full((n,), 7),
        "acting_version": torch.full((n,), 2), "policy_version": torch.full((n,), 3),
        "next": {"pixels": pixels.flip(0), "policy_version": torch.full((n,), 3),
                 "reward": torch.zeros(n, 1)}}, batch_size=[n])


def test_only_the_disagreeing_rows_are_stored_with_the_imitation_schema(tmp_path):
    rows = rollout_rows(40)
    buffer = make_dataset(tmp_path, SIZE, write_filter=DisagreementFilter(), capacity=100)
    buffer.extend(rows)
    kept = rows[rows["disagree"]]
    assert len(buffer) == len(kept) == write_filter_of(buffer).states_kept
    stored = buffer[: len(buffer)]
    assert set(stored.keys(True, True)) == {
        "pixels", "expert_action", "node_id", "episode_id", "layout_id", "policy_version",
        ("next", "policy_version")}  # no next observation, no depth unless asked
    assert torch.equal(stored["pixels"], kept["pixels"])
    assert torch.equal(stored["expert_action"], kept["expert_action"])
    assert (stored["policy_version"] == 2).all()  # the acting weights' version
    assert (stored["node_id"] == 1).all() and (stored["layout_id"] == 7).all()
    raw = SIZE[0] * SIZE[1] * 3 + 8  # one uint8 frame + an int64 label
    assert stored_bytes_per_state(buffer) <= 1.1 * raw + 48  # + five int64 ids (tiny frame)


def test_depth_is_stored_on_request(tmp_path):
    buffer = make_dataset(tmp_path, SIZE, write_filter=KeepAll(), capacity=50, depth=True)
    rows = rollout_rows(10)
    buffer.extend(rows)
    assert torch.equal(buffer[:10]["depth"], rows["depth"])


def test_the_target_view_and_scene_are_stored_for_the_target_world(tmp_path):
    rows = rollout_rows(10)
    rows.set("target", rows["pixels"].flip(1))
    rows.set("scene_id", torch.arange(10) % 3)
    buffer = make_dataset(tmp_path, SIZE, write_filter=KeepAll(), capacity=50, target=True)
    buffer.extend(rows)
    stored = buffer[:10]
    assert torch.equal(stored["target"], rows["target"])
    assert torch.equal(stored["scene_id"], rows["scene_id"])
    with pytest.raises(KeyError, match="target"):  # rows of a maze world have no target view
        buffer.extend(rollout_rows(4))
    assert len(buffer) == 10  # nothing already stored is lost
    with pytest.raises(ValueError, match="target=True"):  # reopened with the maze schema
        make_dataset(tmp_path, SIZE, write_filter=KeepAll(), capacity=50)


def test_the_compass_is_stored_on_request_and_fixes_the_schema(tmp_path):
    rows = rollout_rows(10)
    rows.set("compass", torch.rand(10, 2) * 2 - 1)
    buffer = make_dataset(tmp_path, SIZE, write_filter=KeepAll(), capacity=50, compass=True)
    buffer.extend(rows)
    assert torch.equal(buffer[:10]["compass"], rows["compass"])
    with pytest.raises(KeyError, match="Compass"):  # rows of an env without the sensor
        buffer.extend(rollout_rows(4))
    assert len(buffer) == 10
    save_dataset(buffer)
    with pytest.raises(ValueError, match="compass=True"):  # reopened without the compass
        make_dataset(tmp_path, SIZE, write_filter=KeepAll(), capacity=50)
    again = make_dataset(tmp_path, SIZE, write_filter=KeepAll(), capacity=50, compass=True)
    assert torch.equal(again[:10]["compass"], rows["compass"])


def test_reopening_the_directory_restores_states_counts_and_samples(tmp_path):
    buffer = make_dataset(tmp_path, SIZE, write_filter=DisagreementFilter(), capacity=200,
                          seed=5)
    for seed in range(3):
        buffer.extend(rollout_rows(30, seed))
    save_dataset(buffer)
    reopened = make_dataset(tmp_path, SIZE, write_filter=DisagreementFilter(), capacity=200,
                            seed=5)
    assert len(reopened) == len(buffer) > 0
    assert write_filter_of(reopened).states_seen == 90
    assert write_filter_of(reopened).states_kept == len(buffer)
    again = make_dataset(tmp_path, SIZE, write_filter=DisagreementFilter(), capacity=200, seed=5)
    first, second = reopened.sample(16), again.sample(16)
    assert (first == second).all()
    assert (buffer[: len(buffer)] == reopened[: len(reopened)]).all()
    reopened.extend(rollout_rows(30, 9))  # writes continue after the restored cursor
    assert len(reopened) > len(buffer)
    assert (reopened[: len(buffer)] == buffer[: len(buffer)]).all()


def test_bad_input_is_refused_with_the_fix(tmp_path):
    buffer = make_dataset(tmp_path, SIZE, capacity=10)
    small = rollout_rows(3)
    small.set("pixels", torch.zeros(3, 4, 4, 3, dtype=torch.uint8))
    with pytest.raises(ValueError, match="image_size"):
        buffer.extend(small)
    save_dataset(buffer)
    with pytest.raises(ValueError, match="same image_size"):
        make_dataset(tmp_path, (8, 8), capacity=10)
    with pytest.raises(ValueError, match="capacity"):
        make_dataset(tmp_path, SIZE, capacity=11)
    with pytest.raises(ValueError, match=r"\(H, W\)"):
        make_dataset(tmp_path / "other", (0, 3))


class SlowKeepAll(KeepAll):
    """A write filter that, once ``armed``, holds its write in flight: it sets ``inside`` (it
    runs inside ``extend``, the dataset lock held), waits until the test is calling
    ``sample``, then takes its time."""

    def __init__(self):
        super().__init__()
        self.armed, self.inside, self.sampling = False, threading.Event(), threading.Event()

    def keep_mask(self, tensordict):
        if self.armed:
            self.inside.set()
            self.sampling.wait(30)
            time.sleep(0.2)  # the sample is blocked on the lock meanwhile
        return super().keep_mask(tensordict)


def test_a_sample_waits_for_the_write_in_flight(tmp_path):
    slow = SlowKeepAll()
    buffer = make_dataset(tmp_path, SIZE, write_filter=slow, capacity=100)
    old = rollout_rows(10)
    old["pixels"].zero_()
    buffer.extend(old)
    new = rollout_rows(10, seed=1)
    new["pixels"].fill_(255)
    slow.armed = True
    writer = threading.Thread(target=buffer.extend, args=(new,))
    writer.start()
    assert slow.inside.wait(30)  # the writer is inside extend (in its filter)
    slow.sampling.set()
    sample = buffer.sample(1000)
    writer.join()
    assert len(buffer) == 20
    assert (sample["pixels"] == 255).any()  # the sample came after the write, whole


@pytest.mark.parametrize("flags", [(), ("depth",), ("target",), ("compass",),
                                   ("depth", "target", "compass")])
def test_the_zero_row_the_stored_rows_and_the_reopen_check_follow_one_schema(tmp_path, flags):
    """Every optional column is listed once (collectors.record.OPTIONAL_COLUMNS): the zero row
    that makes the storage, the projection of collector rows and the check of a saved
    dataset's columns agree on keys, dtypes and shapes, whichever flags are on."""
    from collectors.record import ImitationRecord, example_record, stored_flags

    n, on = 6, dict.fromkeys(flags, True)
    rows = rollout_rows(n)
    rows.update({"target": torch.randint(0, 256, (n, *SIZE, 3), dtype=torch.uint8),
                 "scene_id": torch.arange(n).reshape(n, 1), "compass": torch.rand(n, 1, 2)})
    zero = example_record(SIZE, **on)
    stored = ImitationRecord(SIZE, **on).inv(rows)
    assert set(stored.keys(True, True)) == set(zero.keys(True, True))
    for key in zero.keys(True, True):
        assert stored[key].dtype == zero[key].dtype, key
        assert stored[key].shape[1:] == zero[key].shape[1:], key
    assert stored_flags(zero) == {flag: flag in flags for flag in ("depth", "target", "compass")}
    buffer = make_dataset(tmp_path, SIZE, write_filter=KeepAll(), capacity=20, **on)
    buffer.extend(rows)
    assert torch.equal(buffer[:n]["pixels"], rows["pixels"])
    if flags:  # reopened without the flags: refused, naming what is stored
        with pytest.raises(ValueError, match=f"{flags[0]}=True"):
            make_dataset(tmp_path, SIZE, write_filter=KeepAll(), capacity=20)


def test_rows_without_a_flagged_column_are_refused_naming_where_it_comes_from():
    from collectors.record import ImitationRecord

    with pytest.raises(KeyError, match=r"\['compass'\].*Compass transform"):
        ImitationRecord(SIZE, compass=True).inv(rollout_rows(3))
