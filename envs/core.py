"""The navigation task shared by the Gymnasium and TorchRL interfaces.

:class:`NavConfig` holds every option (documented per field); :class:`NavTask` runs episodes:
layout and texture choice, spawn, rewards, termination, observations and expert labels.
"""

from __future__ import annotations

import contextlib
import functools
import math
import warnings
from dataclasses import dataclass, field, fields

import numpy as np

from envs.experts import CellPolicy, Fields, cell_centre, cell_of, compute_fields, geodesic_distance
from envs.actions import NUM_ACTIONS, describe
from envs.layout import GOAL, HAZARDS, Layout, parse_layout
from envs.maze import Maze
from envs.suites import load_suite
from envs.textures import MODES as TEXTURE_MODES
from envs.world import CELL, Capacity, Motion

#: The navigation worlds and the suite each takes by default (``make_env`` builds
#: ``world="buzzwire"`` too, :mod:`envs.buzzwire`).
WORLDS = {"course": "course-train", "labmaze": "labmaze-static", "target": "target-train"}
#: Episode length (simulated seconds) per world when ``time_limit`` is None: seed 000's 30 s,
#: seed 001's 500 steps for the targets.
TIME_LIMITS = {"course": 30.0, "labmaze": 30.0, "target": 50.0}
LOOKAHEADS = {"course": 3, "labmaze": 3, "target": 1}


