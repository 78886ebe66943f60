"""Seed 001's target-driven world: labmaze scenes holding K visually distinct target objects.

A **scene** is a labmaze layout with target objects (:data:`envs.world.TARGET_KINDS`: colour
and shape) mounted on wall faces at eye height. Each object has an **approach cell**, the floor
cell in front of it. An episode draws one (scene, target) pair of the suite and a random start
from which the target is reachable; the observation adds ``target``, the egocentric view from
the approach cell facing the object (what seed 001 shows its siamese network). Success is
coming within ``target_radius`` metres of the object; ``collision_ends_episode`` chooses seed
001's collision-avoiding (True) or collision-indifferent (False) training.

Every (scene, target) pair is a layout of its own whose goal ``G`` is the target's approach
cell, so the geodesic expert, the distance fields and the evaluation of the mazes serve the
targets unchanged.

Suite files (``envs/suites/target-*.txt``) are the suite format of :mod:`envs.suites` with two
more lines per scene and no ``G`` in the rows::

    === target-train/000
    objects: red-sphere@1,4>2,4 blue-box@5,0>5,1
    targets: red-sphere
    *******
    ...

``objects`` lists ``kind@wall_row,col>approach_row,col`` for every object in the scene;
``targets`` the kinds that are this suite's targets (the others stay visible as distractors).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from envs.core import NavTask
from envs.experts import cell_centre
from envs.layout import FLOOR, GOAL, MOVES, SPAWN, WALL, Layout, distance_field, parse_layout
from envs.suites import parse_suite, suite_path
from envs.world import CELL, EYE_HEIGHT, TARGET_KINDS

TARGET_SUITES = ("target-train", "target-heldout-targets", "target-heldout-scenes")
KIND_NAMES = tuple(kind[0] for kind in TARGET_KINDS)
Cell = tuple[int, int]


@dataclass(frozen=True)
class TargetSpot:
    """One target object: its kind, the wall cell it is mounted on, the floor cell before it."""

    kind: int
    wall: Cell
    approach: Cell

    @property
    def heading(self) -> float:
        """The heading that faces the object from the approach cell (radians)."""
        return math.atan2(-(self.wall[0] - self.approach[0]), self.wall[1] - self.approach[1])

    def object_position(self, rows: int) -> np.ndarray:
        """The object's centre: on the wall face, at eye height (metres)."""
        r, c = self.approach
        centre = np.array([(c + 0.5) * CELL, (rows - r - 0.5) * CELL])
        direction = np.array([math.cos(self.heading), math.sin(self.heading)])
        return np.array([*(centre + 0.45 * CELL * direction), EYE_HEIGHT])

    def view_pose(self, rows: int) -> tuple[np.ndarray, float]:
        """Where the ``target`` view is rendered: in the approach cell, 0.4 cells back from
        its centre (0.85 m from the object, so the picture holds some of the wall around it),
        facing the object."""
        r, c = self.approach
        back = np.array([math.cos(self.heading), math.sin(self.heading)]) * 0.4 * CELL
        return np.array([(c + 0.5) * CELL, (rows - r - 0.5) * CELL]) - back, self.heading

    def text(self) -> str:
        return f"{KIND_NAMES[self.kind]}@{self.wall[0]},{self.wall[1]}>" \
               f"{self.approach[0]},{self.approach[1]}"


@dataclass(frozen=True)
class TargetScene:
    """A scene: its layout (no goal), its objects and which of them are this suite's targets."""

    layout: Layout
    """The scene as a layout, its ``G`` on the first target's approach cell."""
    spots: tuple[TargetSpot, ...]
    targets: tuple[int, ...]
    """Indices into ``spots``."""
    rows: tuple[str, ...] = ()
    """The scene's cells as its suite file has them (no goal)."""

    @property
    def name(self) -> str:
        return self.layout.name

    def goal_layout(self, target: int, name: str | None = None) -> Layout:
        """The scene with its goal on the approach cell of ``spots[target]`` (named
        ``<scene>#<kind>`` unless ``name`` is given)."""
        spot = self.spots[target]
        rows = [list(row) for row in self.rows]
        rows[spot.approach[0]][spot.approach[1]] = GOAL
        return parse_layout(["".join(row) for row in rows],
                            name=name or f"{self.name}#{KIND_NAMES[spot.kind]}")


