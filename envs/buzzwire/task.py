"""The buzz-wire task shared by the Gymnasium and TorchRL interfaces.

:class:`BuzzConfig` holds every option; :class:`BuzzTask` runs episodes: wire choice, start,
moves, hits, rewards (seed 002's sparse scheme or the end-to-end one), features, expert labels.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np

from envs.buzzwire import features as feat
from envs.buzzwire.wires import TRAIN_SEEDS, Wire, draw, load_distribution, load_wires
from envs.buzzwire.world import SEGMENT, BuzzWorld

#: scheme -> (r_hit, r_finish, reward per metre of progress). 'sparse' and 'end_to_end' are
#: seed 002's; 'shaped' is ours: its terms in proportions a short DQN run can learn from
#: (a hit costs ten forward steps, not a thousand; docs/results/decisions.md#wire-reward).
REWARDS = {"sparse": (-100.0, 2000.0, 0.0), "end_to_end": (-10000.0, 10000.0, 1000.0),
           "shaped": (-100.0, 1000.0, 1000.0)}


@dataclass
class BuzzConfig:
    """Options of the buzz-wire world (all keyword arguments of the env constructors)."""

    suite: str = "wire-train"
    """'wire-train' (a new sine wire drawn every episode, seeds 0..999999), 'wire-sine-50',
    'wire-multisine-50' (frozen evaluation wires) or the path of a wire suite file."""
    wires: tuple = ()
    """Explicit :class:`envs.buzzwire.wires.Wire` objects; when given, ``suite`` is ignored."""
    wire: int | None = None
    """Index of a fixed wire of the suite; None draws one per episode (training: a new wire)."""
    image_size: tuple[int, int] = (64, 64)
    """(height, width) of the loop camera's view."""
    pixels: bool = True
    """Render the loop camera; False skips it (feature-only runs, expert checks)."""
    features_obs: bool = False
    """Gymnasium only: also put the 46 ground-truth one-hot ``features`` in the observation."""
    noop: bool = True
    """Keep the no-op action (27 actions); False drops it (26)."""
    reward: str = "sparse"
    """'sparse' (seed 002: r_hit = -100 every step from the first hit to the end, r_finish =
    2000), 'end_to_end' (a hit ends the episode with -10000, finishing gives 10000, plus
    ``progress_scale`` x metres of arc length gained along the wire) or 'shaped' (ours: as
    end_to_end with r_hit = -100 and r_finish = 1000)."""
    hit_reward: float | None = None
    """Override of the scheme's r_hit."""
    finish_reward: float | None = None
    """Override of the scheme's r_finish."""
    progress_scale: float | None = None
    """Override of the reward per metre of progress (sparse: 0, end_to_end: 1000)."""
    max_steps: int = 400
    """Step limit; then the episode is truncated."""
    step_u: float = 0.01
    """Metres per longitudinal move."""
    step_w: float = 0.005
    """Metres per lateral move."""
    step_theta: float = math.radians(5.0)
    """Radians per turn."""
    future_radius: float = 0.05
    """Arc length (metres) ahead of the loop of the ``future`` feature's wire point."""
    margin: float = 0.05
    """The start and the finish point lie this far (arc length) inside the wire's ends."""

    def __post_init__(self):
        if self.reward not in REWARDS:
            raise ValueError(f"reward={self.reward!r} is unknown; use one of {sorted(REWARDS)}")
        h, w = self.image_size = tuple(int(v) for v in self.image_size)
        if h < 8 or w < 8:
            raise ValueError(f"image_size={self.image_size} is too small; use at least (8, 8)")
        if self.max_steps < 1:
            raise ValueError(f"max_steps={self.max_steps} must be at least 1")
        if min(self.step_u, self.step_w, self.step_theta) <= 0:
            raise ValueError("step_u, step_w and step_theta must be positive")

    @classmethod
    def from_kwargs(cls, **kwargs) -> "BuzzConfig":
        """The config of ``kwargs``; an unknown option raises ``TypeError`` naming it."""
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(kwargs) - known)
        if unknown:
            raise TypeError(f"BuzzConfig() got an unexpected keyword argument {unknown[0]!r}; "
                            f"known options: {sorted(known)}")
        return cls(**kwargs)

    @property
    def rewards(self) -> tuple[float, float, float]:
        """(r_hit, r_finish, progress scale) of the chosen scheme with the overrides."""
        hit, finish, scale = REWARDS[self.reward]
        pick = lambda value, default: default if value is None else float(value)
        return (pick(self.hit_reward, hit), pick(self.finish_reward, finish),
                pick(self.progress_scale, scale))


