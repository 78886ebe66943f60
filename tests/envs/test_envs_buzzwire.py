"""The buzz-wire world: actions, rewards, hits, features, suites, expert, interfaces, pixels."""

import math

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from torchrl.envs.utils import check_env_specs

import envs
from envs.buzzwire.features import FEATURE_SIZES, action_index, action_table
from envs.buzzwire.task import BuzzConfig, BuzzTask, expert_success
from envs.buzzwire.wires import EVAL_SEEDS, TRAIN_SEEDS, Wire, draw, load_distribution, load_wires
from envs.buzzwire.world import GAP, WIRE_RADIUS

STRAIGHT = Wire("straight", 0, 0.0, (0.0,), (1.0,), (0.0,))  # y = 0, x in [0, 1] m
FORWARD = action_index((1, 0, 0))
LEFT = action_index((0, 1, 0))


def task(reward="end_to_end", **options):
    options.setdefault("pixels", False)
    return BuzzTask(BuzzConfig(wires=(STRAIGHT,), wire=0, reward=reward, **options), seed=0)


def test_action_table_follows_appendix_a():
    table = action_table()
    assert table.shape == (27, 3)
    # Appendix A rows (x, y, theta) = (u, w, theta): 0 (-1,-1,-1), 5 (0,-1,1), 13 no-op,
    # 15 (1,0,-1), 19 (-1,1,0), 26 (1,1,1).
    for index, move in [(0, (-1, -1, -1)), (5, (0, -1, 1)), (13, (0, 0, 0)), (15, (1, 0, -1)),
                        (19, (-1, 1, 0)), (26, (1, 1, 1))]:
        assert tuple(table[index]) == move and action_index(move) == index
    short = action_table(noop=False)
    assert short.shape == (26, 3) and not (short == 0).all(axis=1).any()
    assert tuple(short[13]) == (0, 0, 1) and action_index((0, 0, 1), noop=False) == 13
    with pytest.raises(ValueError, match="no-op"):
        action_index((0, 0, 0), noop=False)


def test_progress_reward_on_a_straight_wire_is_scale_times_arc_length():
    world = task(progress_scale=7.0, finish_reward=0.0)
    world.reset()
    total = sum(world.step(FORWARD)[1] for _ in range(10))
    assert total == pytest.approx(7.0 * 10 * 0.01, rel=1e-6)
    assert world.step(action_index((-1, 0, 0)))[1] == pytest.approx(-7.0 * 0.01, rel=1e-6)


def test_lateral_moves_hit_the_post_at_the_gap():
    world = task()
    world.reset()
    clear = int((GAP / 2 - WIRE_RADIUS) / 0.005)  # lateral steps before the post meets the wire
    for _ in range(clear):
        _, reward, terminated, _, info = world.step(LEFT)
        assert not info["hit"] and not terminated
    _, reward, terminated, _, info = world.step(LEFT)
    assert info["hit"] and terminated and reward == -10000.0 and not info["success"]


def put_loop_on_wire(world):
    """Slide the loop laterally until a post touches the wire (the hand-placed hit)."""
    for _ in range(6):
        world.step(LEFT)
    world.move(0, 1, 0)
    assert world.world.hit()


def test_sparse_hit_accumulates_to_the_step_limit():
    world = task(reward="sparse", max_steps=20)
    world.reset()
    put_loop_on_wire(world)
    rewards, done, info = [], False, {}
    while not done:  # back off the wire (2 steps), then stay put: the penalty goes on
        move = (0, -1, 0) if len(rewards) < 2 else (0, 0, 0)
        _, reward, terminated, truncated, info = world.step(action_index(move))
        rewards.append(reward)
        done = terminated or truncated
    assert truncated and not info["hit"] and len(rewards) == 14  # 6 steps before, 14 after
    assert rewards == [-100.0] * 14 and not info["success"]


def test_finish_without_hit_is_success():
    world = task(reward="sparse")
    world.reset()
    for steps in range(1, 200):
        _, reward, terminated, _, info = world.step(FORWARD)
        if terminated:
            break
    assert info["success"] and reward == 2000.0 and steps == 90  # 0.05 m .. 0.95 m


def onehot(features):
    out, at = {}, 0
    for name, size in FEATURE_SIZES.items():
        part = features[at:at + size]
        assert part.sum() == 1.0
        out[name], at = int(part.argmax()), at + size
    return out


def test_features_of_hand_placed_loops():
    world = task()
    obs = world.reset()  # centred, aligned with the wire
    assert onehot(obs["features"]) == {"front": 3, "back": 3, "orientation": 10, "future": 4}
    # 7 sections of 60/7 = 8.6 mm across the hollow part, section 0 on the +w (blue) side.
    world.move(0, 2, 0)  # 10 mm to +w: the wire at w = -10 mm, section 4
    f = onehot(world.step(action_index((0, 0, 0)))[0]["features"])
    assert (f["front"], f["back"], f["orientation"]) == (4, 4, 10)
    world.move(0, 2, 0)  # w = -20 mm: section 5
    assert onehot(world.step(action_index((0, 0, 0)))[0]["features"])["front"] == 5
    world.move(0, -4, 0)
    for _ in range(4):  # turn 20 degrees to +w: the wire runs at -20 degrees to u
        obs = world.step(action_index((0, 0, 1)))[0]
    f = onehot(obs["features"])
    assert f["orientation"] == 8  # floor((90 - 20) / 180 * 21)
    assert f["future"] == 3       # the point 5 cm ahead, at -20 degrees: floor(70 / 180 * 9)
    world.move(0, 0, -8)          # now at -20 degrees: the wire at +20 degrees
    f = onehot(world.step(action_index((0, 0, 0)))[0]["features"])
    assert (f["orientation"], f["future"]) == (12, 5)  # floor(110/180*21), floor(110/180*9)
    world.move(0, 30, 0)          # far off the wire: no crossing within the hollow part
    f = onehot(world.step(action_index((0, 0, 0)))[0]["features"])
    assert (f["front"], f["back"]) == (7, 7)


