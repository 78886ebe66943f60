"""Held-out evaluation's metrics (pipeline.eval.session.evaluate_policy: the TorchRL env + a
TensorDict policy) and its MP4 (pipeline.reporting.video), on tiny hand-written worlds."""

import functools
import math

import numpy as np
import pytest
import torch
from tests.helpers.eval_factories import (CycleLogits, FixedLogits, LearnerMixture,
                                          MixtureFactory, ModeLogits, mode_actor)
from torch import nn

from envs.core import NavConfig, NavTask
from pipeline.eval.session import (METRICS, EvalSession, EvalSpec, episode_from_rollout,
                                 evaluate_policy, summarise, write_video)
from pipeline.build.parts import WorldFactory
from pipeline.reporting.video import read_video

FORWARD, REVERSE, LEFT, RIGHT = range(4)
CORRIDOR = "*******\n*S...G*\n*.....*\n*******"
# Spawn faces east (the demonstration's first move); driving on hits the wall after col 3.
DEAD_END = "******\n*S..**\n***.**\n***G**\n******"
HAZARD = "*******\n*S.L.G*\n*.....*\n*******"
TINY = {"image_size": (24, 24), "depth": False}


pytestmark = pytest.mark.usefixtures("one_torch_thread")  # tests/conftest.py


def world(layout=None, suite="course-test", textures="static", **extra):
    """The env factory the harness builds (pipeline.build.parts.WorldFactory); ``layout``: a
    hand-written layout text driven instead of the suite."""
    layouts = {} if layout is None else {"layouts": (layout,)}
    return WorldFactory(suite, textures, {**TINY, **layouts, **extra})


def mixture(make_learner, **flags):
    """The imitation rows' evaluation policy (alpha = 0) around a learner."""
    return LearnerMixture(make_learner, **flags)


def forward_policy(**flags):
    return mixture(functools.partial(FixedLogits, (5.0, 0.0, 0.0, 0.0)), **flags)


def evaluate(env_factory, policy_factory, weights=None, video_path=None, **spec):
    """evaluate_policy of a fresh ``policy_factory()``'s weights (or ``weights``)."""
    weights = policy_factory().state_dict() if weights is None else weights
    return evaluate_policy(EvalSpec(env_factory, policy_factory, **spec), weights, video_path)


def test_forward_on_a_corridor_succeeds_with_spl_near_one():
    result = evaluate(world(CORRIDOR), forward_policy())
    assert set(result) == set(METRICS) and all(isinstance(v, float) for v in result.values())
    assert result["success"] == 1.0 and result["death_rate"] == 0.0 and result["episodes"] == 1
    assert result["spl"] > 0.9
    assert result["distance"] < 0.6  # entered the goal cell: at most ~half a cell from its centre
    assert result["accuracy"] == 1.0  # pi_t says forward all along the corridor
    # 3.5 m at 2 m/s and 10 steps/s: about 18 steps
    assert 15 <= result["episode_length"] <= 22
    assert result["return"] == 10.0 and result["successes"] == 1.0


def test_forward_into_a_wall_fails_with_the_geodesic_distance_left():
    result = evaluate(world(DEAD_END, time_limit=2.0), forward_policy())
    assert result["success"] == 0.0 and result["spl"] == 0.0 and result["death_rate"] == 0.0
    assert result["episode_length"] == 20  # truncated at the time limit
    # stuck in cell (1, 3) against the wall: ~1 m to the centre of (2, 3), then 1 m to the goal
    assert 1.9 < result["distance"] < 2.3, result["distance"]
    assert 0.0 < result["accuracy"] < 1.0  # pi_t turns right at the corner, the net does not


def test_forward_into_lava_counts_a_death():
    result = evaluate(world(HAZARD), forward_policy())
    assert result["death_rate"] == 1.0 and result["success"] == 0.0
    assert result["distance"] > 1.5


