"""Held-out evaluation (pipeline.evaluate) and its MP4 (pipeline.reporting.video) on tiny worlds."""

import math

import numpy as np
import pytest
import torch
from torch import nn

from envs.core import NavConfig, NavTask
from losses.networks import Seed000Net
from pipeline.evaluate import METRICS, evaluate
from pipeline.reporting.video import EpisodeVideo, read_video

FORWARD, REVERSE, LEFT, RIGHT = range(4)
CORRIDOR = "*******\n*S...G*\n*.....*\n*******"
# Spawn faces east (the demonstration's first move); driving on hits the wall after col 3.
DEAD_END = "******\n*S..**\n***.**\n***G**\n******"
HAZARD = "*******\n*S.L.G*\n*.....*\n*******"
TINY = {"image_size": (24, 24), "depth": False}


class Fixed(nn.Module):
    """Always the same logits; records the train flag it ran with."""

    def __init__(self, logits):
        super().__init__()
        self.register_buffer("logits", torch.tensor(logits, dtype=torch.float32))
        self.seen_training = []

    def forward(self, pixels):
        assert pixels.dtype == torch.uint8 and pixels.ndim == 4 and pixels.shape[-1] == 3
        self.seen_training.append(self.training)
        return self.logits.expand(pixels.shape[0], 4)


class Cycle(nn.Module):
    """Plays a fixed cycle of actions, one per call."""

    def __init__(self, actions):
        super().__init__()
        self.actions, self.calls = actions, 0

    def forward(self, pixels):
        logits = torch.zeros(pixels.shape[0], 4)
        logits[:, self.actions[self.calls % len(self.actions)]] = 3.0
        self.calls += 1
        return logits


def forward_net():
    return Fixed([5.0, 0.0, 0.0, 0.0])


def options(layout, **extra):
    return {**TINY, "layouts": (layout,), **extra}


def test_forward_on_a_corridor_succeeds_with_spl_near_one():
    result = evaluate(forward_net(), options(CORRIDOR))
    assert set(result) == set(METRICS) and all(isinstance(v, float) for v in result.values())
    assert result["success"] == 1.0 and result["death_rate"] == 0.0 and result["episodes"] == 1
    assert result["spl"] > 0.9
    assert result["distance"] < 0.6  # entered the goal cell: at most ~half a cell from its centre
    assert result["accuracy"] == 1.0  # pi_t says forward all along the corridor
    # 3.5 m at 2 m/s and 10 steps/s: about 18 steps
    assert 15 <= result["episode_length"] <= 22


def test_forward_into_a_wall_fails_with_the_geodesic_distance_left():
    result = evaluate(forward_net(), options(DEAD_END, time_limit=2.0))
    assert result["success"] == 0.0 and result["spl"] == 0.0 and result["death_rate"] == 0.0
    assert result["episode_length"] == 20  # truncated at the time limit
    # stuck in cell (1, 3) against the wall: ~1 m to the centre of (2, 3), then 1 m to the goal
    assert 1.9 < result["distance"] < 2.3, result["distance"]
    assert 0.0 < result["accuracy"] < 1.0  # pi_t turns right at the corner, the net does not


def test_forward_into_lava_counts_a_death():
    result = evaluate(forward_net(), options(HAZARD))
    assert result["death_rate"] == 1.0 and result["success"] == 0.0
    assert result["distance"] > 1.5


def test_accuracy_equals_the_hand_counted_agreement_with_the_labels():
    actions = [FORWARD, FORWARD, LEFT, FORWARD, RIGHT, RIGHT, FORWARD, REVERSE]
    opts = options(DEAD_END, time_limit=3.0)
    result = evaluate(Cycle(actions), opts, seed=3)
    # Replay the same actions in a fresh world and count agreements with obs['expert_action'].
    task = NavTask(NavConfig(**opts, layout=0), seed=3)
    obs, agree, steps, done = task.reset(), 0, 0, False
    while not done:
        action = actions[steps % len(actions)]
        agree += int(obs["expert_action"]) == action
        obs, _, terminated, truncated, _ = task.step(action)
        steps, done = steps + 1, terminated or truncated
    assert result["episode_length"] == steps == 30
    assert 0 < agree < steps
    assert result["accuracy"] == pytest.approx(agree / steps)


def test_speed_action_drives_at_the_softmax_probability():
    slow = Fixed([1.0, 0.0, 0.0, 0.0])  # p(forward) = e / (e + 3) ~ 0.48
    full = evaluate(slow, options(CORRIDOR))
    throttled = evaluate(slow, options(CORRIDOR, speed_action=True))
    assert full["success"] == throttled["success"] == 1.0
    assert throttled["episode_length"] > 1.6 * full["episode_length"]