@dataclass
class NavConfig:
    """Options of a navigation world (all keyword arguments of the env constructors)."""

    world: str = "course"
    """'course' (seed 000's rooms in a row), 'labmaze' (DMLab-like rooms and corridors) or
    'target' (seed 001: labmaze scenes with target objects, :mod:`envs.targets`)."""
    suite: str | None = None
    """Suite name ('course-train', 'course-test', 'labmaze-static') or a suite file path;
    None takes the world's default ('course-train' / 'labmaze-static')."""
    layouts: tuple = ()
    """Explicit layouts (``Layout`` objects or layout text); when given, ``suite`` is ignored."""
    layout: int | None = None
    """Index of a fixed layout in the suite; None draws a random one every episode."""
    image_size: tuple[int, int] = (120, 160)
    """(height, width) of the rendered egocentric view."""
    crop_bottom: bool = False
    """Keep only the bottom half of the view (below the horizon), as seed 000 does (60x160)."""
    depth: bool = True
    """Also return metric depth from the same render pass."""
    textures: str = "static"
    """'static' (fixed wall/floor textures), 'random' (re-drawn every episode from the training
    split of the pools, 53 wall and 47 floor textures: seed 000's random block types) or
    'heldout' (re-drawn from the other 9 wall and 8 floor textures, never drawn by 'random');
    no floor of either has the colour of lava or water (envs.textures)."""
    expert: str = "demo"
    """Which expert fills ``expert_action``: 'demo' (pi_t, follows the layout's single
    demonstration) or 'geodesic' (shortest path to the goal); ``geodesic_action`` always holds
    the latter. The TorchRL env observes both; the Gymnasium env returns them in ``info``."""
    expert_lookahead: int | None = None
    """How many cells ahead along its path the expert may aim when the straight line there is
    clear of walls and hazards (1 = cell centre by cell centre); None: the world's
    (:data:`LOOKAHEADS`: 3 in the mazes; 1 for 'target', whose expert must never touch a wall —
    with 3 it grazed a corner in 13 of 128 episodes, with 1 in none)."""
    speed_action: bool = False
    """Accept a speed in [0, 1] with each action (seed 000 drives at the softmax probability)."""
    time_limit: float | None = None
    """Episode length in simulated seconds, then the episode is truncated; None: the world's
    (:data:`TIME_LIMITS`: seed 000's 30 s, 50 s = seed 001's 500 steps for 'target')."""
    random_spawn: bool | None = None
    """Spawn on a random safe cell with a random heading; None: False for courses (the spawn
    cell, facing along the demonstration), True for labmaze (like DMLab's nav_maze_static)."""
    spawn_anywhere: float = 0.0
    """Where ``random_spawn`` is off: the share of resets that spawn on a random safe cell with
    a random heading all the same (0: always the layout's spawn). Imitation nodes use it to
    meet states off the demonstration, such as a dead end beside a hazard strip."""
    goal_reward: float = 10.0
    """Reward for reaching the goal cell (ends the episode with success)."""
    death_reward: float = -10.0
    """Reward for entering lava or water (ends the episode with the death flag)."""
    apple_reward: float = 1.0
    """Reward per apple eaten (each apple once per episode)."""
    progress_reward: float = 0.0
    """Shaping: reward per metre of decrease of the geodesic distance to the goal (0 = off)."""
    collision_ends_episode: bool = False
    """End the episode (terminated, no success) when the agent touches a wall: seed 001's
    collision-avoiding training; False is collision-indifferent."""
    target_radius: float = 0.8
    """'target' world: success when the agent comes this close to the object (metres; the
    approach cell's centre is 0.45 m from it)."""
    fovy: float = 70.0
    """Vertical field of view of the egocentric camera, degrees."""
    motion: Motion = field(default_factory=Motion)
    """Agent dynamics and control rate (see ``envs.world.Motion``)."""

    def __post_init__(self):
        if self.world not in WORLDS:
            raise ValueError(f"world={self.world!r} is unknown; use one of {sorted(WORLDS)}")
        for name, allowed in (("textures", TEXTURE_MODES), ("expert", ("demo", "geodesic"))):
            if getattr(self, name) not in allowed:
                raise ValueError(f"{name}={getattr(self, name)!r} is unknown; use one of {allowed}")
        h, w = self.image_size = tuple(int(v) for v in self.image_size)
        if h < 8 or w < 8:
            raise ValueError(f"image_size={self.image_size} is too small; use at least (8, 8)")
        if self.time_limit is None:
            self.time_limit = TIME_LIMITS[self.world]
        if self.expert_lookahead is None:
            self.expert_lookahead = LOOKAHEADS[self.world]
        if int(self.expert_lookahead) < 1:
            raise ValueError(f"expert_lookahead={self.expert_lookahead} must be at least 1 (cells)")
        if self.time_limit <= 0:
            raise ValueError(f"time_limit={self.time_limit} must be positive (seconds)")
        if not 0.0 <= float(self.spawn_anywhere) <= 1.0:
            raise ValueError(f"spawn_anywhere={self.spawn_anywhere} is a share of the resets; "
                             "give a number from 0 to 1")
        if self.world == "target" and self.spawn_anywhere:
            raise ValueError(f"spawn_anywhere={self.spawn_anywhere}: the target world starts "
                             "every episode on a random cell already (seed 001); leave it at 0")
        if self.random_spawn is None:
            self.random_spawn = self.world == "labmaze"
        if self.random_spawn and self.spawn_anywhere:
            raise ValueError(f"spawn_anywhere={self.spawn_anywhere} has no effect with "
                             f"random_spawn on (world={self.world!r}): every reset is on a "
                             "random cell already; leave spawn_anywhere at 0 or set "
                             "random_spawn=False")

    @classmethod
    def from_kwargs(cls, **kwargs) -> "NavConfig":
        """The config of ``kwargs``; an unknown option raises ``TypeError`` in Python's own
        words ("got an unexpected keyword argument 'frameskip'"), which clients such as
        TorchRL's ``GymEnv`` recognise to drop an option they offered, plus the known ones.
        ``family`` is not unknown: it is the old name of ``world`` (:func:`renamed_world`)."""
        kwargs = renamed_world(kwargs)
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(kwargs) - known)
        if unknown:
            more = f" (unknown options: {unknown})" if len(unknown) > 1 else ""
            raise TypeError(f"NavConfig() got an unexpected keyword argument {unknown[0]!r}{more}; "
                            f"known options: {sorted(known)}")
        return cls(**kwargs)

    @property
    def family(self) -> str:
        """The old name of :attr:`world` (a DeprecationWarning; it goes in 0.3.0)."""
        warnings.warn("NavConfig.family is now NavConfig.world; the old name goes in 0.3.0",
                      DeprecationWarning, stacklevel=2)
        return self.world

    def load_layouts(self) -> list[Layout]:
        if self.world == "target":
            from envs.targets import load_target_suite, pair_layouts

            if self.layouts:
                raise ValueError("world='target' takes a target suite (suite='target-train', "
                                 "'target-heldout-targets', 'target-heldout-scenes' or a file), "
                                 "not layouts")
            return pair_layouts(load_target_suite(self.suite or WORLDS["target"]))
        if self.layouts:
            return [lay if isinstance(lay, Layout) else parse_layout(lay, name=f"layout-{i}")
                    for i, lay in enumerate(self.layouts)]
        return load_suite(self.suite or WORLDS[self.world])