def test_accuracy_equals_the_hand_counted_agreement_with_the_labels():
    actions = [FORWARD, FORWARD, LEFT, FORWARD, RIGHT, RIGHT, FORWARD, REVERSE]
    result = evaluate(world(DEAD_END, time_limit=3.0),
                      mixture(functools.partial(CycleLogits, actions)), seed=3)
    # Replay the same actions in a fresh world and count agreements with obs['expert_action'].
    task = NavTask(NavConfig(**TINY, layouts=(DEAD_END,), time_limit=3.0, layout=0), seed=3)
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
    slow = functools.partial(FixedLogits, (1.0, 0.0, 0.0, 0.0))  # p(forward) = e/(e+3) ~ 0.48
    full = evaluate(world(CORRIDOR), mixture(slow))
    throttled = evaluate(world(CORRIDOR, speed_action=True), mixture(slow, speed=True))
    assert full["success"] == throttled["success"] == 1.0
    assert throttled["episode_length"] > 1.6 * full["episode_length"]


def dropout_then_mode_logits():
    return nn.Sequential(nn.Dropout(0.5), ModeLogits())


def test_eval_mode_is_used_inside_and_the_live_policy_is_left_alone():
    pixels = torch.zeros(1, 24, 24, 3, dtype=torch.uint8)
    assert int(ModeLogits().train()(pixels).argmax()) == LEFT  # train mode turns on the spot
    factory = mixture(dropout_then_mode_logits)
    live = factory()  # the learner's policy, whose weights are evaluated
    live.train()
    live.learner[0].eval()  # mixed modes must stay exactly as they are
    modes = [m.training for m in live.modules()]
    result = evaluate(world(CORRIDOR), factory, live.state_dict())
    # every decision forward (pi_t's label in the corridor), so all were taken in eval mode
    assert result["success"] == 1.0 and result["accuracy"] == 1.0
    assert [m.training for m in live.modules()] == modes
    assert live.current_alpha is None  # the evaluation acted with its own policy
    live.eval()
    evaluate(world(CORRIDOR), factory, live.state_dict())
    assert not any(m.training for m in live.modules())
    # a plain actor (no MixturePolicy to switch its acting copy): the evaluation's own eval()
    actor = mode_actor().train()
    result = evaluate(world(CORRIDOR), mode_actor, actor.state_dict())
    assert result["success"] == 1.0 and result["accuracy"] == 1.0 and actor.training


def test_course_layouts_with_a_real_network_are_in_range_and_repeatable():
    torch.manual_seed(0)
    factory = MixtureFactory((24, 24))
    weights = factory().state_dict()
    static = world(suite="course-train", time_limit=4.0)
    first = evaluate(static, factory, weights, layouts=[0, 2])
    repeated, plain = driven(static, factory, weights, layouts=[0, 2])
    assert first == repeated
    assert first["episodes"] == 2.0
    for key in ("success", "accuracy", "spl", "death_rate", "success_lo", "success_hi"):
        assert 0.0 <= first[key] <= 1.0, key
    assert first["distance"] > 0 and 1 <= first["episode_length"] <= 40
    random = world(suite="course-train", textures="random", time_limit=4.0)
    result, drawn = driven(random, factory, weights, layouts=[0, 2])
    over_successes = ("path_ratio", "success_length")  # NaN when no episode succeeded
    assert all(math.isfinite(v) for k, v in result.items()
               if k not in over_successes or result["successes"])
    # the evaluation world wears the textures asked for: the first view of each episode (the
    # same spawn, the same pose) differs from the static world's, and is the same again
    # under the same seed, as are the metrics
    assert len(drawn) == len(plain) == 2
    assert all(not torch.equal(a, b) for a, b in zip(drawn, plain)), "random textures = static"
    again, redrawn = driven(random, factory, weights, layouts=[0, 2])
    assert again == result and all(torch.equal(a, b) for a, b in zip(redrawn, drawn))


