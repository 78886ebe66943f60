"""Gymnasium interface: ``gymnasium.make("mindagger/Course-v0", **options)``.

Options are the fields of :class:`envs.core.NavConfig`, plus ``privileged_obs`` (below).
Observation: a ``Dict`` of what an agent may see: ``pixels`` uint8 (H, W, 3), ``depth`` float32
(H, W) metres (``depth=True``, the default) and ``velocity`` float32 (3,) body frame (forward,
lateral, yaw rate). The privileged fields (:data:`PRIVILEGED`: ``position``, ``heading``,
``geodesic_distance``, ``expert_action`` (pi_t's label), ``geodesic_action``, ``layout_id``) are
in ``info`` after every ``reset`` and ``step``, so a library that trains on the whole observation
(Stable-Baselines3's ``MultiInputPolicy``) never sees the label; ``privileged_obs=True`` puts
them in the observation too. Action: ``Discrete(4)`` (forward, reverse, turn left, turn right)
or, with ``speed_action=True``, ``Dict(action=Discrete(4), speed=Box(0, 1, (1,)))``. ``info``
also carries ``layout_name`` and, after a step, ``success``, ``death``, ``collision``, ``steps``.
``mindagger/TargetNav-v0`` (seed 001, :mod:`envs.targets`) adds ``target`` uint8 (H, W, 3), the
view at the target, and ``scene_id`` to the observation, and ``target_kind`` to the privileged
fields.
"""

from __future__ import annotations

import gymnasium
import numpy as np
from gymnasium import spaces

from envs.actions import NUM_ACTIONS
from envs.core import NavConfig
from envs.target_task import make_task
from envs.world import TARGET_KINDS

#: Observation keys that only the teacher, the evaluator or the reward may use.
PRIVILEGED = ("position", "heading", "geodesic_distance", "expert_action", "geodesic_action",
              "layout_id")
#: ``mindagger/TargetNav-v0`` also hides which object the target is.
TARGET_PRIVILEGED = PRIVILEGED + ("target_kind",)


class NavEnv(gymnasium.Env):
    """A mindagger maze as a Gymnasium environment.

    Args:
        render_mode: None or ``"rgb_array"`` (``render()``: the top-down picture).
        privileged_obs: also put :data:`PRIVILEGED` in the observation (they are always in
            ``info``); off by default: the label must not be an input of the agent.
        **options: fields of :class:`envs.core.NavConfig`.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(self, render_mode: str | None = None, privileged_obs: bool = False, **options):
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode={render_mode!r} is unsupported; use 'rgb_array' or None")
        if not isinstance(privileged_obs, (bool, np.bool_)):
            raise TypeError(f"privileged_obs={privileged_obs!r} must be True or False")
        self.render_mode, self.privileged_obs = render_mode, bool(privileged_obs)
        self.config = NavConfig.from_kwargs(**options)
        self.task = make_task(self.config)
        self.privileged = TARGET_PRIVILEGED if self.config.world == "target" else PRIVILEGED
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
        if "target" in shapes:  # world 'target': the goal image and the scene (seed 001)
            obs["target"] = spaces.Box(0, 255, shapes["target"], np.uint8)
            obs["scene_id"] = spaces.Discrete(len(self.task.scenes))
        obs["velocity"] = box(-inf, inf, (3,))
        if self.privileged_obs:
            obs.update(position=box(-inf, inf, (2,)), heading=box(-np.pi, np.pi, (1,)),
                       geodesic_distance=box(0.0, inf, (1,)),
                       expert_action=spaces.Discrete(NUM_ACTIONS),
                       geodesic_action=spaces.Discrete(NUM_ACTIONS),
                       layout_id=spaces.Discrete(len(self.task.layouts)))
            if "target" in shapes:
                obs["target_kind"] = spaces.Discrete(len(TARGET_KINDS))
        return spaces.Dict(obs)

    def _split(self, full: dict, info: dict) -> tuple[dict, dict]:
        """(observation, info): the privileged fields go to ``info`` (and stay in the
        observation with ``privileged_obs=True``)."""
        info.update({key: full[key] for key in self.privileged})
        if self.privileged_obs:
            return full, info
        return {key: value for key, value in full.items() if key not in self.privileged}, info

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if seed is not None:
            self.task.seed(seed)
        full = self.task.reset()
        return self._split(full, {"layout_name": self.task.layout.name})

    def step(self, action):
        if isinstance(action, dict):
            move, speed = int(action["action"]), float(np.asarray(action["speed"]).reshape(-1)[0])
        else:
            move, speed = int(action), 1.0
        full, reward, terminated, truncated, info = self.task.step(move, speed)
        obs, info = self._split(full, info)
        return obs, reward, terminated, truncated, info

    def render(self):
        """The top-down picture of the world (agent, layout, goal), as RGB."""
        return self.task.render_top_down()
