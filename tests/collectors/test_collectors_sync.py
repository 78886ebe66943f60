"""The reproducible mode's nodes: the same nodes taking turns in this process (32x32 mazes)."""

import functools

import torch
from tests.helpers.tiny_nets import PixelMeanNet

import envs
from collectors import MixturePolicy, make_dataset, make_parts
from collectors.sync_nodes import SyncAgentNodes, SyncRLNodes

SIZE = (32, 32)
ENV = functools.partial(envs.make_env, image_size=SIZE, depth=False, time_limit=2.0)


def collect(root, turns=3, updates_per_turn=5):
    torch.manual_seed(0)
    schedule, write_filter = make_parts("alpha-decay", "all")
    dataset = make_dataset(root, SIZE, write_filter=write_filter, capacity=5_000, seed=0)
    policy = MixturePolicy(PixelMeanNet(), schedule, seed=1)
    with SyncAgentNodes(ENV, policy, dataset, num_nodes=2, seed=3,
                        updates_per_turn=updates_per_turn) as nodes:
        nodes.check(0)  # the first turn is due before any update
        sizes = [len(dataset)]
        nodes.check(updates_per_turn - 1)  # not due yet
        sizes.append(len(dataset))
        nodes.update_policy_weights_()
        nodes.check(updates_per_turn * (turns - 1))
        sizes.append(len(dataset))
    return dataset[: len(dataset)], sizes


def test_sync_nodes_take_turns_and_repeat_from_their_seed(tmp_path):
    first, sizes = collect(tmp_path / "a")
    again, _ = collect(tmp_path / "b")
    assert 0 < sizes[0] == sizes[1] < sizes[2]  # a turn when due, none before
    assert len(set(first["episode_id"][first["node_id"] == 0].tolist())) >= 3  # 3 turns
    assert set(first["node_id"].tolist()) == {0, 1}
    assert first["policy_version"].max() == 1  # runs after the push carry the new version
    assert (first == again).all()  # every stored state, id and label repeats


def test_sync_rl_nodes_yield_each_node_in_turn(tmp_path):
    from tensordict.nn import TensorDictModule

    from collectors.rl_nodes import EvalModePolicy

    class Forward(torch.nn.Module):
        def forward(self, pixels):
            return torch.zeros(pixels.shape[:-3], dtype=torch.int64)

    policy = EvalModePolicy(TensorDictModule(Forward(), ["pixels"], ["action"]))
    nodes = SyncRLNodes(ENV, policy, num_nodes=2, seed=3, run_dir=tmp_path, frames_per_batch=8)
    try:
        batches = nodes.batches()
        ids = [int(next(batches)["node_id"][0]) for _ in range(4)]
        assert ids == [0, 1, 0, 1]
        assert nodes.stats()["states_seen"] == [16, 16]
        assert (nodes.lag(next(batches)) == 0).all()
    finally:
        nodes.shutdown()