def driven(env_factory, policy_factory, weights, **spec):
    """The metrics of :func:`evaluate` and the first view of each episode."""
    session = EvalSession(EvalSpec(env_factory, policy_factory, **spec))
    rollouts = [rollout for _, _, rollout in session.rollouts(weights)]
    views = [rollout["pixels"][0] for rollout in rollouts]
    return summarise([episode_from_rollout(r) for r in rollouts]), views


class _FiveWay(nn.Module):
    def forward(self, pixels):
        return torch.zeros(pixels.shape[0], 5)


class _TupleNet(nn.Module):
    def forward(self, pixels):
        return (torch.zeros(pixels.shape[0], 4),)


def test_bad_input_is_rejected_with_the_fix():
    corridor = world(CORRIDOR)
    with pytest.raises(ValueError, match=r"logits of shape \(5,\).*num_actions=4"):
        evaluate(corridor, mixture(_FiveWay))
    with pytest.raises(TypeError, match="nn.Module"):  # MixturePolicy over a plain function
        evaluate(corridor, mixture(lambda: (lambda x: x)), {})
    with pytest.raises(TypeError, match="nn.Module"):  # a policy that is no module
        evaluate(corridor, lambda: (lambda td: td), {})
    with pytest.raises(TypeError, match="returned tuple.*tensor of logits"):
        evaluate(corridor, mixture(_TupleNet))
    nan = functools.partial(FixedLogits, (math.nan, 0.0, 0.0, 0.0))
    with pytest.raises(ValueError, match="non-finite logits; check its weights"):
        evaluate(corridor, mixture(nan))
    with pytest.raises(ValueError, match=r"out of range.*10 layouts"):
        evaluate(world(), forward_policy(), layouts=[0, 10])
    with pytest.raises(ValueError, match="layouts is empty"):
        evaluate(world(), forward_policy(), layouts=[])
    with pytest.raises(TypeError, match="unexpected keyword argument .imagesize.*known options"):
        evaluate(WorldFactory("course-test", "static", {**TINY, "imagesize": (8, 8)}),
                 forward_policy())


def test_evaluation_video_is_written_and_plays_back(tmp_path):
    path = tmp_path / "videos" / "eval.mp4"
    result = evaluate(world(CORRIDOR), forward_policy(), video_path=path)
    count, (width, height), first = read_video(path)
    assert count == result["episode_length"] + 1  # one frame per decision, plus the last view
    # rows = 4 cells at >= 40 px (min height 160) + caption; view scaled to the map's height
    assert height == 24 + 160 and width == 160 + 4 + 7 * 40
    assert first.std() > 20  # a real picture, not a blank frame


def test_video_draws_the_path_and_the_agent(tmp_path):
    factory = forward_policy()
    session = EvalSession(EvalSpec(world(CORRIDOR, time_limit=0.8), factory))
    [(index, _, rollout)] = list(session.rollouts(factory().state_dict()))
    assert rollout.shape == (8,)  # 8 decisions forward, then the last view
    video = write_video(tmp_path / "a.mp4", session.base.task.layouts[index], rollout,
                        px=32, min_height=0)
    frame = video.last_frame
    map_part = frame[24:, 128 + 4:]
    magenta = (map_part[..., 0] > 200) & (map_part[..., 1] < 60) & (map_part[..., 2] > 200)
    rows, cols = np.nonzero(magenta)
    # path from the spawn centre (x = 48 px) eastwards along row 1 (y = 48 px)
    assert magenta.sum() > 30 and abs(np.median(rows) - 48) < 4 and cols.min() < 56
    assert read_video(tmp_path / "a.mp4")[0] == video.frames == 9