def renamed_world(options: dict, stacklevel: int = 3) -> dict:
    """``options`` with ``family=``, the old name of ``world=``, as ``world=`` (a
    DeprecationWarning naming ``world=``; the old keyword goes in 0.3.0). Where both are given
    ``family`` wins: ``gymnasium.make("mindagger/Course-v0", family="labmaze")`` merges the
    id's ``world="course"`` with the caller's old keyword, and the caller's is meant."""
    if "family" not in options:
        return options
    options = dict(options)
    options["world"] = options.pop("family")
    warnings.warn(f"family={options['world']!r} is now world={options['world']!r} (the world "
                  "an env builds); the old keyword goes in 0.3.0", DeprecationWarning,
                  stacklevel=stacklevel)
    return options


def _takes_family(init):
    """``NavConfig(family=...)``: the old keyword of ``world=`` (:func:`renamed_world`)."""
    @functools.wraps(init)
    def __init__(self, *args, **kwargs):
        init(self, *args, **renamed_world(kwargs))
    return __init__


NavConfig.__init__ = _takes_family(NavConfig.__init__)


def __getattr__(name):
    """``FAMILIES`` is :data:`WORLDS` now; the old name still resolves, with a
    DeprecationWarning, until 0.3.0."""
    if name != "FAMILIES":
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    warnings.warn("envs.core.FAMILIES is now envs.core.WORLDS; the old name goes in 0.3.0",
                  DeprecationWarning, stacklevel=2)
    return WORLDS


