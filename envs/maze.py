"""Runtime control of the compiled world: load a layout, place and drive the agent, render."""

from __future__ import annotations

import math

import mujoco
import numpy as np

from envs import textures
from envs.actions import COMMANDS
from envs.experts import cell_centre, cell_of
from envs.layout import APPLE, WALL, Layout
from envs.render import Camera, TopDown
from envs.world import (AGENT_GROUP, CELL, FLOOR_DYNAMICS, HIDDEN_GROUP, TARGET_KINDS,
                        TILE_KINDS, TOP_DOWN_MAX, WALL_HEIGHT, Capacity, Motion, build_physics)

_RGB_ROLE = int(mujoco.mjtTextureRole.mjTEXROLE_RGB)
_HIDDEN_Z = -5.0
#: Per action: (forward, turn) velocity command signs.


class Maze:
    """A compiled world that holds any layout within ``capacity``.

    Args:
        capacity: pool sizes (see :class:`envs.world.Capacity`).
        texture_mode: ``"static"`` (two fixed textures), ``"random"`` (the training split of
            the pools) or ``"heldout"`` (the held-out split; see :mod:`envs.textures`).
        image_size: (height, width) of the egocentric camera.
        motion: agent dynamics.
        fovy: vertical field of view of the egocentric camera, degrees.
        targets: hold seed 001's target objects (:meth:`place_targets`) instead of showing
            the goal block.
    """

    def __init__(self, capacity: Capacity, texture_mode: str = "static",
                 image_size=(120, 160), motion: Motion = Motion(), fovy: float = 70.0,
                 targets: bool = False):
        self.wall_textures, self.floor_textures = textures.for_mode(texture_mode)
        self.capacity, self.motion = capacity, motion
        self.texture_names = ("", "")  # (wall, floor) of the loaded episode; set by load()
        self.physics = build_physics(capacity, self.wall_textures, self.floor_textures,
                                     image_size, motion, fovy, targets)
        self._index()
        self._targets = None
        if targets:
            model = self.physics.model
            self._targets, self._target_bodies = (
                np.array([model.name2id(f"target_{k}", kind) for k in range(len(TARGET_KINDS))],
                         dtype=np.int64) for kind in ("geom", "body"))
            model.geom_group[self._goal] = HIDDEN_GROUP  # the target is shown, not the goal
        self.ego = Camera(self.physics, "ego", *image_size, hidden_groups=(HIDDEN_GROUP, AGENT_GROUP))
        self._top = TopDown(self.physics, TOP_DOWN_MAX, hidden_groups=(HIDDEN_GROUP,))
        self._substeps = max(1, round(motion.control_dt / motion.physics_dt))
        self.layout: Layout | None = None

    def _index(self) -> None:
        model = self.physics.model
        ids = lambda prefix, n: np.array([model.name2id(f"{prefix}_{i}", "geom") for i in range(n)],
                                         dtype=np.int64)
        cap = self.capacity
        self._walls, self._tiles, self._apples = ids("wall", cap.walls), ids("tile", cap.tiles), \
            ids("apple", cap.apples)
        self._wall_bodies = np.array([model.name2id(f"wall_{i}", "body") for i in range(cap.walls)],
                                     dtype=np.int64)
        self._goal = model.name2id("goal", "geom")
        self._agent_geom = model.name2id("agent", "geom")
        self._mat = {name: model.name2id(name, "material")
                     for name in ("wall", "floor", *TILE_KINDS.values())}
        tex = lambda specs: np.array([model.name2id(s.name, "texture") for s in specs])
        self._wall_tex, self._floor_tex = tex(self.wall_textures), tex(self.floor_textures)
        self._slide_actuators = np.array([model.name2id(f"v_slide_{a}", "actuator") for a in "xy"])
        self._slide_dofs = np.array([model.jnt_dofadr[model.name2id(f"slide_{a}", "joint")]
                                     for a in "xy"])

    # -- layout -----------------------------------------------------------------------------
    def _place(self, pool: np.ndarray, cells, z: float, bodies: np.ndarray | None = None) -> None:
        """Move the first ``len(cells)`` geoms of ``pool`` (or their mocap ``bodies``) to cells."""
        model = self.physics.model
        positions = np.full((len(pool), 3), (0.0, 0.0, _HIDDEN_Z))
        if len(cells):
            xy = np.array([cell_centre(cell, self.layout.shape[0], CELL) for cell in cells])
            positions[:len(cells)] = np.column_stack([xy, np.full(len(cells), z)])
        if bodies is None:
            model.geom_pos[pool] = positions
        else:
            model.body_pos[bodies] = positions
            self.physics.data.mocap_pos[model.body_mocapid[bodies]] = positions
        model.geom_group[pool] = np.where(np.arange(len(pool)) < len(cells), 0, HIDDEN_GROUP)

    def load(self, layout: Layout, wall_texture: int = 0, floor_texture: int = 0) -> None:
        """Move the pools into ``layout``'s shape and choose textures (indices into the pools)."""
        if not self.capacity.holds(layout):
            raise ValueError(f"layout {layout.name!r} ({layout.shape[0]}x{layout.shape[1]}) does "
                             f"not fit this world's pools {self.capacity}; build the env with it "
                             "in its layouts")
        self.layout = layout
        model = self.physics.model
        self._place(self._walls, layout.cells(WALL), WALL_HEIGHT / 2, self._wall_bodies)
        tile_cells = layout.cells("".join(TILE_KINDS))
        self._place(self._tiles, tile_cells, 0.004)
        grid = layout.grid
        model.geom_matid[self._tiles[:len(tile_cells)]] = [self._mat[TILE_KINDS[grid[c]]]
                                                           for c in tile_cells]
        self.apple_cells = layout.cells(APPLE)
        self._place(self._apples, self.apple_cells, 0.2)
        model.geom_pos[self._goal] = (*cell_centre(layout.goal, layout.shape[0], CELL), 0.3)
        model.mat_texid[self._mat["wall"], _RGB_ROLE] = self._wall_tex[wall_texture]
        model.mat_texid[self._mat["floor"], _RGB_ROLE] = self._floor_tex[floor_texture]
        self.texture_names = (self.wall_textures[wall_texture].name,
                              self.floor_textures[floor_texture].name)
        kinds = {k: i for i, k in enumerate(FLOOR_DYNAMICS)}
        self._dynamics_grid = np.vectorize(lambda g: kinds.get(TILE_KINDS.get(g, "floor"), 0))(grid)
        self._dynamics_table = np.array(list(FLOOR_DYNAMICS.values()))
        self._current_dynamics = -1

    def place_targets(self, placements) -> None:
        """Show the target objects ``placements`` names — ``(kind, (x, y, z), yaw)``, kinds
        indexing :data:`envs.world.TARGET_KINDS`, yaw the direction the object faces — and
        hide the others. A cylinder lies with its axis along that direction (a disc on the
        wall); the other shapes stand upright."""
        if self._targets is None:
            raise ValueError("this maze holds no target objects; build it with targets=True")
        model, data = self.physics.model, self.physics.data
        poses = np.zeros((len(self._targets), 7))
        poses[:, 2], poses[:, 3] = _HIDDEN_Z, 1.0
        model.geom_group[self._targets] = HIDDEN_GROUP
        for kind, position, yaw in placements:
            quat = np.array([math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)])
            if model.geom_type[self._targets[kind]] == mujoco.mjtGeom.mjGEOM_CYLINDER:
                tilt = np.array([math.cos(math.pi / 4), 0.0, math.sin(math.pi / 4), 0.0])
                mujoco.mju_mulQuat(quat, quat.copy(), tilt)
            poses[kind] = (*position, *quat)
            model.geom_group[self._targets[kind]] = 0
        bodies = self._target_bodies
        model.body_pos[bodies], model.body_quat[bodies] = poses[:, :3], poses[:, 3:]
        mocap = model.body_mocapid[bodies]  # mj_resetData copies body_pos into mocap_pos
        data.mocap_pos[mocap], data.mocap_quat[mocap] = poses[:, :3], poses[:, 3:]

    def eat_apple(self, index: int) -> None:
        """Hide apple ``index`` (in :attr:`apple_cells` order)."""
        self.physics.model.geom_group[self._apples[index]] = HIDDEN_GROUP

    # -- agent ------------------------------------------------------------------------------
    def place_agent(self, position, heading: float) -> None:
        data = self.physics.data
        mujoco.mj_resetData(self.physics.model.ptr, data.ptr)
        data.qpos[:3] = (position[0], position[1], heading)
        mujoco.mj_forward(self.physics.model.ptr, data.ptr)

    def _apply_floor_dynamics(self) -> None:
        rows, cols = self.layout.shape
        kind = self._dynamics_grid[cell_of(self.physics.data.qpos[:2], rows, cols, CELL)]
        if kind == self._current_dynamics:
            return
        traction, friction = self._dynamics_table[kind]
        model = self.physics.model
        gain = self.motion.gain * traction
        model.actuator_gainprm[self._slide_actuators, 0] = gain
        model.actuator_biasprm[self._slide_actuators, 2] = -gain
        model.dof_frictionloss[self._slide_dofs] = friction
        self._current_dynamics = kind

    def act(self, action: int, speed: float = 1.0) -> None:
        """Drive one control step with a discrete action and a speed in [0, 1]."""
        forward, turn = COMMANDS[action]
        m = self.motion
        v = speed * (m.forward_speed if forward > 0 else m.reverse_speed) * forward
        yaw = self.physics.data.qpos[2]
        self.physics.data.ctrl[:] = (v * math.cos(yaw), v * math.sin(yaw), speed * m.turn_rate * turn)
        self._apply_floor_dynamics()
        mujoco.mj_step(self.physics.model.ptr, self.physics.data.ptr, nstep=self._substeps)

    def pose(self) -> tuple[np.ndarray, float, np.ndarray]:
        """(position (2,), heading in [-pi, pi), body-frame velocity (forward, lateral, yaw rate))."""
        data = self.physics.data
        yaw = float(data.qpos[2])
        c, s = math.cos(yaw), math.sin(yaw)
        vx, vy, wz = data.qvel[:3]
        velocity = np.array([c * vx + s * vy, -s * vx + c * vy, wz], dtype=np.float32)
        return data.qpos[:2].astype(np.float32), math.remainder(yaw, math.tau), velocity

    def touching_wall(self) -> bool:
        return self.physics.data.ncon > 0

    # -- pictures ---------------------------------------------------------------------------
    def render(self, depth: bool = True):
        return self.ego.render(depth)

    def render_top_down(self, size: int = 320) -> np.ndarray:
        """A top-down RGB picture of the whole world (agent included)."""
        return self._top.render(size)
