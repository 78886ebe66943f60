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

For an outside learner (docs/outside.md): ``obs_keys=`` selects the observation's keys (one key
gives its plain space: ``obs_keys=("pixels",)`` is a ``Box``); ``compass=True`` adds the heading
sensor ``compass`` float32 (2,) = (cos, sin) of the heading, as ``net.compass`` reads it;
``reset(options={"layout": i or name})`` drives course ``i`` of the suite;
:meth:`NavEnv.expert_label` is pi_t's label of the current state (what
:class:`envs.outside.ExpertPolicy` reads); ``view_for="NatureCNN"`` refuses a view too small
for Stable-Baselines3's CNN.
"""

from __future__ import annotations

import numpy as np
from gymnasium import spaces

from envs import gym_common
from envs.actions import NUM_ACTIONS
from envs.core import NavConfig
from envs.sensors import compass_array
from envs.target_task import make_task
from envs.world import TARGET_KINDS

#: Observation keys that only the teacher, the evaluator or the reward may use.
PRIVILEGED = ("position", "heading", "geodesic_distance", "expert_action", "geodesic_action",
              "layout_id")
#: ``mindagger/TargetNav-v0`` also hides which object the target is.
TARGET_PRIVILEGED = PRIVILEGED + ("target_kind",)


class NavEnv(gym_common.LabelledEnv):
    """A mindagger maze as a Gymnasium environment.

    Args:
        render_mode: None or ``"rgb_array"`` (``render()``: the top-down picture).
        privileged_obs: also put :data:`PRIVILEGED` in the observation (they are always in
            ``info``); off by default: the label must not be an input of the agent.
        obs_keys: the observation's keys (None: all it has); one key gives its plain space.
        compass: add the heading sensor ``compass`` (cos, sin) to the observation.
        view_for: an outside network the view must fit (``"NatureCNN"``), else ValueError.
        **options: fields of :class:`envs.core.NavConfig`.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(self, render_mode: str | None = None, privileged_obs: bool = False,
                 obs_keys=None, compass: bool = False, view_for: str | None = None, **options):
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode={render_mode!r} is unsupported; use 'rgb_array' or None")
        for name, flag in (("privileged_obs", privileged_obs), ("compass", compass)):
            if not isinstance(flag, (bool, np.bool_)):
                raise TypeError(f"{name}={flag!r} must be True or False")
        self.render_mode, self.privileged_obs = render_mode, bool(privileged_obs)
        self.compass = bool(compass)
        self.config = NavConfig.from_kwargs(**options)
        self.task = make_task(self.config)
        self.privileged = TARGET_PRIVILEGED if self.config.world == "target" else PRIVILEGED
        available = self._observation_space()
        gym_common.check_view(available["pixels"].shape, view_for,
                              "render a larger view (image_size=(H, W); with crop_bottom=True "
                              "the view is the bottom half of H)")
        self.obs_keys = gym_common.observation_keys(available, obs_keys, self.privileged)
        self.observation_space = gym_common.observation_space(available, self.obs_keys)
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
        if self.compass:
            obs["compass"] = box(-1.0, 1.0, (2,))
        if self.privileged_obs:
            obs.update(position=box(-inf, inf, (2,)), heading=box(-np.pi, np.pi, (1,)),
                       geodesic_distance=box(0.0, inf, (1,)),
                       expert_action=spaces.Discrete(NUM_ACTIONS),
                       geodesic_action=spaces.Discrete(NUM_ACTIONS),
                       layout_id=spaces.Discrete(len(self.task.layouts)))
            if "target" in shapes:
                obs["target_kind"] = spaces.Discrete(len(TARGET_KINDS))
        return spaces.Dict(obs)

    def _split(self, full: dict, info: dict):
        """(observation, info): the privileged fields go to ``info`` (and may be observed with
        ``privileged_obs=True``); the observation holds :attr:`obs_keys`."""
        info.update({key: full[key] for key in self.privileged})
        self._label = int(full["expert_action"])
        if self.compass:
            full["compass"] = compass_array(full["heading"])
        return gym_common.observation(full, self.obs_keys), info

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        layout = gym_common.reset_layout(options, [lay.name for lay in self.task.layouts]
                                         ) if options else None
        if seed is not None:
            self.task.seed(seed)
        full = self.task.reset(layout)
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