class NavTask:
    """Episodes in a :class:`Maze`; ``reset`` and ``step`` return plain numpy observations."""

    def __init__(self, config: NavConfig, seed: int | None = None):
        self.config = config
        self.layouts = config.load_layouts()
        if config.layout is not None and not 0 <= config.layout < len(self.layouts):
            raise ValueError(f"layout={config.layout} is out of range; the suite has "
                             f"{len(self.layouts)} layouts (0..{len(self.layouts) - 1})")
        # per layout index: the step reads it without hashing the layout (compute_fields
        # caches per layout across the process's envs)
        self._fields: dict[int, Fields] = {}
        self.maze = Maze(Capacity.for_layouts(self.layouts), config.textures, config.image_size,
                         config.motion, config.fovy, targets=config.world == "target")
        self.max_steps = max(1, round(config.time_limit / config.motion.control_dt))
        self.rng = np.random.default_rng(seed)
        self.layout_id = -1
        self._sees = True  # False inside unseen(): observations without the view

    def fields(self, index: int) -> Fields:
        """pi_t's and the geodesic expert's fields of layout ``index`` (computed once, on first
        use, so a suite of hundreds of layouts builds in no time)."""
        if index not in self._fields:
            self._fields[index] = compute_fields(self.layouts[index], self.config.expert_lookahead)
        return self._fields[index]

    # -- episode ----------------------------------------------------------------------------
    def seed(self, seed: int | None) -> None:
        self.rng = np.random.default_rng(seed)

    def reset(self, layout: int | None = None) -> dict:
        """A new episode on layout ``layout`` (an index into :attr:`layouts`), else on the
        config's fixed ``layout``, else on one drawn from the generator."""
        cfg, rng = self.config, self.rng
        fixed = layout if layout is not None else cfg.layout
        self.layout_id = int(fixed) if fixed is not None else int(rng.integers(len(self.layouts)))
        layout = self.layout
        maze = self.maze
        maze.load(layout, int(rng.integers(len(maze.wall_textures))),
                  int(rng.integers(len(maze.floor_textures))))
        self._loaded()
        self._experts = [CellPolicy(layout, kind, CELL, self.fields(self.layout_id),
                                    lookahead=cfg.expert_lookahead)
                         for kind in ("demo", "geodesic")]
        maze.place_agent(*self._spawn(layout, rng))
        self.steps, self.apples_left = 0, set(range(len(maze.apple_cells)))
        obs = self._observe()
        self._last_distance = float(obs["geodesic_distance"][0])
        return obs

    def _loaded(self) -> None:
        """Called once a layout is loaded, before the spawn (the target task's hook)."""

    @property
    def layout(self) -> Layout:
        return self.layouts[self.layout_id]

    def _spawn(self, layout: Layout, rng) -> tuple[np.ndarray, float]:
        rows = layout.shape[0]
        anywhere = self.config.spawn_anywhere  # the generator is drawn only when it is on
        if self.config.random_spawn or (anywhere > 0 and rng.random() < anywhere):
            cells = [c for c in layout.cells(".Sima") if c != layout.goal]
            cell = cells[int(rng.integers(len(cells)))]
            return cell_centre(cell, rows, CELL), float(rng.uniform(-math.pi, math.pi))
        demo = layout.demo
        heading = 0.0
        if len(demo) > 1:
            dr, dc = demo[1][0] - demo[0][0], demo[1][1] - demo[0][1]
            heading = math.atan2(-dr, dc)
        return cell_centre(demo[0], rows, CELL), heading

    def step(self, action: int, speed: float = 1.0):
        """Advance one control step: returns (obs, reward, terminated, truncated, info)."""
        if not 0 <= int(action) < NUM_ACTIONS:
            describe(action)  # raises, naming the valid actions
        cfg = self.config
        speed = float(np.clip(speed, 0.0, 1.0)) if cfg.speed_action else 1.0
        self.maze.act(int(action), speed)
        self.steps += 1
        obs = self._observe()
        rows, cols = self.layout.shape
        cell = cell_of(obs["position"], rows, cols, CELL)
        glyph = self.layout.rows[cell[0]][cell[1]]
        collision = self.maze.touching_wall()
        # with contacts ending the episode (seed 001's test protocol), only a collision-free
        # arrival counts: reaching the target while touching a wall is a failure
        success = self._succeeded(obs["position"], glyph) and not (
            collision and cfg.collision_ends_episode)
        death = glyph in HAZARDS
        reward = cfg.goal_reward * success + cfg.death_reward * death
        for i in [i for i in self.apples_left if self.maze.apple_cells[i] == cell]:
            self.apples_left.discard(i)
            self.maze.eat_apple(i)
            reward += cfg.apple_reward
        distance = float(obs["geodesic_distance"][0])
        reward += cfg.progress_reward * (self._last_distance - distance)
        self._last_distance = distance
        terminated = success or death or (collision and cfg.collision_ends_episode)
        truncated = not terminated and self.steps >= self.max_steps
        info = {"success": success, "death": death, "collision": collision,
                "layout_name": self.layout.name, "steps": self.steps}
        return obs, float(reward), bool(terminated), bool(truncated), info

    def _succeeded(self, position, glyph: str) -> bool:
        return glyph == GOAL

    # -- observations -----------------------------------------------------------------------
    @contextlib.contextmanager
    def unseen(self):
        """Episodes whose observations hold no view (no ``pixels``, ``depth`` or target view),
        for driving the experts, which steer from the pose alone, where only their success
        counts (:func:`expert_success`): nothing is rendered."""
        previous, self._sees = self._sees, False
        try:
            yield self
        finally:
            self._sees = previous

    def _view(self):
        """(rgb, depth or None) of the egocentric camera, cropped as configured; (None, None)
        inside :meth:`unseen`."""
        if not self._sees:
            return None, None
        cfg = self.config
        rgb, depth = self.maze.render(cfg.depth)
        if cfg.crop_bottom:
            half = rgb.shape[0] // 2
            rgb = rgb[half:]
            depth = depth[half:] if depth is not None else None
        return rgb, depth

    def _observe(self) -> dict:
        cfg = self.config
        rgb, depth = self._view()
        position, heading, velocity = self.maze.pose()
        obs = {} if rgb is None else {"pixels": rgb}
        if depth is not None:
            obs["depth"] = depth
        distance = geodesic_distance(self.fields(self.layout_id), self.layout, position, CELL)
        demo_action, geodesic_action = (int(e(position, heading)) for e in self._experts)
        obs.update(
            position=position, heading=np.array([heading], dtype=np.float32), velocity=velocity,
            geodesic_distance=np.array([distance], dtype=np.float32),
            expert_action=np.int64(demo_action if cfg.expert == "demo" else geodesic_action),
            geodesic_action=np.int64(geodesic_action), layout_id=np.int64(self.layout_id))
        return obs

    @property
    def observation_shapes(self) -> dict:
        h, w = self.config.image_size
        h = h - h // 2 if self.config.crop_bottom else h
        shapes = {"pixels": (h, w, 3)}
        if self.config.depth:
            shapes["depth"] = (h, w)
        return shapes

    def render_top_down(self, size: int = 320) -> np.ndarray:
        return self.maze.render_top_down(size)


def expert_success(task: NavTask, layouts=None) -> float:
    """Fraction of ``layouts`` (indices; default all) on which ``expert_action`` alone succeeds,
    driven :meth:`~NavTask.unseen` (the expert steers from the pose: nothing is rendered)."""
    indices = range(len(task.layouts)) if layouts is None else list(layouts)
    fixed, wins = task.config.layout, 0
    try:
        with task.unseen():
            for index in indices:
                task.config.layout = index
                obs, done, info = task.reset(), False, {}
                while not done:
                    obs, _, terminated, truncated, info = task.step(int(obs["expert_action"]))
                    done = terminated or truncated
                wins += bool(info["success"])
    finally:
        task.config.layout = fixed
    return wins / len(indices)