# -- suites ---------------------------------------------------------------------------------
def parse_target_suite(text: str, source: str = "<target suite>") -> list[TargetScene]:
    """Parse a target suite (format: module docstring); errors name the scene and the fix."""
    scenes, block = [], []
    for line in text.splitlines() + ["=== <end>"]:
        if line.startswith("===") and block:
            scenes.append(_parse_scene(block, source))
            block = []
        if line.startswith("===") or block:
            block.append(line)
    if not scenes:
        raise ValueError(f"{source}: no scene ('=== name' line) found")
    return scenes


def _parse_scene(block: list[str], source: str) -> TargetScene:
    name = block[0][3:].strip()
    meta = {line.split(":", 1)[0]: line.split(":", 1)[1].split() for line in block[1:]
            if line.startswith(("objects:", "targets:"))}
    rows = [line for line in block[1:] if line.strip() and not line.startswith(
        ("objects:", "targets:", "#"))]
    where = f"{source}: scene {name!r}"
    if "objects" not in meta or "targets" not in meta:
        raise ValueError(f"{where} needs an 'objects:' and a 'targets:' line")
    spots = tuple(_parse_spot(item, where) for item in meta["objects"])
    kinds = [spot.kind for spot in spots]
    if len(set(kinds)) != len(kinds):
        raise ValueError(f"{where}: a kind appears twice in 'objects'; give each object its own")
    unknown = [k for k in meta["targets"] if k not in KIND_NAMES or KIND_NAMES.index(k) not in kinds]
    if unknown or not meta["targets"]:
        raise ValueError(f"{where}: targets {unknown or '(none)'} are not among its objects "
                         f"{[KIND_NAMES[k] for k in kinds]}")
    targets = tuple(kinds.index(KIND_NAMES.index(k)) for k in meta["targets"])
    first = spots[targets[0]].approach
    with_goal = [row if r != first[0] else row[:first[1]] + GOAL + row[first[1] + 1:]
                 for r, row in enumerate(rows)]
    layout = parse_suite("\n".join([f"=== {name}", *with_goal]), source)[0]
    scene = TargetScene(layout, spots, targets, tuple(rows))
    for index, spot in enumerate(spots):
        _check_spot(scene, spot, where)
        if index in targets:
            scene.goal_layout(index)  # raises if a spawn cannot reach it
    return scene


def _parse_spot(item: str, where: str) -> TargetSpot:
    try:
        kind, cells = item.split("@")
        wall, approach = (tuple(int(v) for v in cell.split(",")) for cell in cells.split(">"))
        assert len(wall) == len(approach) == 2
    except (ValueError, AssertionError):
        raise ValueError(f"{where}: object {item!r} is not kind@row,col>row,col") from None
    if kind not in KIND_NAMES:
        raise ValueError(f"{where}: object kind {kind!r} is unknown; use one of {KIND_NAMES}")
    return TargetSpot(KIND_NAMES.index(kind), wall, approach)


def _check_spot(scene: TargetScene, spot: TargetSpot, where: str) -> None:
    grid, (rows, cols) = scene.layout.grid, scene.layout.shape
    inside = lambda cell: 0 <= cell[0] < rows and 0 <= cell[1] < cols
    if not inside(spot.wall) or grid[spot.wall] != WALL:
        raise ValueError(f"{where}: {spot.text()} is not mounted on a wall cell")
    if not inside(spot.approach) or not scene.layout.walkable()[spot.approach]:
        raise ValueError(f"{where}: {spot.text()} has no floor cell in front of it")
    if abs(spot.wall[0] - spot.approach[0]) + abs(spot.wall[1] - spot.approach[1]) != 1:
        raise ValueError(f"{where}: {spot.text()}: the approach cell must touch the wall cell")


