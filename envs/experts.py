"""The training policy pi_t (seed 000 section 3) and the geodesic shortest-path expert (seed 001).

Both are direction fields over the layout's cells, computed once per layout, plus one steering
rule that turns "go to that cell" into one of the four actions from the agent's pose:

* pi_t: on a demonstrated cell, the demonstrated move (towards the next demonstrated cell);
  elsewhere, the first move of the shortest safe path to the nearest demonstrated cell.
* geodesic: the first move of the shortest safe path to the goal.

Steering: aim at the centre of the target cell; turn when the heading error exceeds
``turn_threshold`` radians, otherwise drive forward.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from envs.layout import WALL, Cell, Layout, descend, distance_field

FORWARD, REVERSE, TURN_LEFT, TURN_RIGHT = range(4)
ACTION_NAMES = ("forward", "reverse", "turn_left", "turn_right")
TURN_THRESHOLD = math.radians(15.0)


def cell_centre(cell: Cell, n_rows: int, cell_size: float) -> np.ndarray:
    """World (x, y) of a cell's centre."""
    r, c = cell
    return np.array([(c + 0.5) * cell_size, (n_rows - r - 0.5) * cell_size])


def cell_of(position, n_rows: int, n_cols: int, cell_size: float) -> Cell:
    """The cell containing world (x, y), clamped to the grid."""
    c = min(max(int(position[0] // cell_size), 0), n_cols - 1)
    r = min(max(n_rows - 1 - int(position[1] // cell_size), 0), n_rows - 1)
    return r, c


def steer(position, heading: float, target_xy, turn_threshold: float = TURN_THRESHOLD) -> int:
    """The action that brings the agent at ``position``/``heading`` towards ``target_xy``."""
    dx, dy = target_xy[0] - position[0], target_xy[1] - position[1]
    if dx * dx + dy * dy < 1e-8:
        return FORWARD
    error = math.remainder(math.atan2(dy, dx) - heading, math.tau)
    if error > turn_threshold:
        return TURN_LEFT
    if error < -turn_threshold:
        return TURN_RIGHT
    return FORWARD


@dataclass(frozen=True)
class Fields:
    """Per-layout direction fields and distances (all (rows, cols[, 2]) arrays)."""

    demo_target: np.ndarray
    geodesic_target: np.ndarray
    geodesic_cells: np.ndarray


def compute_fields(layout: Layout) -> Fields:
    """Compute pi_t's and the geodesic expert's direction fields for ``layout``."""
    walk = layout.walkable()
    demo = layout.demo
    # pi_t: the shortest safe path to the nearest demonstrated cell, then along the demonstration.
    demo_target = descend(distance_field(walk, list(demo)))
    for k, cell in enumerate(demo):  # a cell visited twice takes its later (further) move
        demo_target[cell] = demo[min(k + 1, len(demo) - 1)]
    goal_dist = distance_field(walk, [layout.goal])
    geodesic_target = descend(goal_dist)
    # Distances over every non-wall cell, so a hazard cell (the agent just died) has one too.
    through_hazards = distance_field(layout.grid != WALL, [layout.goal])
    geodesic_cells = np.where(goal_dist >= 0, goal_dist, through_hazards).astype(np.float64)
    return Fields(demo_target, geodesic_target, geodesic_cells)


class CellPolicy:
    """A stand-alone expert: ``policy(position, heading) -> action`` on one layout.

    ``kind`` is ``"demo"`` (pi_t, following the layout's demonstration) or ``"geodesic"``.
    """

    def __init__(self, layout: Layout, kind: str = "demo", cell_size: float = 1.0,
                 fields: Fields | None = None, turn_threshold: float = TURN_THRESHOLD):
        if kind not in ("demo", "geodesic"):
            raise ValueError(f"expert kind {kind!r} is unknown; use 'demo' or 'geodesic'")
        self.layout, self.kind, self.cell_size = layout, kind, cell_size
        self.fields = fields or compute_fields(layout)
        self.turn_threshold = turn_threshold
        self._targets = self.fields.demo_target if kind == "demo" else self.fields.geodesic_target
        rows = layout.shape[0]
        self._target_xy = np.stack([(self._targets[..., 1] + 0.5) * cell_size,
                                    (rows - self._targets[..., 0] - 0.5) * cell_size], axis=-1)

    def target_cell(self, position) -> Cell:
        rows, cols = self.layout.shape
        return tuple(int(v) for v in self._targets[cell_of(position, rows, cols, self.cell_size)])

    def __call__(self, position, heading: float) -> int:
        rows, cols = self.layout.shape
        target = self._target_xy[cell_of(position, rows, cols, self.cell_size)]
        return steer(position, float(heading), target, self.turn_threshold)


def geodesic_distance(fields: Fields, layout: Layout, position, cell_size: float) -> float:
    """Metres to the goal along the safe grid path: to the next cell's centre, then cell hops."""
    rows, cols = layout.shape
    cell = cell_of(position, rows, cols, cell_size)
    nxt = tuple(fields.geodesic_target[cell])
    if fields.geodesic_cells[nxt] < 0:  # walled-off pocket: straight-line distance instead
        return float(np.linalg.norm(cell_centre(layout.goal, rows, cell_size) - position))
    x, y = cell_centre(nxt, rows, cell_size)
    hop = math.hypot(x - float(position[0]), y - float(position[1]))
    return float(hop + cell_size * fields.geodesic_cells[nxt])