class BuzzTask:
    """Episodes on a :class:`BuzzWorld`; ``reset`` and ``step`` return numpy observations."""

    def __init__(self, config: BuzzConfig, seed: int | None = None):
        self.config = config
        self.training = not config.wires and config.suite == "wire-train"
        self.wires = list(config.wires) if config.wires else (
            [] if self.training else load_wires(config.suite))
        self.kind = load_distribution()["kind"] if self.training else None
        count = max(1, len(self.wires))
        if config.wire is not None and not (0 <= config.wire < count and not self.training):
            raise ValueError(f"wire={config.wire} is out of range; this suite has "
                             f"{len(self.wires)} fixed wires (use None with 'wire-train')")
        self.world = BuzzWorld(config.image_size, render=config.pixels)
        self.table = feat.action_table(config.noop)
        self.rng = np.random.default_rng(seed)
        self.wire_id, self.wire = -1, None

    @property
    def num_actions(self) -> int:
        return len(self.table)

    @property
    def layouts(self) -> list[Wire]:
        """The suite's fixed wires (the items an evaluation drives; empty for 'wire-train')."""
        return self.wires

    def select_layout(self, index: int | None) -> None:
        """Drive wire ``index`` of the suite from the next reset on (None: draw one each)."""
        if index is not None and not 0 <= int(index) < len(self.wires):
            raise ValueError(f"wire {index} is out of range; this suite has {len(self.wires)} "
                             "fixed wires")
        self.config.wire = None if index is None else int(index)

    def seed(self, seed: int | None) -> None:
        self.rng = np.random.default_rng(seed)

    def _choose(self, wire: int | None = None) -> tuple[int, Wire]:
        cfg = self.config
        if wire is not None:
            return int(wire), self.wires[int(wire)]
        if self.training:
            seed = int(self.rng.integers(TRAIN_SEEDS[0], TRAIN_SEEDS[1] + 1))
            return seed, draw(self.kind, seed)
        index = cfg.wire if cfg.wire is not None else int(self.rng.integers(len(self.wires)))
        return index, self.wires[index]

    def reset(self, layout: int | None = None) -> dict:
        """A new episode on wire ``layout`` of the suite (an index), else as configured."""
        self.wire_id, self.wire = self._choose(layout)
        self.curve = self.wire.curve()
        margin = min(self.config.margin, self.curve.length / 4)
        self.finish_s = self.curve.length - margin
        self.world.load(self.curve.resample(SEGMENT), self.curve.point(self.finish_s))
        self.s = margin
        start = self.curve.point(self.s)
        self.pose = np.array([start[0], start[1], self.curve.angle(self.s)])
        self.world.set_pose(*self.pose)
        self.steps, self.hit_once = 0, False
        return self._observe()

    def move(self, u: int, w: int, t: int) -> None:
        """Translate by (u, w) steps in the loop's frame, then turn by ``t`` steps."""
        cfg = self.config
        x, y, theta = self.pose
        du, dw = u * cfg.step_u, w * cfg.step_w
        c, s = math.cos(theta), math.sin(theta)
        self.pose = np.array([x + c * du - s * dw, y + s * du + c * dw,
                              math.remainder(theta + t * cfg.step_theta, math.tau)])
        self.world.set_pose(*self.pose)
        self.s = self.curve.project(self.pose[:2], near=self.s)

    def step(self, action: int):
        """One move: returns (obs, reward, terminated, truncated, info)."""
        if not 0 <= int(action) < self.num_actions:
            raise ValueError(f"action={action} is out of range; use 0..{self.num_actions - 1} "
                             "(see envs.buzzwire.features.action_table)")
        hit_r, finish_r, scale = self.config.rewards
        before = self.s
        self.move(*self.table[int(action)])
        self.steps += 1
        hit = self.world.hit()
        self.hit_once |= hit
        finished = self.s >= self.finish_s
        reward = scale * (self.s - before) + finish_r * finished
        if self.config.reward == "sparse":
            reward += hit_r * self.hit_once
            terminated = finished
        else:
            reward += hit_r * hit
            terminated = finished or hit
        truncated = not terminated and self.steps >= self.config.max_steps
        info = {"hit": hit, "success": finished and not self.hit_once,
                "finished": finished, "steps": self.steps, "wire_name": self.wire.name}
        return self._observe(), float(reward), bool(terminated), bool(truncated), info

    def expert_action(self) -> int:
        move = feat.expert_move(self.curve, self.pose, self.s, (
            self.config.step_u, self.config.step_w, self.config.step_theta))
        if move == (0, 0, 0) and not self.config.noop:
            move = (1, 0, 0)
        return feat.action_index(move, self.config.noop)

    def _observe(self) -> dict:
        obs = {}
        if self.config.pixels:
            obs["pixels"] = self.world.render()
        obs["features"] = feat.features(self.curve, self.pose, self.s, self.config.future_radius)
        obs.update(position=self.pose[:2].astype(np.float32),
                   heading=np.array([self.pose[2]], np.float32),
                   progress=np.array([self.s], np.float32),
                   geodesic_distance=np.array([max(self.finish_s - self.s, 0.0)], np.float32),
                   expert_action=np.int64(self.expert_action()),
                   wire_id=np.int64(self.wire_id))
        return obs

    def render_top_down(self, size: int = 320) -> np.ndarray:
        return self.world.render_top_down(size)


def expert_success(task: BuzzTask, indices=None) -> list[bool]:
    """Per wire index (default: all of the suite), whether ``expert_action`` alone succeeds."""
    fixed, results = task.config.wire, []
    try:
        for index in range(len(task.wires)) if indices is None else indices:
            task.config.wire = index
            obs, done, info = task.reset(), False, {}
            while not done:
                obs, _, terminated, truncated, info = task.step(int(obs["expert_action"]))
                done = terminated or truncated
            results.append(bool(info["success"]))
    finally:
        task.config.wire = fixed
    return results
