"""The world's physics, rendering, rewards and terminations, and the experts' success."""

import numpy as np
import pytest

from envs.core import NavConfig, NavTask, expert_success
from envs.actions import FORWARD, TURN_LEFT
from envs.suites import load_suite
from envs.world import Capacity
from envs.maze import Maze

CORRIDOR = "*******\n*S...G*\n*.....*\n*******"
HAZARD = "*******\n*S.L.G*\n*.....*\n*******"


def task(layout, **options):
    options.setdefault("image_size", (32, 40))
    return NavTask(NavConfig(layouts=(layout,), **options), seed=0)


@pytest.mark.parametrize("suite", ["course-train", "course-test", "labmaze-static"])
def test_every_suite_layout_compiles_and_renders(suite):
    for layout in load_suite(suite):
        maze = Maze(Capacity.for_layouts([layout]), image_size=(16, 16))
        maze.load(layout)
        maze.place_agent((1.5, 1.5), 0.0)
        rgb, depth = maze.render(depth=True)
        assert rgb.shape == (16, 16, 3) and rgb.std() > 0 and np.isfinite(depth).all()


def test_depth_straight_ahead_of_a_wall():
    # Spawn centre x = 1.5 m facing +x; the wall behind the goal cell starts at x = 6 m.
    world = task(CORRIDOR, image_size=(33, 41))
    obs = world.reset()
    centre = obs["depth"][16, 20]
    assert abs(centre - 4.5) / 4.5 < 0.05, centre


def test_goal_block_is_visible_and_red_when_facing_it():
    obs = task(CORRIDOR, image_size=(60, 80)).reset()
    r, g, b = (obs["pixels"][..., i].astype(int) for i in range(3))
    red = (r > 150) & (g < 80) & (b < 80)
    assert red[:, 30:50].sum() > 20, red.sum()
    assert not red[:, :10].any()  # nothing else is red


def drive_forward(layout, steps=40):
    """Drive straight on until the episode terminates; return the last (reward, info)."""
    world = task(layout)
    world.reset()
    for _ in range(steps):
        _, reward, terminated, _, info = world.step(FORWARD)
        if terminated:
            return reward, info
    raise AssertionError("the episode did not terminate")


def test_goal_ends_episode_with_success_and_reward():
    reward, info = drive_forward(CORRIDOR)
    assert info["success"] and not info["death"] and reward >= 10.0


def test_hazard_terminates_with_the_death_flag():
    reward, info = drive_forward(HAZARD)
    assert info["death"] and not info["success"] and reward == -10.0


def test_time_limit_truncates():
    world = task(CORRIDOR, time_limit=1.0)
    world.reset()
    flags = [world.step(TURN_LEFT)[2:4] for _ in range(10)]
    assert flags[-1] == (False, True) and all(f == (False, False) for f in flags[:-1])


def test_walls_are_real_contacts():
    world = task("*****\n*S.G*\n*...*\n*****", collision_ends_episode=True)
    world.reset()
    for _ in range(5):  # face the wall above (+y, 1.5 rad), then drive into it
        world.step(TURN_LEFT)
    ys = []
    for _ in range(15):
        obs, _, terminated, _, info = world.step(FORWARD)
        ys.append(obs["position"][1])
        if terminated:
            break
    assert info["collision"] and terminated and not info["success"]
    assert max(ys) < 3.0 - 0.15  # wall face at y = 3 m, agent radius 0.2 m (soft contact)


def test_apples_reward_once():
    world = task("*******\n*Saa.G*\n*.....*\n*******")
    world.reset()
    total, terminated = 0.0, False
    while not terminated:
        _, reward, terminated, _, _ = world.step(FORWARD)
        total += reward
    assert total == pytest.approx(12.0)  # two apples, then the goal


def test_floor_kinds_change_dynamics():
    def distance(glyph):
        world = task(f"**********\n*S{glyph * 5}.G*\n*........*\n**********", depth=False)
        start = world.reset()["position"][0]
        for _ in range(8):
            obs = world.step(FORWARD)[0]
        return obs["position"][0] - start
    normal, mud = distance("."), distance("m")
    assert mud < 0.9 * normal


def test_random_textures_change_between_episodes():
    world = task(CORRIDOR, textures="random", depth=False)
    frames = {world.reset()["pixels"].tobytes() for _ in range(4)}
    assert len(frames) > 1
    static = task(CORRIDOR, depth=False)
    assert len({static.reset()["pixels"].tobytes() for _ in range(3)}) == 1


def test_crop_keeps_the_bottom_half():
    full = task(CORRIDOR, image_size=(40, 40)).reset()
    crop = task(CORRIDOR, image_size=(40, 40), crop_bottom=True).reset()
    assert crop["pixels"].shape == (20, 40, 3) and crop["depth"].shape == (20, 40)
    assert np.array_equal(crop["pixels"], full["pixels"][20:])


def success_rate(suite, textures, layouts, expert="demo"):
    world = NavTask(NavConfig(suite=suite, textures=textures, depth=False, image_size=(16, 16),
                              expert=expert), seed=1)
    return expert_success(world, layouts)


@pytest.mark.parametrize("suite, layouts", [("course-train", range(0, 20, 4)),
                                            ("course-train-200", range(7, 200, 40)),
                                            ("course-test", range(0, 10, 2))])
@pytest.mark.parametrize("textures", ["static", "random"])
def test_training_policy_solves_a_sample_of_each_suite(suite, layouts, textures):
    assert success_rate(suite, textures, list(layouts)) >= 0.95


def test_geodesic_expert_solves_courses():
    assert success_rate("course-test", "static", [1, 3, 5], expert="geodesic") == 1.0


