"""Seed 001's target-driven task: episodes toward one target object of a scene
(:mod:`envs.targets`), the target shown as an image; :func:`make_task` picks it or the maze task
(:class:`envs.core.NavTask`) by a config's world."""

from __future__ import annotations

import math

import numpy as np

from envs.core import NavTask
from envs.experts import cell_centre
from envs.layout import FLOOR, SPAWN, distance_field
from envs.targets import TargetScene, TargetSpot, load_target_suite, pairs
from envs.world import CELL


def make_task(config, seed: int | None = None) -> NavTask:
    """The task of a :class:`envs.core.NavConfig`: :class:`TargetTask` for ``world='target'``,
    else :class:`envs.core.NavTask`."""
    return (TargetTask if config.world == "target" else NavTask)(config, seed=seed)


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
        view = self._view()[0]  # None inside unseen()
        self.target_view = None if view is None else view.copy()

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
        if self.target_view is not None:
            obs["target"] = self.target_view.copy()
        obs.update(scene_id=np.int64(self.pairs[self.layout_id][0]),
                   target_kind=np.int64(self.spot.kind))
        return obs

    @property
    def observation_shapes(self) -> dict:
        shapes = dict(super().observation_shapes)
        shapes["target"] = shapes["pixels"]
        return shapes
