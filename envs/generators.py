"""Seeded layout generators and the script that freezes the shipped suites.

* :func:`course` -- seed 000's Minecraft-like courses: rooms in a row, each separating wall with
  a single doorway at a random offset, optional lava/water strips crossed by a bridge, patches of
  ice or mud, the spawn at the start and the red goal block at the end.
* :func:`labmaze_layout` -- DeepMind-Lab-like rooms and corridors from the ``labmaze`` package,
  with one goal and optional apples.

``python -m envs.generators`` rewrites ``envs/suites/*.txt`` from the fixed seeds below
(``python -m envs.generators targets``: only seed 001's target suites, :mod:`envs.targets`); the
suite files are the source of truth (tests load them, never regenerate them).
"""

from __future__ import annotations

import argparse
import functools

import labmaze
import numpy as np

from envs.layout import (APPLE, BRIDGE, FLOOR, GOAL, ICE, LAVA, MOVES, MUD, SPAWN, WALL, WATER,
                         Layout, distance_field, parse_layout)
from envs.suites import SUITE_DIR, format_suite
from envs.targets import TargetScene, TargetSpot, format_target_suite, parse_target_suite
from envs.world import TARGET_KINDS


def course(seed: int, rooms: tuple[int, int] = (3, 4), room_length: tuple[int, int] = (3, 5),
           height: tuple[int, int] = (5, 7), hazard_prob: float = 0.5,
           patch_prob: float = 0.35, name: str = "") -> Layout:
    """A course of rooms in a row (ranges are inclusive, drawn with ``seed``)."""
    rng = np.random.default_rng(seed)
    n_rooms = int(rng.integers(rooms[0], rooms[1] + 1))
    h = int(rng.integers(height[0], height[1] + 1))
    lengths = [int(rng.integers(room_length[0], room_length[1] + 1)) for _ in range(n_rooms)]
    width = 2 + sum(lengths) + n_rooms - 1
    grid = np.full((h + 2, width), WALL)
    col = 1
    for i, length in enumerate(lengths):
        grid[1:h + 1, col:col + length] = FLOOR
        room = (col, col + length)
        if i and length >= 3 and rng.random() < hazard_prob:
            _add_strip(grid, rng, room, h)
        elif rng.random() < patch_prob:
            _add_patch(grid, rng, room, h)
        col += length
        if i < n_rooms - 1:  # separating wall with one doorway
            grid[1 + int(rng.integers(h)), col] = FLOOR
            col += 1
    grid[1 + int(rng.integers(h)), 1] = SPAWN
    grid[1 + int(rng.integers(h)), width - 2] = GOAL
    return parse_layout(["".join(r) for r in grid], name=name or f"course-{seed}")


def _add_strip(grid, rng, room, h) -> None:
    """A lava or water strip across the room, one or two cells thick, with one bridge."""
    start, stop = room
    thickness = 2 if stop - start >= 5 and rng.random() < 0.5 else 1
    first = int(rng.integers(start + 1, stop - thickness))  # keep a free column on each side
    hazard = LAVA if rng.random() < 0.5 else WATER
    grid[1:h + 1, first:first + thickness] = hazard
    grid[1 + int(rng.integers(h)), first:first + thickness] = BRIDGE


def _add_patch(grid, rng, room, h) -> None:
    """A rectangle of ice or mud inside the room."""
    start, stop = room
    kind = ICE if rng.random() < 0.5 else MUD
    r0, c0 = 1 + int(rng.integers(h - 1)), int(rng.integers(start, stop))
    r1, c1 = min(h, r0 + int(rng.integers(1, 4))), min(stop, c0 + int(rng.integers(1, 3)))
    grid[r0:r1 + 1, c0:c1] = kind


def labmaze_layout(seed: int, height: int = 11, width: int = 11, max_rooms: int = 3,
                   apples: int = 6, name: str = "") -> Layout:
    """Rooms and corridors from ``labmaze.RandomMaze`` with one goal and ``apples`` apples."""
    maze = labmaze.RandomMaze(height=height, width=width, max_rooms=max_rooms, room_min_size=3,
                              room_max_size=5, spawns_per_room=1, objects_per_room=1,
                              random_seed=seed)
    text = str(maze.entity_layer).strip("\n").replace(" ", FLOOR).replace("P", SPAWN)
    grid = np.array([list(row) for row in text.split("\n")])
    rng = np.random.default_rng(seed)
    objects = list(zip(*np.nonzero(grid == "G")))
    for cell in objects:
        grid[cell] = FLOOR
    goal = objects[int(rng.integers(len(objects)))] if objects else _free(grid, rng, 1)[0]
    grid[goal] = GOAL
    for cell in _free(grid, rng, apples):
        grid[cell] = APPLE
    return parse_layout(["".join(r) for r in grid], name=name or f"labmaze-{seed}")


def _free(grid, rng, count):
    cells = list(zip(*np.nonzero(grid == FLOOR)))
    picks = rng.choice(len(cells), size=min(count, len(cells)), replace=False)
    return [cells[i] for i in picks]


