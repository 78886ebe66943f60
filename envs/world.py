"""The MuJoCo world: one MJCF model (built with dm_control) that holds any layout up to a size.

The model is compiled once per process and set of options (:func:`build_physics` copies it
for each world after the first). Walls, special floor tiles, apples and the goal block are taken
from pre-allocated pools of geoms and moved into place when a layout is loaded; unused geoms
go to a hidden geom group. Textures are swapped by changing a material's texture id. So a
reset to a new layout with new textures costs a few milliseconds, not a recompile.

Pieces (dm_control style, built by plain factory functions): :func:`add_arena` (floor, lights,
sky, pools), :func:`add_agent` (the walker: a cylinder on slide-x, slide-y and yaw joints with
velocity actuators, so walls are real contacts, and its egocentric camera).
"""

from __future__ import annotations

import copy
import functools
import math
from dataclasses import dataclass

from dm_control import mjcf
from dm_control import mujoco as dm_mujoco

from envs import textures
from envs.layout import APPLE, BRIDGE, ICE, LAVA, MUD, WALL, WATER, Layout

CELL = 1.0            # metres per layout cell
WALL_HEIGHT = 1.5
EYE_HEIGHT = 0.6
AGENT_RADIUS = 0.2
AGENT_Z = 0.3
HIDDEN_GROUP = 5      # geom group never rendered (unused pool geoms)
AGENT_GROUP = 1       # the agent's own body: drawn top-down, not in its own eyes
TOP_DOWN_MAX = 640    # largest top-down picture (off-screen buffer side, pixels)
TILE_KINDS = {LAVA: "lava", WATER: "water", BRIDGE: "bridge", ICE: "ice", MUD: "mud"}
#: Per floor kind: (traction = actuator gain scale, dry friction in newtons).
FLOOR_DYNAMICS = {"floor": (1.0, 0.5), "ice": (0.12, 0.0), "mud": (1.0, 12.0), "bridge": (1.0, 0.5)}
_TILE_COLOURS = {**{name: (*rgb, 1) for name, rgb in textures.HAZARD_RGB.items()},
                 "bridge": (0.55, 0.36, 0.18, 1), "ice": (0.78, 0.92, 1.0, 1),
                 "mud": (0.33, 0.24, 0.14, 1)}


@dataclass(frozen=True)
class Capacity:
    """Pool sizes: the largest layout (rows x cols) and geom counts the model can hold."""

    rows: int
    cols: int
    walls: int
    tiles: int
    apples: int

    @staticmethod
    def for_layouts(layouts) -> "Capacity":
        layouts = list(layouts)
        return Capacity(
            rows=max(lay.shape[0] for lay in layouts), cols=max(lay.shape[1] for lay in layouts),
            walls=max(len(lay.cells(WALL)) for lay in layouts),
            tiles=max(len(lay.cells("".join(TILE_KINDS))) for lay in layouts),
            apples=max(len(lay.cells(APPLE)) for lay in layouts))

    def holds(self, layout: Layout) -> bool:
        other = Capacity.for_layouts([layout])
        return all(getattr(other, f) <= getattr(self, f) for f in self.__dataclass_fields__)


@dataclass(frozen=True)
class Motion:
    """Agent dynamics and control rates."""

    control_dt: float = 0.1      # seconds per env step
    physics_dt: float = 0.1 / 3  # MuJoCo timestep (3 substeps per control step)
    forward_speed: float = 2.0   # m/s at speed 1
    reverse_speed: float = 0.75  # m/s at speed 1
    turn_rate: float = 3.0       # rad/s at speed 1
    gain: float = 25.0           # velocity actuator gain (kv)


