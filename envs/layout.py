"""Text layouts: one character per cell, parsed and validated.

Glyphs (in the spirit of labmaze's entity layer)::

    *  wall                      .  floor
    S  spawn (floor)             G  goal (floor carrying the red goal block)
    L  lava (hazard: death)      ~  water (hazard: death)
    =  bridge (floor over a hazard strip)
    i  ice (floor, low traction) m  mud (floor, high friction)
    a  apple (floor carrying an apple worth +1, eaten once per episode)

Rules checked by :func:`parse_layout`: every row has the same width; only the glyphs above; the
border is wall; at least one spawn; exactly one goal; the goal is reachable from every spawn
without crossing lava or water (bridges are fine). Row 0 is the top line of the text; columns
count from the left. In the world, cell (r, c) is centred at x = c + 0.5, y = rows - r - 0.5
(in cells; see :mod:`envs.world` for the metric size of a cell).
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

import numpy as np

WALL, FLOOR, SPAWN, GOAL, LAVA, WATER, BRIDGE, ICE, MUD, APPLE = "*.SGL~=ima"
GLYPHS = {
    WALL: "wall", FLOOR: "floor", SPAWN: "spawn", GOAL: "goal", LAVA: "lava", WATER: "water",
    BRIDGE: "bridge", ICE: "ice", MUD: "mud", APPLE: "apple",
}
HAZARDS = frozenset(LAVA + WATER)
#: Cells the agent may stand on safely (the expert paths use only these).
WALKABLE = frozenset(FLOOR + SPAWN + GOAL + BRIDGE + ICE + MUD + APPLE)
#: 4-connected moves, in a fixed order (ties in path searches break in this order).
MOVES = ((0, 1), (-1, 0), (0, -1), (1, 0))

Cell = tuple[int, int]


def _error(name: str, where: str, what: str) -> ValueError:
    label = f"layout {name!r}: " if name else "layout: "
    return ValueError(f"{label}{where}{what}")


@dataclass(frozen=True)
class Layout:
    """A validated layout. Build it with :func:`parse_layout`, not directly."""

    rows: tuple[str, ...]
    name: str = ""
    demo: tuple[Cell, ...] = field(default=())

    @property
    def shape(self) -> tuple[int, int]:
        return len(self.rows), len(self.rows[0])

    @property
    def grid(self) -> np.ndarray:
        """The layout as a (rows, cols) array of one-character strings."""
        return np.array([list(r) for r in self.rows])

    def cells(self, glyphs: str) -> list[Cell]:
        """All cells holding one of ``glyphs``, row-major."""
        return [(r, c) for r, row in enumerate(self.rows) for c, g in enumerate(row) if g in glyphs]

    @property
    def spawns(self) -> list[Cell]:
        return self.cells(SPAWN)

    @property
    def goal(self) -> Cell:
        return self.cells(GOAL)[0]

    def walkable(self) -> np.ndarray:
        """Boolean (rows, cols) mask of cells the agent may stand on safely."""
        return np.isin(self.grid, list(WALKABLE))

    def text(self) -> str:
        return "\n".join(self.rows)

    def with_demo(self, demo: list[Cell] | tuple[Cell, ...]) -> "Layout":
        """A copy carrying ``demo`` (checked: adjacent walkable cells from a spawn to the goal)."""
        demo = tuple((int(r), int(c)) for r, c in demo)
        check_demo(self, demo)
        return Layout(self.rows, self.name, demo)


def parse_layout(text: str | list[str], name: str = "", demo=None) -> Layout:
    """Parse and validate a layout; raise ``ValueError`` naming the row, column and problem.

    ``demo`` (optional) is a recorded path: a sequence of (row, col) cells from a spawn to the
    goal. Without one, the shortest hazard-free path from the first spawn is used.
    """
    rows = text.strip("\n").split("\n") if isinstance(text, str) else list(text)
    rows = [r.rstrip("\r") for r in rows]
    if not rows or not rows[0]:
        raise _error(name, "", "is empty; give one line of glyphs per row of cells")
    width = len(rows[0])
    for r, row in enumerate(rows):
        if len(row) != width:
            raise _error(name, f"row {r}: ", f"has {len(row)} cells but row 0 has {width}; "
                         "every row must have the same width (pad with '*')")
        for c, glyph in enumerate(row):
            if glyph not in GLYPHS:
                raise _error(name, f"row {r} col {c}: ", f"unknown glyph {glyph!r}; use one of "
                             + " ".join(f"'{g}' {n}" for g, n in GLYPHS.items()))
            on_border = r in (0, len(rows) - 1) or c in (0, width - 1)
            if on_border and glyph != WALL:
                raise _error(name, f"row {r} col {c}: ", f"border cell is {GLYPHS[glyph]!r}; "
                             "surround the layout with walls '*'")
    layout = Layout(tuple(rows), name)
    _check_endpoints(layout)
    if demo is None:
        demo = shortest_path(layout, layout.spawns[0], layout.goal)
    return layout.with_demo(demo)


def _check_endpoints(layout: Layout) -> None:
    name = layout.name
    if not layout.spawns:
        raise _error(name, "", "has no spawn; mark at least one floor cell with 'S'")
    goals = layout.cells(GOAL)
    if not goals:
        raise _error(name, "", "has no goal; mark one floor cell with 'G'")
    if len(goals) > 1:
        (r, c) = goals[1]
        raise _error(name, f"row {r} col {c}: ", f"second goal (first at row {goals[0][0]} col "
                     f"{goals[0][1]}); keep exactly one 'G'")
    dist = distance_field(layout.walkable(), [layout.goal])
    for r, c in layout.spawns:
        if dist[r, c] < 0:
            gr, gc = layout.goal
            raise _error(name, f"row {gr} col {gc}: ", f"goal is unreachable from the spawn at row "
                         f"{r} col {c} without crossing lava or water; add a bridge '=' "
                         "or open a doorway")


def check_demo(layout: Layout, demo: tuple[Cell, ...]) -> None:
    """Check that ``demo`` walks adjacent safe cells from a spawn to the goal."""
    if not demo:
        raise _error(layout.name, "", "demonstration is empty; give at least the spawn and goal")
    walk = layout.walkable()
    rows, cols = layout.shape
    for i, (r, c) in enumerate(demo):
        if not (0 <= r < rows and 0 <= c < cols) or not walk[r, c]:
            raise _error(layout.name, f"row {r} col {c}: ", f"demonstration step {i} is not a "
                         "safe floor cell; a demonstration may only cross floor, ice, mud, bridges")
        if i and abs(r - demo[i - 1][0]) + abs(c - demo[i - 1][1]) != 1:
            raise _error(layout.name, f"row {r} col {c}: ", f"demonstration step {i} is not "
                         f"adjacent to step {i - 1} at {demo[i - 1]}; steps must be 4-connected")
    if demo[0] not in layout.spawns:
        raise _error(layout.name, "row {} col {}: ".format(*demo[0]), "demonstration does not "
                     "start on a spawn 'S'")
    if demo[-1] != layout.goal:
        raise _error(layout.name, "row {} col {}: ".format(*demo[-1]), "demonstration does not "
                     "end on the goal 'G'")


def distance_field(free: np.ndarray, sources: list[Cell]) -> np.ndarray:
    """4-connected BFS distance (in cells) from ``sources`` over ``free``; -1 where unreachable."""
    dist = np.full(free.shape, -1, dtype=np.int64)
    queue = deque()
    for cell in sources:
        dist[cell] = 0
        queue.append(cell)
    rows, cols = free.shape
    while queue:
        r, c = queue.popleft()
        for dr, dc in MOVES:
            nr, nc = r + dr, c + dc
            if 0 <= nr < rows and 0 <= nc < cols and free[nr, nc] and dist[nr, nc] < 0:
                dist[nr, nc] = dist[r, c] + 1
                queue.append((nr, nc))
    return dist


def descend(dist: np.ndarray) -> np.ndarray:
    """For each reachable cell, the neighbour one step closer to a source (itself at a source).

    Returns a (rows, cols, 2) int array of target cells; unreachable cells point at themselves.
    """
    rows, cols = dist.shape
    target = np.stack(np.meshgrid(np.arange(rows), np.arange(cols), indexing="ij"), axis=-1)
    for r in range(rows):
        for c in range(cols):
            if dist[r, c] <= 0:
                continue
            for dr, dc in MOVES:
                nr, nc = r + dr, c + dc
                if 0 <= nr < rows and 0 <= nc < cols and dist[nr, nc] == dist[r, c] - 1:
                    target[r, c] = (nr, nc)
                    break
    return target


def shortest_path(layout: Layout, start: Cell, goal: Cell) -> list[Cell]:
    """The shortest hazard-free 4-connected path from ``start`` to ``goal`` (both included)."""
    dist = distance_field(layout.walkable(), [goal])
    if dist[start] < 0:
        raise _error(layout.name, "row {} col {}: ".format(*start), "no hazard-free path to goal")
    path, heading = [start], None
    while path[-1] != goal:  # among equally short moves, keep going straight (fewer turns)
        r, c = path[-1]
        closer = [m for m in MOVES if 0 <= r + m[0] < dist.shape[0] and 0 <= c + m[1] < dist.shape[1]
                  and dist[r + m[0], c + m[1]] == dist[r, c] - 1]
        heading = heading if heading in closer else closer[0]
        path.append((r + heading[0], c + heading[1]))
    return path