def test_train_eval_modes_are_restored_and_eval_is_used_inside():
    net = nn.Sequential(nn.Dropout(0.5), forward_net())
    net.train()
    net[0].eval()  # mixed modes must come back exactly
    evaluate(net, options(CORRIDOR))
    assert net.training and not net[0].training and net[1].training
    assert net[1].seen_training and not any(net[1].seen_training)
    net.eval()
    evaluate(net, options(CORRIDOR))
    assert not any(m.training for m in net.modules())


def test_course_test_layouts_with_a_real_network_are_in_range_and_repeatable():
    torch.manual_seed(0)
    net = Seed000Net((24, 24))
    opts = {**TINY, "time_limit": 4.0, "suite": "course-train", "textures": "random"}
    first = evaluate(net, opts, layouts=[0, 2])
    assert first == evaluate(net, opts, layouts=[0, 2])
    assert first["episodes"] == 2.0
    for key in ("success", "accuracy", "spl", "death_rate"):
        assert 0.0 <= first[key] <= 1.0, key
    assert first["distance"] > 0 and 1 <= first["episode_length"] <= 40
    random = evaluate(net, opts, layouts=[0, 2], textures="random")
    assert all(math.isfinite(v) for v in random.values())


def test_bad_input_is_rejected_with_the_fix():
    with pytest.raises(ValueError, match=r"shape \(1, 5\).*num_actions=4"):
        evaluate(_FiveWay(), options(CORRIDOR))
    with pytest.raises(TypeError, match="nn.Module"):
        evaluate(lambda x: x, options(CORRIDOR))
    with pytest.raises(TypeError, match="returned tuple"):
        evaluate(_TupleNet(), options(CORRIDOR))
    with pytest.raises(ValueError, match=r"out of range.*10 layouts"):
        evaluate(forward_net(), TINY, layouts=[0, 10])
    with pytest.raises(ValueError, match="layouts is empty"):
        evaluate(forward_net(), TINY, layouts=[])
    with pytest.raises(TypeError, match="unknown option"):
        evaluate(forward_net(), {**TINY, "imagesize": (8, 8)})


class _FiveWay(nn.Module):
    def forward(self, pixels):
        return torch.zeros(pixels.shape[0], 5)


class _TupleNet(nn.Module):
    def forward(self, pixels):
        return (torch.zeros(pixels.shape[0], 4),)


def test_evaluation_video_is_written_and_plays_back(tmp_path):
    path = tmp_path / "videos" / "eval.mp4"
    result = evaluate(forward_net(), options(CORRIDOR), video_path=path)
    count, (width, height), first = read_video(path)
    assert count == result["episode_length"] + 1  # one frame per decision, plus the last view
    # rows = 4 cells at >= 40 px (min height 160) + caption; view scaled to the map's height
    assert height == 24 + 160 and width == 160 + 4 + 7 * 40
    assert first.std() > 20  # a real picture, not a blank frame


def test_video_draws_the_path_and_the_agent(tmp_path):
    task = NavTask(NavConfig(**options(CORRIDOR), layout=0), seed=0)
    obs = task.reset()
    with EpisodeVideo(tmp_path / "a.mp4", task.layout, px=32, min_height=0) as video:
        video.add(obs, FORWARD, 0.9)
        for _ in range(8):
            obs = task.step(FORWARD)[0]
            video.add(obs, FORWARD, 0.9)
    frame = video.last_frame
    map_part = frame[24:, 128 + 4:]
    magenta = (map_part[..., 0] > 200) & (map_part[..., 1] < 60) & (map_part[..., 2] > 200)
    rows, cols = np.nonzero(magenta)
    # path from the spawn centre (x = 48 px) eastwards along row 1 (y = 48 px)
    assert magenta.sum() > 30 and abs(np.median(rows) - 48) < 4 and cols.min() < 56
    assert read_video(tmp_path / "a.mp4")[0] == video.frames == 9


def test_net_agent_with_no_reversal_never_undoes_its_last_turn():
    from pipeline.evaluate import NetAgent

    class Flip(nn.Module):  # bright view: left, dark view: right; forward second
        def forward(self, pixels):
            bright = float(pixels.float().mean() > 127)
            return torch.tensor([[1.0, -1.0, 2 * bright, 2 * (1 - bright)]])

    views = [{"pixels": np.full((4, 4, 3), 255 * (k % 2 == 0), np.uint8)} for k in range(4)]
    for no_reversal, expected in ((False, [LEFT, RIGHT, LEFT, RIGHT]),
                                  (True, [LEFT, FORWARD, LEFT, FORWARD])):
        agent = NetAgent(Flip(), no_reversal=no_reversal)
        agent.reset()
        assert [agent.act(v)[0] for v in views] == expected
        agent.reset()
        assert agent.act(views[1])[0] == RIGHT  # a new episode starts without a last turn
