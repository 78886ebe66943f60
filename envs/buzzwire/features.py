"""Seed 002's action table, its four one-hot ground-truth features, and the scripted expert.

Actions (Appendix A): index ``9 (w + 1) + 3 (u + 1) + (theta + 1)`` for moves ``u, w, theta`` in
{-1, 0, +1} (seed 002's x, y, theta: u is the loop's longitudinal axis, w its lateral axis,
theta a counter-clockwise turn). Without the no-op (index 13) the 26 others keep their order.

Features (Table 3.1), concatenated one-hot vectors, 46 entries:

* ``front`` (8): where the wire crosses the loop's front edge BD (u = +DEPTH/2), in 7 equal
  sections across the hollow part (0 at +w, the blue side); 7 = no crossing within it.
* ``back`` (8): the same for the back edge AC (u = -DEPTH/2).
* ``orientation`` (21): the wire's direction at the loop relative to the loop's u axis, in 21
  sections over [-90, 90] degrees (beyond: the end sections).
* ``future`` (9): the direction, relative to u, of the wire point ``future_radius`` metres of
  arc length ahead, in 9 sections over [-90, 90] degrees.
"""

from __future__ import annotations

import math

import numpy as np

from envs.buzzwire.wires import Curve
from envs.buzzwire.world import DEPTH, GAP

ACTIONS = np.array([(u, w, t) for w in (-1, 0, 1) for u in (-1, 0, 1) for t in (-1, 0, 1)],
                   dtype=np.int64)
NOOP = 13
FEATURE_SIZES = {"front": 8, "back": 8, "orientation": 21, "future": 9}
FEATURE_DIM = sum(FEATURE_SIZES.values())


def action_table(noop: bool = True) -> np.ndarray:
    """(27, 3) moves (u, w, theta) in Appendix A order; (26, 3) without the no-op."""
    return ACTIONS if noop else np.delete(ACTIONS, NOOP, axis=0)


def action_index(move, noop: bool = True) -> int:
    """The index of move (u, w, theta) in :func:`action_table`."""
    u, w, t = (int(v) for v in move)
    index = 9 * (w + 1) + 3 * (u + 1) + (t + 1)
    if not noop:
        if index == NOOP:
            raise ValueError("the no-op (0, 0, 0) is not an action here; build the env with "
                             "noop=True to allow it")
        index -= index > NOOP
    return index


def _bin(value: float, low: float, high: float, count: int) -> int:
    return min(max(math.floor((value - low) / (high - low) * count), 0), count - 1)


def to_loop_frame(points: np.ndarray, pose) -> np.ndarray:
    """(u, w) coordinates of world points (N, 2) for a loop at ``pose`` = (x, y, theta)."""
    x, y, theta = pose
    c, s = math.cos(theta), math.sin(theta)
    d = np.asarray(points) - (x, y)
    return np.column_stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]])


def edge_crossing(curve: Curve, pose, s: float, u_edge: float, window: float = 0.05):
    """Lateral coordinate w where the wire (within ``window`` of arc length ``s``) crosses the
    line u = ``u_edge`` nearest the loop, or None."""
    lo = max(0, int(np.searchsorted(curve.s, s - window)) - 1)
    hi = min(len(curve.points), int(np.searchsorted(curve.s, s + window)) + 1)
    uw = to_loop_frame(curve.points[lo:hi], pose)
    du = uw[:, 0] - u_edge
    crossing = np.nonzero(du[:-1] * du[1:] <= 0)[0]
    best = None
    for i in crossing:
        t = du[i] / (du[i] - du[i + 1]) if du[i] != du[i + 1] else 0.0
        w = float(uw[i, 1] + t * (uw[i + 1, 1] - uw[i, 1]))
        best = w if best is None or abs(w) < abs(best) else best
    return best


def features(curve: Curve, pose, s: float, future_radius: float) -> np.ndarray:
    """The 46 one-hot entries (see the module docstring) of a loop at ``pose`` near arc ``s``."""
    out = []
    for u_edge in (DEPTH / 2, -DEPTH / 2):
        vec = np.zeros(8, np.float32)
        w = edge_crossing(curve, pose, s, u_edge)
        inside = w is not None and abs(w) <= GAP / 2
        vec[_bin(GAP / 2 - w, 0.0, GAP, 7) if inside else 7] = 1.0
        out.append(vec)
    relative = math.remainder(curve.angle(s) - pose[2], math.tau)
    orientation = np.zeros(21, np.float32)
    orientation[_bin(relative, -math.pi / 2, math.pi / 2, 21)] = 1.0
    u, w = to_loop_frame(curve.point(s + future_radius)[None], pose)[0]
    future = np.zeros(9, np.float32)
    future[_bin(math.atan2(w, u), -math.pi / 2, math.pi / 2, 9)] = 1.0
    return np.concatenate(out + [orientation, future])


def expert_move(curve: Curve, pose, s: float, steps) -> tuple[int, int, int]:
    """The scripted expert's move (u, w, theta): turn toward the wire's direction a little
    ahead, slide to keep the wire in the middle of the hollow part, advance when aligned.

    ``steps`` = (u step, w step, theta step); a move translates in the loop's current frame,
    then turns (as :meth:`envs.buzzwire.task.BuzzTask.step` applies it)."""
    step_u, step_w, step_t = steps
    x, y, theta = pose
    heading_error = math.remainder(curve.angle(s + step_u) - theta, math.tau)
    t = int(np.sign(heading_error)) if abs(heading_error) > step_t / 2 else 0
    u = 1 if abs(heading_error) < 2 * step_t else 0
    target = curve.point(s + u * step_u)
    c, sn = math.cos(theta), math.sin(theta)
    lateral = -sn * (target[0] - x) + c * (target[1] - y)
    w = int(np.sign(lateral)) if abs(lateral) > step_w / 2 else 0
    return u, w, t
