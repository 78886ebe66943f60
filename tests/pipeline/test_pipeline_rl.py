"""The reinforcement-learning parts: the frame-once replay memory (bytes per transition,
transitions, n-step, reopen) and the collector workers' failure reports."""


import numpy as np
import pytest
import torch
from tensordict import TensorDict
from torchrl.envs.transforms import Transform

from collectors import AgentNodeError
from losses import make_egreedy_policy, make_q_network

from collectors.frame_replay import SCALARS, FrameReplay
from collectors.rl_nodes import EvalModePolicy, RLNodes
from pipeline.build.parts import WorldFactory

SCALAR_BYTES = sum(torch.empty(0, dtype=d).element_size() for d in SCALARS.values())


# -- the replay memory ---------------------------------------------------------------------
def _codes(codes, hw):
    """Frames whose first pixel spells the integer ``code`` (24 bits) over ``hw``."""
    x = torch.tensor(codes, dtype=torch.int64)
    rgb = torch.stack([(x >> 16) & 255, (x >> 8) & 255, x & 255], -1).to(torch.uint8)
    return rgb[:, None, None, :].expand(-1, *hw, 3).clone()


def _decode(pixels):
    p = pixels[:, 0, 0].long()
    return (p[:, 0] << 16) | (p[:, 1] << 8) | p[:, 2]


def worker_batches(node, lengths, steps_per_batch, hw):
    """A worker's batches over episodes of ``lengths``: frame code = episode * 1000 + t,
    action t % 4, reward t; even episodes terminate, odd ones are truncated."""
    steps = []
    for e, length in enumerate(lengths):
        ep = (node * 100 + e) * 1000
        steps += [(ep + t, t % 4, float(t), t == length - 1 and e % 2 == 0,
                   t == length - 1 and e % 2 == 1, node * 1000 + e) for t in range(length)]
    for i in range(0, len(steps) - steps_per_batch + 1, steps_per_batch):
        c, a, r, term, trunc, traj = (list(v) for v in zip(*steps[i:i + steps_per_batch]))
        col = lambda v, d: torch.tensor(v, dtype=d).unsqueeze(-1)
        yield TensorDict({
            "pixels": _codes(c, hw), "action": torch.tensor(a),
            "node_id": torch.full((len(c),), node), ("collector", "traj_ids"): torch.tensor(traj),
            ("next", "pixels"): _codes([v + 1 for v in c], hw),
            ("next", "reward"): col(r, torch.float32),
            ("next", "terminated"): col(term, torch.bool),
            ("next", "truncated"): col(trunc, torch.bool),
            ("next", "done"): col([x or y for x, y in zip(term, trunc)], torch.bool)},
            [len(c)])


def fill(replay, hw, steps_per_batch=32):
    rng = np.random.default_rng(0)
    streams = [worker_batches(n, rng.integers(10, 60, 30).tolist(), steps_per_batch, hw)
               for n in (0, 1)]
    for pair in zip(*streams):  # two workers' batches interleaved, as the collector yields
        for batch in pair:
            replay.extend(batch)


def test_replay_stores_each_frame_once(tmp_path):
    hw = (24, 64)  # DQN's default view: 48x64 rendered, bottom half kept
    replay = FrameReplay(tmp_path / "replay", hw, capacity=5_000)
    fill(replay, hw)
    frame = hw[0] * hw[1] * 3
    per_transition = replay.bytes_per_transition()  # memmap file bytes / row x rows / step
    print(f"\nbytes per transition {per_transition:.0f} = {per_transition / frame:.3f} x "
          f"one raw uint8 frame ({frame} B); scalars {SCALAR_BYTES} B/row")
    assert replay.storage_bytes() == replay.capacity * (frame + SCALAR_BYTES)
    assert per_transition <= 1.2 * frame + SCALAR_BYTES
    assert per_transition < 0.6 * (2 * frame)  # what storing s and s' would cost


def test_replay_transitions_and_n_step_targets_follow_the_episodes(tmp_path):
    hw = (4, 5)
    replay = FrameReplay(tmp_path / "replay", hw, capacity=600, seed=1)
    fill(replay, hw, steps_per_batch=8)
    assert replay.written > replay.capacity  # the ring wrapped: old transitions were dropped
    assert len(replay) == int((replay.successor >= 0).sum())  # the running count holds
    one = replay.sample(512)
    s, s2 = _decode(one["pixels"]), _decode(one["next", "pixels"])
    assert torch.equal(s2, s + 1)  # s' is the next frame of the same episode
    drawn = torch.bincount(torch.cat([_decode(replay.sample(512)["pixels"]) for _ in range(40)]))
    complete = torch.bincount(_decode(replay.buffer.storage.get(
        (replay.successor >= 0).nonzero().squeeze(-1))["pixels"]), minlength=len(drawn))
    assert torch.equal(drawn > 0, complete[:len(drawn)] > 0)  # every complete one, no other
    assert torch.equal(one["action"], (s % 1000) % 4)
    assert torch.equal(one["next", "reward"].squeeze(-1), (s % 1000).float())
    gamma = 0.5
    three = replay.sample(512, gamma=gamma, n_steps=3)
    s, s2 = _decode(three["pixels"]), _decode(three["next", "pixels"])
    n = three["steps_to_next_obs"].squeeze(-1)
    assert torch.equal(s2, s + n) and set(n.tolist()) == {1, 2, 3}  # cut at episode ends
    t = (s % 1000).float()
    expected = sum(gamma ** k * (t + k) * (n > k) for k in range(3))
    torch.testing.assert_close(three["next", "reward"].squeeze(-1), expected)
    ended = three["next", "done"].squeeze(-1)
    assert torch.equal(ended, three["next", "terminated"].squeeze(-1)
                       | three["next", "truncated"].squeeze(-1)) and ended.any()
    replay.save()
    again = FrameReplay(tmp_path / "replay", hw, capacity=600)
    assert torch.equal(again.successor, replay.successor) and len(again) == len(replay)
    with pytest.raises(ValueError, match="same capacity"):
        FrameReplay(tmp_path / "replay", hw, capacity=700)


# -- collector workers ---------------------------------------------------------------------
class FailAtStep(Transform):
    """Test fault: raise at the ``step``-th env step."""

    def __init__(self, step):
        super().__init__()
        self.step, self.count = step, 0

    def _step(self, tensordict, next_tensordict):
        self.count += 1
        if self.count >= self.step:
            raise RuntimeError("injected failure")
        return next_tensordict


class Faulty:
    def __call__(self):
        return FailAtStep(20)


def test_a_failing_worker_stops_the_batches_with_its_traceback(tmp_path):
    factory = WorldFactory("course-train", "static", {"image_size": (16, 16), "depth": False},
                            Faulty())
    policy = EvalModePolicy(make_egreedy_policy(make_q_network(in_hw=(16, 16))))
    nodes = RLNodes(factory, policy, num_nodes=2, run_dir=tmp_path, frames_per_batch=8)
    try:
        with pytest.raises(AgentNodeError, match="injected failure") as failure:
            for _ in nodes.start().batches():
                pass
    finally:
        nodes.shutdown()
    assert "test_pipeline_rl.py" in failure.value.worker_traceback
