"""Seed 001's target world: suites, the target view, the expert, success and collision modes."""

import numpy as np
import pytest

from envs.core import NavConfig
from envs.layout import WALL
from envs.target_task import make_task
from envs.targets import (KIND_NAMES, TARGET_SUITES, format_target_suite, load_target_suite,
                          pair_layouts, parse_target_suite)

SMALL = {"image_size": (24, 32), "depth": False}


def task_for(suite="target-train", seed=0, **options):
    return make_task(NavConfig(world="target", suite=suite, **{**SMALL, **options}), seed=seed)


def test_suites_hold_distinct_objects_and_keep_held_out_targets_and_scenes_apart():
    train, heldout, scenes = (load_target_suite(name) for name in TARGET_SUITES)
    assert len(train) == len(heldout) and len(pair_layouts(train)) >= 16
    for a, b in zip(train, heldout):
        assert a.rows == b.rows and a.spots == b.spots  # the same scenes
        assert not set(a.targets) & set(b.targets)  # never a trained target
        assert len({s.kind for s in a.spots}) == len(a.spots)
        for spot in a.spots:
            assert a.layout.grid[spot.wall] == WALL and a.layout.walkable()[spot.approach]
    trained_grids = {scene.rows for scene in train}
    assert not any(scene.rows in trained_grids for scene in scenes)
    again = parse_target_suite(format_target_suite(list(train)))
    assert [(s.rows, s.spots, s.targets) for s in again] == \
        [(s.rows, s.spots, s.targets) for s in train]


@pytest.mark.parametrize("line, problem", [
    ("objects: purple-cone@0,1>1,1", "kind 'purple-cone' is unknown"),
    ("objects: red-sphere@1,1>1,2", "not mounted on a wall cell"),
    ("objects: red-sphere@0,1>1,1 red-sphere@0,2>1,2", "a kind appears twice"),
])
def test_a_bad_scene_is_refused_with_its_name_and_problem(line, problem):
    text = f"=== bad/0\n{line}\ntargets: red-sphere\n*****\n*S..*\n*...*\n*****\n"
    with pytest.raises(ValueError, match=rf"scene 'bad/0'.*{problem}"):
        parse_target_suite(text)
    with pytest.raises(ValueError, match="not among its objects"):
        parse_target_suite("=== bad/1\nobjects: red-sphere@0,1>1,1\ntargets: blue-box\n"
                           "*****\n*S..*\n*****\n")


def test_target_view_is_the_render_at_the_approach_pose_facing_the_object():
    task = task_for()
    for index in (0, 3):
        task.config.layout = index
        obs = task.reset()
        spot, rows = task.spot, task.layout.shape[0]
        position, heading = spot.view_pose(rows)
        assert task.layout.goal == spot.approach  # the pair's goal is the approach cell
        r, c = spot.approach
        assert c <= position[0] < c + 1 and rows - r - 1 <= position[1] < rows - r
        task.maze.place_agent(position, heading)
        assert np.array_equal(task._view()[0], obs["target"])
        task.maze.place_targets([])  # without the objects the same pose looks different
        assert not np.array_equal(task._view()[0], obs["target"])
        assert obs["target_kind"] == spot.kind and KIND_NAMES[spot.kind] in task.layout.name


@pytest.mark.parametrize("suite", TARGET_SUITES)
def test_the_geodesic_expert_reaches_every_target_of_every_suite_without_a_collision(suite):
    task = task_for(suite, expert="geodesic", collision_ends_episode=True)
    assert task.max_steps == 500  # seed 001: success within 500 steps
    with task.unseen():  # the expert steers from the pose: nothing to render
        _expert_reaches_every_target(task)


def _expert_reaches_every_target(task):
    for k in range(2):  # two random starts per (scene, target) pair
        for index in range(len(task.layouts)):
            task.config.layout = index
            obs, done, info = task.reset(), False, {}
            assert obs["geodesic_distance"][0] >= 2  # the start is away from the target
            while not done:
                obs, _, terminated, truncated, info = task.step(int(obs["expert_action"]))
                done = terminated or truncated
            assert not info["collision"], f"{task.layout.name}: the expert touched a wall"
            assert info["success"], f"{task.layout.name}: the expert did not reach its target"
            assert info["steps"] < 300


def drive_into_a_wall(task, max_steps=80):
    """Forward until the first wall contact; the info of that step and the steps after."""
    obs = task.reset()
    for _ in range(max_steps):
        obs, _, terminated, truncated, info = task.step(0)
        if info["collision"]:
            return info, terminated
        assert not terminated
    raise AssertionError("no collision while driving forward")


@pytest.mark.parametrize("mode", ["end", "ignore"])
def test_collision_modes_end_or_continue_the_episode(mode):
    task = task_for(seed=3, collision_ends_episode=mode == "end")
    task.config.layout = 1
    info, terminated = drive_into_a_wall(task)
    assert not info["success"]
    assert terminated == (mode == "end")
    if mode == "ignore":  # the episode goes on after the contact
        _, _, terminated, truncated, _ = task.step(2)
        assert not (terminated or truncated)


@pytest.mark.parametrize("mode", ["end", "ignore"])
def test_arriving_while_touching_a_wall_fails_only_when_contacts_end_the_episode(mode,
                                                                                 monkeypatch):
    task = task_for(collision_ends_episode=mode == "end")
    task.config.layout = 0
    task.reset()
    monkeypatch.setattr(task, "_succeeded", lambda position, glyph: True)  # at the target
    monkeypatch.setattr(task.maze, "touching_wall", lambda: True)  # ...and touching a wall
    _, reward, terminated, _, info = task.step(1)
    assert info["collision"] and terminated
    assert info["success"] == (mode == "ignore") and (reward > 0) == (mode == "ignore")


def test_spawn_anywhere_is_refused_where_every_start_is_random_already():
    with pytest.raises(ValueError, match="target world starts every episode on a random cell"):
        NavConfig(world="target", suite="target-train", spawn_anywhere=0.5)


def test_success_is_within_target_radius_of_the_object():
    task = task_for()
    task.config.layout = 0
    task.reset()
    spot, rows = task.spot, task.layout.shape[0]
    near = spot.object_position(rows)[:2]
    assert task._succeeded(near - 0.5 * np.array([np.cos(spot.heading), np.sin(spot.heading)]), ".")
    assert not task._succeeded(near - 1.2 * np.array([np.cos(spot.heading), np.sin(spot.heading)]),
                               "G")


def test_gymnasium_target_env_shows_the_target_and_keeps_its_kind_private():
    import gymnasium

    import envs  # noqa: F401  (registers the ids)
    from envs.gym_env import TARGET_PRIVILEGED

    env = gymnasium.make("mindagger/TargetNav-v0", **SMALL)
    obs, info = env.reset(seed=0)
    assert set(obs) == {"pixels", "velocity", "target", "scene_id"}
    obs, _, _, _, info = env.step(int(info["geodesic_action"]))
    assert set(TARGET_PRIVILEGED) <= set(info) and "target_kind" not in obs
    assert obs["target"].shape == obs["pixels"].shape
