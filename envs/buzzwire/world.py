"""The buzz-wire MuJoCo world: a wire in the plane z = 0 and a loop around it, built with mjcf.

The wire is a chain of equal capsules (a pool of mocap bodies, placed along the curve when a
wire is loaded; unused ones are hidden far below, in a hidden geom group): mocap bodies because
MuJoCo keeps per-body collision bounds from compile time, as for the maze walls. The loop is a
rectangular ring standing across the wire (two solid posts, vertical capsules, at the lateral
ends of the hollow part; a bar above and below, which cannot reach the wire), on slide-x, slide-y and hinge-z joints whose ``qpos`` is set
kinematically each step (exact discrete moves, no dynamics; contacts are then computed by
``mj_fwdPosition``). Its +w half is blue, its -w half green (seed 002's two colours, which tell
the loop's forward from backward). The eye-in-hand camera rides on the loop looking straight
down: image up is the loop's forward axis u, image right is -w.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np
from dm_control import mjcf

from envs.render import Camera, TopDown

WIRE_RADIUS = 0.004   # metres
SEGMENT = 0.02        # capsule length of the wire chain
POOL = 100            # capsules: a wire up to 2 m of arc length
GAP = 0.06            # hollow part of the loop, lateral (w) width
POST = 0.012          # lateral width of each solid end
DEPTH = 0.012         # loop thickness along u
RING_HALF_HEIGHT = 0.025
CAMERA_HEIGHT = 0.3
VIEW_RADIUS = 0.1     # half the side of the ground region the loop camera sees
HIDDEN_GROUP = 5
#: Wire capsules outside the loop camera's view this frame: the loop camera skips them (each
#: drawn geom costs software GL ~23 us: 61 of them 1.55 ms a frame, 12 of them 0.41 ms), the
#: top-down camera draws them.
OUT_OF_VIEW_GROUP = 2  # one of the groups MuJoCo draws by default (0-2)
TOP_DOWN_MAX = 640
_BLUE, _GREEN = (0.15, 0.3, 0.95, 1), (0.1, 0.75, 0.2, 1)


def add_wire_pool(world) -> None:
    for i in range(POOL):
        body = world.add("body", name=f"wire_{i}", mocap=True, pos=(0, 0, -5))
        body.add("geom", name=f"wire_{i}", type="capsule", size=(WIRE_RADIUS, SEGMENT / 2),
                 rgba=(0.85, 0.1, 0.1, 1), contype=1, conaffinity=0, group=HIDDEN_GROUP)
    world.add("geom", name="finish", type="cylinder", size=(0.012, 0.002), pos=(0, 0, -5),
              rgba=(0.95, 0.8, 0.1, 1), contype=0, conaffinity=0)


def add_loop(world) -> None:
    """The loop body (joints u/w-plane + yaw), its ring geoms and its downward camera."""
    body = world.add("body", name="loop", pos=(0, 0, 0))
    body.add("joint", name="slide_x", type="slide", axis=(1, 0, 0))
    body.add("joint", name="slide_y", type="slide", axis=(0, 1, 0))
    body.add("joint", name="yaw", type="hinge", axis=(0, 0, 1))
    post_w = GAP / 2 + POST / 2
    half_bar = (GAP + 2 * POST) / 4
    for name, w, rgba in (("post_left", post_w, _BLUE), ("post_right", -post_w, _GREEN)):
        # Vertical capsules: capsule-capsule contacts are exact even when the wire's axis
        # passes through the post (MuJoCo's box-capsule test can miss that deep case).
        body.add("geom", name=f"loop_{name}", type="capsule", pos=(0, w, 0),
                 size=(POST / 2, RING_HALF_HEIGHT), rgba=rgba, contype=0, conaffinity=1,
                 mass=0.01)
    parts = {"bar_left": ((0, half_bar, RING_HALF_HEIGHT), (DEPTH / 2, half_bar, 0.003), _BLUE),
             "bar_right": ((0, -half_bar, RING_HALF_HEIGHT), (DEPTH / 2, half_bar, 0.003),
                           _GREEN),
             "bar_bottom": ((0, 0, -RING_HALF_HEIGHT), (DEPTH / 2, 2 * half_bar, 0.003),
                            (0.4, 0.4, 0.4, 1))}
    for name, (pos, size, rgba) in parts.items():  # above and below the wire: never touch it
        body.add("geom", name=f"loop_{name}", type="box", pos=pos, size=size, rgba=rgba,
                 contype=0, conaffinity=0, mass=0.01)
    fovy = math.degrees(2 * math.atan(VIEW_RADIUS / CAMERA_HEIGHT))
    body.add("camera", name="eye", pos=(0, 0, CAMERA_HEIGHT), xyaxes=(0, -1, 0, 1, 0, 0),
             fovy=fovy)


def build_model(image_size) -> mjcf.RootElement:
    root = mjcf.RootElement(model="mindagger_buzzwire")
    root.option.gravity = (0, 0, 0)
    root.compiler.angle = "radian"
    vis = root.visual
    vis.quality.shadowsize, vis.quality.offsamples = 0, 0
    # Coarse capsule meshes: a wire 2-3 pixels wide needs no more, and MuJoCo's default (28
    # slices) makes software GL draw 5x slower (64x64: ~400 vs ~2200 frames/s on one core).
    vis.quality.numslices, vis.quality.numstacks = 8, 4
    vis.map.znear, vis.map.zfar = 0.01, 5.0
    vis.headlight.ambient, vis.headlight.diffuse = (0.6, 0.6, 0.6), (0.3, 0.3, 0.3)
    vis.headlight.specular = (0, 0, 0)
    getattr(vis, "global").offwidth = max(image_size[1], TOP_DOWN_MAX)
    getattr(vis, "global").offheight = max(image_size[0], TOP_DOWN_MAX)
    root.statistic.extent, root.statistic.center = 2.0, (0, 0, 0)
    world = root.worldbody
    world.add("geom", name="floor", type="plane", size=(2, 2, 0.1), pos=(0, 0, -0.03),
              rgba=(0.93, 0.93, 0.9, 1), contype=0, conaffinity=0)
    world.add("camera", name="top_down", pos=(0, 0, 3.2), xyaxes=(1, 0, 0, 0, 1, 0), fovy=45)
    add_wire_pool(world)
    add_loop(world)
    return root


class BuzzWorld:
    """The compiled world: load a wire, set the loop pose, test for a hit, render.

    Args:
        image_size: (height, width) of the loop camera.
        render: make the loop camera; False skips it (features and experts only).
    """

    def __init__(self, image_size=(64, 64), render: bool = True, cull: bool = True):
        self.physics = mjcf.Physics.from_mjcf_model(build_model(image_size))
        height, width = image_size
        # ground points the loop camera can see lie within the view's half-diagonal; a
        # capsule reaches half a segment (and its radius) beyond its centre; 1 cm to spare
        self._cull_radius = (VIEW_RADIUS * math.hypot(1.0, width / height) + SEGMENT / 2
                             + WIRE_RADIUS + 0.01) if cull else math.inf
        self._mid, self._laid = np.zeros((POOL, 2)), 0
        model = self.physics.model
        self._bodies = np.array([model.name2id(f"wire_{i}", "body") for i in range(POOL)])
        self._geoms = np.array([model.name2id(f"wire_{i}", "geom") for i in range(POOL)])
        self._mocap = model.body_mocapid[self._bodies]
        self._finish = model.name2id("finish", "geom")
        loop = model.name2id("loop", "body")
        self._loop_geoms = set(np.nonzero(model.geom_bodyid == loop)[0].tolist())
        self._wire_geoms = set(self._geoms.tolist())
        self.eye = Camera(self.physics, "eye", *image_size,
                          hidden_groups=(HIDDEN_GROUP, OUT_OF_VIEW_GROUP)) if render else None
        self._top = TopDown(self.physics, TOP_DOWN_MAX, hidden_groups=(HIDDEN_GROUP,))

    def load(self, points: np.ndarray, finish=None) -> None:
        """Lay the wire chain along ``points`` (N, 2), spaced :data:`SEGMENT` apart, and the
        finish marker at ``finish`` (x, y) (default: the wire's end)."""
        n = len(points) - 1
        if n > POOL:
            raise ValueError(f"wire of {n * SEGMENT:.2f} m is longer than the pool "
                             f"({POOL * SEGMENT:.2f} m); use a shorter wire or raise POOL")
        model, data = self.physics.model, self.physics.data
        pos = np.tile((0.0, 0.0, -5.0), (POOL, 1))
        quat = np.tile((1.0, 0.0, 0.0, 0.0), (POOL, 1))
        d = np.diff(points, axis=0)
        mid = points[:-1] + d / 2
        pos[:n, :2] = mid
        pos[:n, 2] = 0.0
        phi = np.arctan2(d[:, 1], d[:, 0])
        a, b, h = np.cos(phi / 2), np.sin(phi / 2), math.sqrt(0.5)
        quat[:n] = np.column_stack([a * h, -b * h, a * h, b * h])  # yaw(phi) * pitch(90 deg)
        data.mocap_pos[self._mocap], data.mocap_quat[self._mocap] = pos, quat
        model.body_pos[self._bodies], model.body_quat[self._bodies] = pos, quat
        model.geom_group[self._geoms] = np.where(np.arange(POOL) < n, 0, HIDDEN_GROUP)
        self._mid[:n], self._laid = mid, n
        model.geom_pos[self._finish] = (*(points[-1] if finish is None else finish), 0.0)

    def set_pose(self, x: float, y: float, theta: float) -> None:
        """Put the loop centre at (x, y) with its u axis at angle ``theta``; update contacts."""
        data = self.physics.data
        data.qpos[:3] = (x, y, theta)
        mujoco.mj_fwdPosition(self.physics.model.ptr, data.ptr)

    def hit(self) -> bool:
        """True when a loop geom touches a wire geom (a MuJoCo contact between them)."""
        data = self.physics.data
        for i in range(data.ncon):
            g1, g2 = int(data.contact.geom1[i]), int(data.contact.geom2[i])
            if (g1 in self._loop_geoms and g2 in self._wire_geoms) or \
                    (g2 in self._loop_geoms and g1 in self._wire_geoms):
                return True
        return False

    def render(self) -> np.ndarray:
        if self.eye is None:
            raise RuntimeError("this world was built with render=False; build it with "
                               "render=True to get pixels")
        x, y = self.physics.data.qpos[:2]
        n = self._laid
        near = np.hypot(self._mid[:n, 0] - x, self._mid[:n, 1] - y) <= self._cull_radius
        self.physics.model.geom_group[self._geoms[:n]] = np.where(near, 0, OUT_OF_VIEW_GROUP)
        return self.eye.render(False)[0]

    def render_top_down(self, size: int = 320) -> np.ndarray:
        """A top-down RGB picture of the whole wire and the loop."""
        return self._top.render(size)
