"""The training policy pi_t (seed 000 section 3) and the geodesic shortest-path expert (seed 001).

Both are direction fields over the layout's cells, computed once per layout, plus one steering
rule that turns "go to that cell" into one of the four actions from the agent's pose:

* pi_t: on a demonstrated cell, the demonstrated move (towards the next demonstrated cell);
  elsewhere, the first move of the shortest safe path to the nearest demonstrated cell.
* geodesic: the first move of the shortest safe path to the goal.

Steering: aim at the centre of the aim cell -- up to ``lookahead`` cells along the field when
the straight line there is safe from anywhere in the current cell (:func:`aim_cells`) -- and
turn when the heading error exceeds ``turn_threshold`` radians, otherwise drive forward.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, fields as dataclass_fields

import numpy as np

from envs.actions import FORWARD, TURN_LEFT, TURN_RIGHT
from envs.layout import WALL, Cell, Layout, descend, distance_field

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
    demo_ahead: np.ndarray | None = None
    geodesic_ahead: np.ndarray | None = None


@functools.lru_cache(maxsize=1024)
def compute_fields(layout: Layout, lookahead: int = 3, clearance: float = 0.25) -> Fields:
    """pi_t's and the geodesic expert's direction fields for ``layout``, computed once per
    process (a layout is frozen: every env, evaluation and expert of a process shares them;
    the arrays are read-only so that no user of one can change another's).

    ``*_ahead`` are the aim cells with ``lookahead`` (see :func:`aim_cells`).
    """
    fields = _compute_fields(layout, lookahead, clearance)
    for f in dataclass_fields(fields):
        value = getattr(fields, f.name)
        if value is not None:
            value.flags.writeable = False
    return fields


def _compute_fields(layout: Layout, lookahead: int, clearance: float) -> Fields:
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
    return Fields(demo_target, geodesic_target, geodesic_cells,
                  aim_cells(layout, demo_target, lookahead, clearance),
                  aim_cells(layout, geodesic_target, lookahead, clearance))


def aim_cells(layout: Layout, targets: np.ndarray, lookahead: int, clearance: float,
              cell_size: float = 1.0) -> np.ndarray:
    """Per cell, the farthest of the next ``lookahead`` cells along ``targets`` that every
    point of the cell (its centre and corners, inset by ``clearance``) reaches in a straight
    line keeping ``clearance`` from walls and hazards. Computed once per layout."""
    if lookahead < 1:
        raise ValueError(f"lookahead={lookahead} must be at least 1 (cells)")
    walk, rows = layout.walkable(), layout.shape[0]
    aims = targets.copy()
    inset = 0.5 * cell_size - clearance
    for r, c in zip(*np.nonzero(walk)):
        centre = cell_centre((r, c), rows, cell_size)
        starts = [centre] + [centre + (dx * inset, dy * inset) for dx in (-1, 1) for dy in (-1, 1)]
        best = tuple(int(v) for v in targets[r, c])
        for _ in range(lookahead - 1):
            nxt = tuple(int(v) for v in targets[best])
            end = cell_centre(nxt, rows, cell_size)
            if nxt == best or not all(_clear(walk, p, end, clearance, cell_size) for p in starts):
                break
            best = nxt
        aims[r, c] = best
    return aims


def _clear(walk: np.ndarray, start, end, clearance: float, cell_size: float) -> bool:
    """Whether a disc of radius ``clearance`` slides from ``start`` to ``end`` on safe cells."""
    (x0, y0), (x1, y1) = start, end
    dx, dy = x1 - x0, y1 - y0
    length = math.hypot(dx, dy)
    if length < 1e-9:
        return True
    sx, sy = -dy / length * clearance, dx / length * clearance
    rows, cols = walk.shape
    steps = max(2, int(length / (0.2 * cell_size)) + 2)
    for i in range(steps):
        t = i / (steps - 1)
        for ox, oy in ((0.0, 0.0), (sx, sy), (-sx, -sy)):
            c = int((x0 + t * dx + ox) // cell_size)
            r = rows - 1 - int((y0 + t * dy + oy) // cell_size)
            if not (0 <= r < rows and 0 <= c < cols and walk[r, c]):
                return False
    return True


class CellPolicy:
    """A stand-alone expert: ``policy(position, heading) -> action`` on one layout.

    ``kind`` is ``"demo"`` (pi_t, following the layout's demonstration) or ``"geodesic"``.
    ``lookahead`` (>= 1): the expert aims at the farthest of the next ``lookahead`` cells along
    its path that is reachable from anywhere in the current cell in a straight, safe line
    (:func:`aim_cells`), so it drives along the demonstration smoothly, cutting corners where
    safe, instead of cell centre by cell centre (``lookahead=1``).
    """

    def __init__(self, layout: Layout, kind: str = "demo", cell_size: float = 1.0,
                 fields: Fields | None = None, turn_threshold: float = TURN_THRESHOLD,
                 lookahead: int = 3):
        if kind not in ("demo", "geodesic"):
            raise ValueError(f"expert kind {kind!r} is unknown; use 'demo' or 'geodesic'")
        self.layout, self.kind, self.cell_size = layout, kind, cell_size
        self.fields = fields or compute_fields(layout, lookahead)
        self.turn_threshold = turn_threshold
        ahead = self.fields.demo_ahead if kind == "demo" else self.fields.geodesic_ahead
        step = self.fields.demo_target if kind == "demo" else self.fields.geodesic_target
        self._targets = step if lookahead == 1 or ahead is None else ahead
        rows = layout.shape[0]
        self._target_xy = np.stack([(self._targets[..., 1] + 0.5) * cell_size,
                                    (rows - self._targets[..., 0] - 0.5) * cell_size], axis=-1)

    def target_cell(self, position) -> Cell:
        """The cell the expert aims at from ``position``."""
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