def test_show_writes_the_pictures(tmp_path):
    from envs import show

    show.main(["course-test/0", "--out", str(tmp_path)])
    names = sorted(p.name for p in tmp_path.iterdir())
    assert names == ["course-test-000-frames.png", "course-test-000-map.png",
                     "course-test-000-world.png"]
    with pytest.raises(ValueError, match="SUITE/INDEX"):
        show.resolve("nonsense")


def test_spawn_anywhere_starts_a_share_of_resets_off_the_demonstration():
    """spawn_anywhere=1 spawns on safe cells (never a hazard, wall or the goal) with headings
    that vary; 0 keeps the layout's spawn facing along the demonstration; outside [0, 1] is
    refused naming the option."""
    from envs.experts import cell_of

    layout = "*******\n*S.L..*\n*..=.G*\n*.....*\n*******"
    grid = np.array([list(r) for r in layout.split("\n")])
    fixed, anywhere = task(layout, depth=False), task(layout, depth=False, spawn_anywhere=1.0)
    starts = set()
    for world in (fixed, anywhere):
        for _ in range(12):
            obs = world.reset()
            cell = cell_of(obs["position"][:2], *grid.shape, 1.0)
            starts.add((world is anywhere, cell, round(float(obs["heading"][0]), 3)))
            assert grid[cell] in ".S"  # a safe cell, not the goal, a bridge or a hazard
    assert {(c, h) for a, c, h in starts if not a} == {((1, 1), 0.0)}
    assert len({c for a, c, h in starts if a}) > 3 and len({h for a, c, h in starts if a}) > 3
    with pytest.raises(ValueError, match="spawn_anywhere=1.5"):
        NavConfig(layouts=(layout,), spawn_anywhere=1.5)
    for spawns_randomly in ({"random_spawn": True}, {"world": "labmaze"}):
        with pytest.raises(ValueError, match="no effect with random_spawn on"):
            NavConfig(layouts=(layout,), spawn_anywhere=0.5, **spawns_randomly)
    assert NavConfig(layouts=(layout,), world="labmaze", random_spawn=False,
                     spawn_anywhere=0.5).spawn_anywhere == 0.5


def _frames(tasks, steps=4):
    frames = []
    for k, task in enumerate(tasks):
        obs = task.reset(layout=k)
        for step in range(steps):
            frames.append((obs["pixels"].copy(), obs["depth"].copy()))
            obs = task.step((step + k) % 4)[0]
    return frames


def test_a_threads_worlds_share_one_gl_context_and_render_what_their_own_would(monkeypatch):
    import gc

    from envs import render

    def worlds():
        return [NavTask(NavConfig(image_size=(24, 32), textures=t, suite=s), seed=i)
                for i, (t, s) in enumerate([("static", "course-train"), ("random", "course-test")])]

    shared = worlds()
    mine = _frames(shared) + _frames(shared[::-1])  # interleaved: each binds its own buffers
    gl_contexts = {id(t.maze.physics.contexts.gl) for t in shared}
    mujoco_contexts = {id(t.maze.physics.contexts.mujoco) for t in shared}
    assert len(gl_contexts) == 1 and len(mujoco_contexts) == 2
    with monkeypatch.context() as m:  # dm_control's own: a GL context per physics
        m.setattr(render, "physics_contexts", lambda physics: physics.contexts)
        own = worlds()
        theirs = _frames(own) + _frames(own[::-1])
        assert len({id(t.maze.physics.contexts.gl) for t in own}) == 2
    assert all(np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])
               for a, b in zip(mine, theirs))
    # a world freed (its MuJoCo context with it) leaves the shared GL context to the others
    last = shared.pop()
    del last
    gc.collect()
    again = _frames([shared[0]])
    assert all(np.array_equal(a[0], b[0]) for a, b in zip(again, mine[:len(again)]))


def test_worlds_of_one_process_compile_once_and_each_moves_its_own_model():
    from envs import world

    layouts = load_suite("course-test")
    world._compiled.cache_clear()
    first, second = (Maze(Capacity.for_layouts(layouts), "static", (16, 32)) for _ in range(2))
    assert world._compiled.cache_info().misses == 1 and world._compiled.cache_info().hits == 1
    assert first.physics.model.ptr is not second.physics.model.ptr
    first.load(layouts[0])
    second.load(layouts[1])
    assert not np.array_equal(first.physics.model.body_pos, second.physics.model.body_pos)
    again = Maze(Capacity.for_layouts(layouts), "static", (16, 32))
    again.load(layouts[0])
    assert np.array_equal(again.physics.model.body_pos, first.physics.model.body_pos)


def test_an_unseen_episode_renders_nothing_and_drives_as_a_seen_one(monkeypatch):
    from envs import render

    def episode(task):
        task.config.layout = 3
        obs, done, steps = task.reset(), False, []
        while not done:
            obs, _, terminated, truncated, info = task.step(int(obs["expert_action"]))
            steps.append((tuple(obs["position"]), int(obs["expert_action"])))
            done = terminated or truncated
        return steps, info["success"], set(obs)

    seen = episode(NavTask(NavConfig(image_size=(16, 32)), seed=5))
    task = NavTask(NavConfig(image_size=(16, 32)), seed=5)
    drawn = []
    monkeypatch.setattr(render.Camera, "render", lambda self, depth=False: drawn.append(1))
    with task.unseen():
        unseen = episode(task)
    assert not drawn and unseen[0] == seen[0] and unseen[1] == seen[1]
    assert seen[2] - unseen[2] == {"pixels", "depth"}
    monkeypatch.undo()
    assert "pixels" in task.reset()  # the view is back after the block
