"""Gymnasium interface: ``gymnasium.make("mindagger/Course-v0", **options)``.

Options are the fields of :class:`envs.core.NavConfig`. Observation: a ``Dict`` of pixels,
depth, position, heading, velocity, geodesic distance, ``expert_action`` (pi_t's label),
``geodesic_action`` and ``layout_id``. Action: ``Discrete(4)`` (forward, reverse, turn left,
turn right) or, with ``speed_action=True``, ``Dict(action=Discrete(4), speed=Box(0, 1, (1,)))``.
``info`` carries ``success``, ``death``, ``collision``, ``layout_name`` and ``steps``.
"""

from __future__ import annotations

import gymnasium
import numpy as np
from gymnasium import spaces

from envs.actions import NUM_ACTIONS
from envs.core import NavConfig, NavTask


class NavEnv(gymnasium.Env):
    """A mindagger maze as a Gymnasium environment."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(self, render_mode: str | None = None, **options):
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode={render_mode!r} is unsupported; use 'rgb_array' or None")
        self.render_mode = render_mode
        self.config = NavConfig.from_kwargs(**options)
        self.task = NavTask(self.config)
        self.observation_space = self._observation_space()
        moves = spaces.Discrete(NUM_ACTIONS)
        self.action_space = (spaces.Dict({"action": moves, "speed": spaces.Box(0.0, 1.0, (1,),
                                                                                np.float32)})
                             if self.config.speed_action else moves)

    def _observation_space(self) -> spaces.Dict:
        shapes = self.task.observation_shapes
        inf = np.inf
        box = lambda low, high, shape: spaces.Box(low, high, shape, np.float32)
        obs = {"pixels": spaces.Box(0, 255, shapes["pixels"], np.uint8)}
        if "depth" in shapes:
            obs["depth"] = box(0.0, inf, shapes["depth"])
        obs.update(position=box(-inf, inf, (2,)), heading=box(-np.pi, np.pi, (1,)),
                   velocity=box(-inf, inf, (3,)), geodesic_distance=box(0.0, inf, (1,)),
                   expert_action=spaces.Discrete(NUM_ACTIONS), geodesic_action=spaces.Discrete(NUM_ACTIONS),
                   layout_id=spaces.Discrete(len(self.task.layouts)))
        return spaces.Dict(obs)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if seed is not None:
            self.task.seed(seed)
        obs = self.task.reset()
        return obs, {"layout_name": self.task.layout.name}

    def step(self, action):
        if isinstance(action, dict):
            move, speed = int(action["action"]), float(np.asarray(action["speed"]).reshape(-1)[0])
        else:
            move, speed = int(action), 1.0
        return self.task.step(move, speed)

    def render(self):
        """The top-down picture of the world (agent, layout, goal), as RGB."""
        return self.task.render_top_down()