def add_arena(root: mjcf.RootElement, capacity: Capacity, wall_textures, floor_textures,
              image_size: tuple[int, int]) -> None:
    """Floor plane, sky, lights, materials and the geom pools of walls, tiles, apples, goal.

    Walls sit in mocap bodies (moved through ``body_pos``/``mocap_pos``) because MuJoCo's
    collision mid-phase keeps per-body bounding volumes computed at compile time: a wall geom
    moved inside the world body would be invisible to collisions.
    """
    height, width = image_size
    extent = math.hypot(capacity.rows, capacity.cols) * CELL
    root.statistic.extent = extent
    root.statistic.center = (capacity.cols * CELL / 2, capacity.rows * CELL / 2, 0.5)
    vis = root.visual
    vis.quality.shadowsize, vis.quality.offsamples = 0, 0
    vis.map.znear, vis.map.zfar = 0.03 / extent, 4.0
    vis.headlight.ambient, vis.headlight.diffuse = (0.45, 0.45, 0.45), (0.35, 0.35, 0.35)
    vis.headlight.specular = (0, 0, 0)
    getattr(vis, "global").offwidth = max(width, TOP_DOWN_MAX)
    getattr(vis, "global").offheight = max(height, TOP_DOWN_MAX)
    asset = root.asset
    asset.add("texture", name="sky", type="skybox", builtin="gradient", width=64, height=64,
              rgb1=(0.55, 0.72, 0.95), rgb2=(0.9, 0.93, 1.0))
    for spec in list(wall_textures) + list(floor_textures):
        textures.add_texture(asset, spec)
    asset.add("material", name="wall", texture=wall_textures[0].name, texuniform=True,
              texrepeat=(1, 1), specular=0, reflectance=0)
    asset.add("material", name="floor", texture=floor_textures[0].name, texuniform=True,
              texrepeat=(1, 1), specular=0, reflectance=0)
    for name, rgba in _TILE_COLOURS.items():
        asset.add("material", name=name, rgba=rgba, specular=0, reflectance=0,
                  emission=0.5 if name == "lava" else 0.0)
    asset.add("material", name="goal", rgba=(0.9, 0.05, 0.05, 1), emission=0.35, specular=0)
    asset.add("material", name="apple", rgba=(0.2, 0.85, 0.2, 1), emission=0.2, specular=0)
    world = root.worldbody
    world.add("light", directional=True, castshadow=False, pos=(0, 0, 10), dir=(-0.3, -0.4, -1),
              diffuse=(0.45, 0.45, 0.45), specular=(0, 0, 0))
    half = (capacity.cols * CELL / 2, capacity.rows * CELL / 2)
    world.add("geom", name="floor", type="plane", size=(half[0], half[1], 0.1),
              pos=(half[0], half[1], 0), material="floor", contype=0, conaffinity=0)
    for i in range(capacity.walls):  # mocap bodies: their collision bounds move with them
        body = world.add("body", name=f"wall_{i}", mocap=True, pos=(0, 0, -5))
        body.add("geom", name=f"wall_{i}", type="box", material="wall", contype=1, conaffinity=0,
                 size=(CELL / 2, CELL / 2, WALL_HEIGHT / 2), group=HIDDEN_GROUP)
    for i in range(capacity.tiles):
        world.add("geom", name=f"tile_{i}", type="box", material="floor", contype=0,
                  conaffinity=0, size=(CELL / 2, CELL / 2, 0.004), pos=(0, 0, -5),
                  group=HIDDEN_GROUP)
    for i in range(capacity.apples):
        world.add("geom", name=f"apple_{i}", type="sphere", size=(0.15,), material="apple",
                  contype=0, conaffinity=0, pos=(0, 0, -5), group=HIDDEN_GROUP)
    world.add("geom", name="goal", type="box", size=(0.3, 0.3, 0.3), material="goal",
              contype=0, conaffinity=0, pos=(0, 0, -5))
    top_height = 1.05 * max(half) / math.tan(math.radians(22.5))  # fovy 45 degrees
    world.add("camera", name="top_down", pos=(half[0], half[1], top_height),
              xyaxes=(1, 0, 0, 0, 1, 0), fovy=45)


#: Seed 001's target objects: visually distinct in colour and shape, one geom each, mounted
#: on a wall face at eye height (``envs.targets`` places them). (name, geom type, size, rgba)
TARGET_KINDS = (
    ("red-sphere", "sphere", (0.22,), (0.9, 0.1, 0.1, 1)),
    ("blue-box", "box", (0.06, 0.22, 0.22), (0.1, 0.25, 0.95, 1)),
    ("green-cylinder", "cylinder", (0.2, 0.06), (0.1, 0.8, 0.2, 1)),
    ("yellow-capsule", "capsule", (0.1, 0.16), (0.95, 0.85, 0.1, 1)),
    ("magenta-ellipsoid", "ellipsoid", (0.08, 0.28, 0.14), (0.85, 0.1, 0.8, 1)),
    ("cyan-box", "box", (0.06, 0.12, 0.3), (0.1, 0.85, 0.9, 1)),
    ("orange-sphere", "sphere", (0.14,), (1.0, 0.5, 0.05, 1)),
    ("white-cylinder", "cylinder", (0.12, 0.06), (0.95, 0.95, 0.95, 1)),
)