#: The fixed seeds of the shipped suites (train and test never share a seed).
SUITE_SEEDS = {
    "course-train": [(course, 1000 + i) for i in range(20)],
    "course-train-200": [(course, 20000 + i) for i in range(200)],
    "course-test": [(course, 5000 + i) for i in range(10)],
    "course-test-100": [(course, 50_000 + i) for i in range(100)],
    "labmaze-static": [(labmaze_layout, 1)],
    "labmaze-test-20": [(functools.partial(labmaze_layout, height=15 + 2 * (i % 3),
                                           width=15 + 2 * (i % 3), max_rooms=4), 60_000 + i)
                        for i in range(20)],
}


def freeze(names=tuple(SUITE_SEEDS)) -> None:
    """Write the suite files of ``names`` from :data:`SUITE_SEEDS`."""
    for suite in names:
        layouts = [make(seed, name=f"{suite}/{i:03d}") for i, (make, seed) in
                   enumerate(SUITE_SEEDS[suite])]
        header = (f"suite {suite}: {len(layouts)} layouts, frozen by `python -m envs.generators`.\n"
                  "Format: see envs/suites.py; glyphs: see envs/layout.py.")
        (SUITE_DIR / f"{suite}.txt").write_text(format_suite(layouts, header))
        print(f"wrote {suite}: {len(layouts)} layouts")


# -- seed 001's target scenes ------------------------------------------------------------------------------
def target_scene(seed: int, size: int = 11, objects: int = 4, name: str = "") -> TargetScene:
    """A labmaze scene with ``objects`` objects of distinct kinds on wall faces, spread apart
    (farthest approach cells first); every object is a target (suites pick)."""
    base = labmaze_layout(seed, height=size, width=size, max_rooms=3, apples=0,
                          name=name or f"target-{seed}")
    rng = np.random.default_rng(seed)
    grid = base.grid
    walk = base.walkable()
    candidates = [((r + dr, c + dc), (r, c)) for r, c in base.cells(FLOOR + SPAWN + GOAL)
                  for dr, dc in MOVES if grid[r + dr, c + dc] == WALL]
    chosen = [candidates[int(rng.integers(len(candidates)))]]
    while len(chosen) < objects:
        dist = distance_field(walk, [approach for _, approach in chosen])
        best = max(dist[a] for _, a in candidates if all(a != b for _, b in chosen))
        far = [cand for cand in candidates if dist[cand[1]] == best]
        chosen.append(far[int(rng.integers(len(far)))])
    kinds = rng.choice(len(TARGET_KINDS), size=objects, replace=False)
    spots = tuple(TargetSpot(int(k), wall, approach) for k, (wall, approach) in zip(kinds, chosen))
    rows = tuple(row.replace(GOAL, FLOOR) for row in base.rows)
    text = format_target_suite([TargetScene(base, spots, tuple(range(objects)), rows)])
    return parse_target_suite(text)[0]


def with_targets(scene: TargetScene, targets) -> TargetScene:
    """The same scene with other targets (its layout's goal moved to the first of them)."""
    targets = tuple(targets)
    return TargetScene(scene.goal_layout(targets[0], scene.name), scene.spots, targets,
                       scene.rows)


def freeze_target_suites(train_scenes: int = 8, heldout_scenes: int = 4, objects: int = 4) -> dict:
    """The shipped target suites: ``target-train`` (the first half of each scene's objects
    as targets), ``target-heldout-targets`` (the same scenes, the other half) and
    ``target-heldout-scenes`` (other seeds, every object a target)."""
    train = [target_scene(70_000 + i, objects=objects, name=f"target-scene/{i:03d}")
             for i in range(train_scenes)]
    half = objects // 2
    return {
        "target-train": [with_targets(s, range(half)) for s in train],
        "target-heldout-targets": [with_targets(s, range(half, objects)) for s in train],
        "target-heldout-scenes": [target_scene(80_000 + i, objects=objects,
                                               name=f"target-heldout-scene/{i:03d}")
                                  for i in range(heldout_scenes)],
    }



def freeze_targets() -> None:
    """Write seed 001's target suites (:func:`freeze_target_suites`)."""

    for suite, scenes in freeze_target_suites().items():
        header = (f"suite {suite}: {len(scenes)} scenes, frozen by `python -m envs.generators "
                  "targets`.\nFormat: see envs/targets.py; glyphs: see envs/layout.py.")
        (SUITE_DIR / f"{suite}.txt").write_text(format_target_suite(scenes, header))
        print(f"wrote {suite}: {len(scenes)} scenes")


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("suites", nargs="*", default=[*SUITE_SEEDS, "targets"],
                        help="suites to rewrite (default: all; 'targets': the three target "
                             "suites)")
    names = parser.parse_args(argv).suites
    freeze([name for name in names if name != "targets"])
    if "targets" in names:
        freeze_targets()


if __name__ == "__main__":
    main()