def format_target_suite(scenes: list[TargetScene], header: str = "") -> str:
    lines = [f"# {line}" for line in header.splitlines()]
    for scene in scenes:
        lines += [f"=== {scene.name}", "objects: " + " ".join(s.text() for s in scene.spots),
                  "targets: " + " ".join(KIND_NAMES[scene.spots[t].kind] for t in scene.targets)]
        lines += [*scene.rows, ""]
    return "\n".join(lines)


@functools.lru_cache(maxsize=16)
def load_target_suite(name: str) -> tuple[TargetScene, ...]:
    """A shipped target suite by name (:data:`TARGET_SUITES`) or a suite file path."""
    path = suite_path(name)
    return tuple(parse_target_suite(path.read_text(), str(path)))


def pair_layouts(scenes) -> list[Layout]:
    """One layout per (scene, target) pair, in suite order: the task's layouts."""
    return [scene.goal_layout(t) for scene in scenes for t in scene.targets]


def pairs(scenes) -> list[tuple[int, int]]:
    """(scene index, spot index) of each of :func:`pair_layouts`' layouts."""
    return [(i, t) for i, scene in enumerate(scenes) for t in scene.targets]


# -- generator ------------------------------------------------------------------------------
def target_scene(seed: int, size: int = 11, objects: int = 4, name: str = "") -> TargetScene:
    """A labmaze scene with ``objects`` objects of distinct kinds on wall faces, spread apart
    (farthest approach cells first); every object is a target (suites pick)."""
    from envs.generators import labmaze_layout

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


# -- the task -------------------------------------------------------------------------------
def make_task(config, seed: int | None = None) -> NavTask:
    """The task of a :class:`envs.core.NavConfig`: :class:`TargetTask` for ``family='target'``,
    else :class:`envs.core.NavTask`."""
    return (TargetTask if config.family == "target" else NavTask)(config, seed=seed)


class TargetTask(NavTask):
    """Episodes toward one target object of a scene, shown as an image (``target``)."""

    def __init__(self, config, seed: int | None = None):
        super().__init__(config, seed=seed)
        self.scenes = load_target_suite(config.suite or "target-train")
        self.pairs = pairs(self.scenes)
        self.target_view = None

    @property
    def scene(self) -> TargetScene:
        return self.scenes[self.pairs[self.layout_id][0]]

    @property
    def spot(self) -> TargetSpot:
        scene, index = self.pairs[self.layout_id]
        return self.scenes[scene].spots[index]

    def _loaded(self) -> None:
        rows = self.layout.shape[0]
        self.maze.place_targets([(s.kind, s.object_position(rows), s.heading + math.pi)
                                 for s in self.scene.spots])
        self.maze.place_agent(*self.spot.view_pose(rows))
        self.target_view = self._view()[0].copy()

    def _spawn(self, layout, rng):
        """A random floor cell at least 2 cells (by path) from the approach cell (1 in a scene
        too small for that), from which it is reachable, with a random heading."""
        dist = distance_field(layout.walkable(), [layout.goal])
        reachable = [cell for cell in layout.cells(FLOOR + SPAWN) if dist[cell] >= 1]
        if not reachable:
            raise ValueError(f"{layout.name}: no floor cell reaches the target's approach cell "
                             f"{layout.goal}; give the scene more floor")
        far = [cell for cell in reachable if dist[cell] >= 2]
        cells = far or reachable  # a tiny scene: the start may be the neighbouring cell
        cell = cells[int(rng.integers(len(cells)))]
        return cell_centre(cell, layout.shape[0], CELL), float(rng.uniform(-math.pi, math.pi))

    def _succeeded(self, position, glyph: str) -> bool:
        target = self.spot.object_position(self.layout.shape[0])[:2]
        return float(np.hypot(*(np.asarray(position) - target))) <= self.config.target_radius

    def _observe(self) -> dict:
        obs = super()._observe()
        obs.update(target=self.target_view.copy(), scene_id=np.int64(self.pairs[self.layout_id][0]),
                   target_kind=np.int64(self.spot.kind))
        return obs

    @property
    def observation_shapes(self) -> dict:
        shapes = dict(super().observation_shapes)
        shapes["target"] = shapes["pixels"]
        return shapes