def test_no_reversal_never_undoes_its_last_turn_and_forgets_it_between_episodes():
    # A learner alternating left, right, ... (one per call, counted over both episodes);
    # each episode is 5 decisions long.
    alternate = functools.partial(CycleLogits, [LEFT, RIGHT])
    for no_reversal, expected in (
            (False, [[LEFT, RIGHT, LEFT, RIGHT, LEFT], [RIGHT, LEFT, RIGHT, LEFT, RIGHT]]),
            # the reversal is ruled out, forward is next best; a new episode starts without
            # a last turn, so its first right turn (after the last left one) is allowed
            (True, [[LEFT, FORWARD, LEFT, FORWARD, LEFT], [RIGHT, FORWARD, RIGHT, FORWARD, RIGHT]])):
        factory = mixture(alternate, no_reversal=no_reversal)
        spec = EvalSpec(world(CORRIDOR, time_limit=0.5), factory, episodes=2)
        rollouts = [r for _, _, r in EvalSession(spec).rollouts({})]
        assert [r.get("action").tolist() for r in rollouts] == expected, no_reversal
        assert bool(rollouts[1].get("is_init")[0]) and not rollouts[1].get("is_init")[1:].any()
        # evaluate_policy's metrics are those of exactly these rollouts
        assert evaluate_policy(spec, {}) == summarise([episode_from_rollout(r) for r in rollouts])


def test_per_episode_records_match_the_summary_and_the_seeding_rule():
    """One row per (episode k, layout), in driving order, seeded ``seed + i + k * len(suite)``;
    their outcomes add up to the summary's counts (forward: success, timeout, death)."""
    three = WorldFactory("course-test", "static",
                         {**TINY, "layouts": (CORRIDOR, DEAD_END, HAZARD), "time_limit": 2.0})
    records = []
    policy = forward_policy()
    result = evaluate_policy(EvalSpec(three, policy, episodes=2, seed=5),
                             policy().state_dict(), records=records)
    assert [(r["episode"], r["layout"]) for r in records] == [(k, i) for k in (0, 1)
                                                              for i in (0, 1, 2)]
    assert [r["seed"] for r in records] == [5 + i + 3 * k for k in (0, 1) for i in (0, 1, 2)]
    assert [r["outcome"] for r in records] == ["success", "timeout", "death"] * 2
    assert sum(r["success"] for r in records) == result["successes"] == 2
    assert sum(r["death"] for r in records) / len(records) == result["death_rate"]
    assert sum(r["steps"] for r in records) / len(records) == result["episode_length"]
    assert records[1]["steps"] == 20 and records[0]["spl"] > 0.9 and records[1]["spl"] == 0
    assert all(isinstance(r["layout_name"], str) for r in records)


def test_per_episode_records_name_the_textures_each_episode_was_drawn():
    """A held-out-texture evaluation writes, per row, the wall and floor it drew: names of
    the held-out split, drawn again the same from the same seeds (a static world: its one
    wall and floor)."""
    from envs import textures

    def names(mode):
        world = WorldFactory("course-test", mode, {**TINY, "layouts": (CORRIDOR, DEAD_END),
                                                   "time_limit": 1.0})
        records, policy = [], forward_policy()
        evaluate_policy(EvalSpec(world, policy, episodes=3, seed=2), policy().state_dict(),
                        records=records)
        return [(r["wall_texture"], r["floor_texture"]) for r in records]

    held = names("heldout")
    assert {w for w, _ in held} <= {s.name for s in textures.split("wall", "heldout")}
    assert {f for _, f in held} <= {s.name for s in textures.split("floor", "heldout")}
    assert len(set(held)) > 1 and names("heldout") == held
    assert set(names("static")) == {(textures.STATIC_WALL.name, textures.STATIC_FLOOR.name)}


def test_pipeline_eval_drives_on_one_torch_thread_unless_the_user_set_omp(monkeypatch):
    from pipeline.__main__ import _one_thread

    before = torch.get_num_threads()
    try:
        torch.set_num_threads(2)
        monkeypatch.setenv("OMP_NUM_THREADS", "2")
        _one_thread()
        assert torch.get_num_threads() == 2  # the user's choice stands
        monkeypatch.delenv("OMP_NUM_THREADS")
        _one_thread()
        assert torch.get_num_threads() == 1
    finally:
        torch.set_num_threads(before)