def add_targets(root: mjcf.RootElement) -> None:
    """One hidden, non-colliding geom per :data:`TARGET_KINDS` entry (``target_<k>``), each
    in a mocap body of the same name: MuJoCo keeps the orientation of world-body geoms fixed
    after compiling, so a geom turned to face the room must ride a body."""
    for k, (_, kind, size, rgba) in enumerate(TARGET_KINDS):
        root.asset.add("material", name=f"target_{k}", rgba=rgba, emission=0.3, specular=0)
        body = root.worldbody.add("body", name=f"target_{k}", mocap=True, pos=(0, 0, -5))
        body.add("geom", name=f"target_{k}", type=kind, size=size, material=f"target_{k}",
                 contype=0, conaffinity=0, group=HIDDEN_GROUP)


def add_agent(root: mjcf.RootElement, motion: Motion, fovy: float) -> None:
    """The walker: slide x/y + yaw joints, velocity actuators, egocentric camera."""
    body = root.worldbody.add("body", name="agent", pos=(0, 0, AGENT_Z))
    body.add("joint", name="slide_x", type="slide", axis=(1, 0, 0), damping=0.1)
    body.add("joint", name="slide_y", type="slide", axis=(0, 1, 0), damping=0.1)
    body.add("joint", name="yaw", type="hinge", axis=(0, 0, 1), damping=0.01)
    body.add("geom", name="agent", type="cylinder", size=(AGENT_RADIUS, 0.25), mass=1.0,
             rgba=(0.95, 0.85, 0.2, 1), contype=0, conaffinity=1, group=AGENT_GROUP)
    body.add("geom", name="agent_nose", type="box", size=(0.08, 0.05, 0.05),
             pos=(AGENT_RADIUS, 0, 0.2), rgba=(0.1, 0.1, 0.1, 1), contype=0, conaffinity=0,
             mass=0.001, group=AGENT_GROUP)
    body.add("camera", name="ego", pos=(0, 0, EYE_HEIGHT - AGENT_Z),
             xyaxes=(0, -1, 0, 0, 0, 1), fovy=fovy)
    limit = motion.gain * max(motion.forward_speed, motion.turn_rate) * 2
    for joint in ("slide_x", "slide_y", "yaw"):
        root.actuator.add("velocity", name=f"v_{joint}", joint=joint, kv=motion.gain,
                          forcelimited=True, forcerange=(-limit, limit))


def build_physics(capacity: Capacity, wall_textures, floor_textures, image_size,
                  motion: Motion = Motion(), fovy: float = 70.0,
                  targets: bool = False) -> dm_mujoco.Physics:
    """A dm_control ``Physics`` of the MJCF model (``targets``: with the target objects of
    :data:`TARGET_KINDS`), on a copy of the model compiled once per process for these options:
    a world moves geoms and swaps textures in its own model, so none shares one, and a copy
    costs ~10 ms where building and compiling costs 0.08-0.4 s."""
    pristine = _compiled(capacity, tuple(wall_textures), tuple(floor_textures),
                         tuple(int(v) for v in image_size), motion, float(fovy), bool(targets))
    return dm_mujoco.Physics.from_model(copy.copy(pristine))


@functools.lru_cache(maxsize=8)
def _compiled(capacity, wall_textures, floor_textures, image_size, motion, fovy, targets):
    """The compiled model, kept unchanged (:func:`build_physics` hands out copies)."""
    root = mjcf.RootElement(model="mindagger_maze")
    root.option.timestep = motion.physics_dt
    root.option.integrator = "implicitfast"
    root.compiler.angle = "radian"
    add_arena(root, capacity, wall_textures, floor_textures, image_size)
    add_agent(root, motion, fovy)
    if targets:
        add_targets(root)
    return copy.copy(mjcf.Physics.from_mjcf_model(root).model)