def test_suites_load_and_never_share_training_seeds():
    dist = load_distribution()
    assert dist == {"kind": "sine", "seeds": TRAIN_SEEDS}
    seen = set()
    for suite, (kind, _) in EVAL_SEEDS.items():
        wires = load_wires(suite)
        assert len(wires) == 50 and len({w.seed for w in wires}) == 50
        for wire in wires:
            assert not TRAIN_SEEDS[0] <= wire.seed <= TRAIN_SEEDS[1]
            regenerated = draw(kind, wire.seed, name=wire.name)
            assert regenerated == wire  # the file is what the generator draws
            assert len(wire.amps) == (1 if kind == "sine" else 10)
            seen.add(wire.seed)
    assert len(seen) == 100
    with pytest.raises(ValueError, match="unknown"):
        load_wires("wire-nothing")


@pytest.mark.parametrize("suite", list(EVAL_SEEDS))
def test_expert_completes_every_evaluation_wire(suite):
    world = BuzzTask(BuzzConfig(suite=suite, pixels=False), seed=0)
    results = expert_success(world)
    assert len(results) == 50 and all(results), [i for i, ok in enumerate(results) if not ok]
    blind = 0  # the wires are no straight lines: driving straight on fails on most of them
    for index in range(50):
        world.config.wire, done = index, False
        world.reset()
        while not done:
            _, _, terminated, truncated, info = world.step(FORWARD)
            done = terminated or truncated
        blind += info["success"]
    assert blind < 15, blind


def test_training_draws_a_new_wire_each_episode_and_the_expert_labels_it():
    env = envs.make_env(world="buzzwire", seed=3, pixels=False, reward="end_to_end")
    first, second = env.reset(), env.reset()
    assert int(first["wire_id"]) != int(second["wire_id"])
    rollout = env.rollout(400, policy=lambda td: td.set("action", td["expert_action"]),
                          break_when_any_done=True)
    assert bool(rollout["next", "success"][-1]) and not rollout["next", "hit"].any()


def test_gymnasium_and_torchrl_checkers_pass():
    env = gymnasium.make("mindagger/BuzzWire-v0", image_size=(24, 24), features_obs=True)
    check_env(env.unwrapped, skip_render_check=False)
    obs, info = env.reset(seed=0)
    assert set(obs) == {"pixels", "features"} and "expert_action" in info
    tenv = envs.make_env(world="buzzwire", seed=0, image_size=(24, 24), noop=False)
    check_env_specs(tenv)
    assert tenv.full_action_spec["action"].n == 26
    with pytest.raises(TypeError, match="imagesize"):
        envs.make_env(world="buzzwire", imagesize=(3, 3))
    with pytest.raises(ValueError, match="reward='dense' is unknown"):
        envs.make_env(world="buzzwire", reward="dense")
    with pytest.raises(ValueError, match="features_obs=True"):
        gymnasium.make("mindagger/BuzzWire-v0", pixels=False)


def test_frame_shows_the_wire_and_the_loop():
    obs = task(pixels=True, image_size=(64, 64)).reset()["pixels"]
    r, g, b = (obs[..., i].astype(int) for i in range(3))
    red = (r > 150) & (g < 80) & (b < 80)
    blue, green = (b > 150) & (r < 100), (g > 120) & (r < 80) & (b < 100)
    # The wire runs along u (image up) through the middle column; blue left, green right.
    assert red[:, 28:36].sum() > 40 and not red[:, :20].any() and not red[:, 44:].any()
    assert blue[:, :32].sum() > 5 and green[:, 32:].sum() > 5 and not blue[:, 32:].any()


@pytest.mark.parametrize("suite, size", [("wire-sine-50", (64, 64)), ("wire-multisine-50", (48, 64))])
def test_the_loop_camera_draws_only_the_wire_in_view_and_sees_the_same_pixels(suite, size):
    from envs.buzzwire.world import SEGMENT, BuzzWorld

    culled, full = BuzzWorld(size), BuzzWorld(size, cull=False)
    rng = np.random.default_rng(0)
    drawn = []
    for wire in load_wires(suite)[:3]:
        curve = wire.curve()
        for world in (culled, full):
            world.load(curve.resample(SEGMENT))
        for s in np.linspace(0.0, curve.s[-1], 12):  # along the wire, off it, any heading
            x, y = curve.point(s) + rng.uniform(-0.05, 0.05, 2)
            theta = curve.angle(s) + rng.uniform(-1.0, 1.0)
            for world in (culled, full):
                world.set_pose(x, y, theta)
            assert np.array_equal(culled.render(), full.render())
            drawn.append(int((culled.physics.model.geom_group == 0).sum()))
    assert max(drawn) < 40  # of up to 100 capsules, and the loop
    top = culled.render_top_down(64)  # the top-down picture still shows the whole wire
    assert np.array_equal(top, full.render_top_down(64))
