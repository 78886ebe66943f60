"""Gymnasium (``mindagger/BuzzWire-v0``) and TorchRL interfaces of the buzz-wire task.

Options are the fields of :class:`envs.buzzwire.task.BuzzConfig`. Keys: ``pixels`` uint8
(H, W, 3) (the loop camera; absent with ``pixels=False``); ``features`` float32 (46,) (the four
one-hot ground-truth features, see :mod:`envs.buzzwire.features`); privileged (:data:`PRIVILEGED`):
``position`` float32 (2,), ``heading`` float32 (1,), ``progress`` float32 (1,) (arc length
along the wire, metres), ``geodesic_distance`` float32 (1,) (arc length left to the finish
point), ``expert_action`` int64 () (the scripted expert's label), ``wire_id``
int64 () (suite index, or the training wire's seed); flags ``hit`` and ``success``.
Action: ``Discrete(27)`` in seed 002's Appendix A order (26 with ``noop=False``).

The Gymnasium observation holds ``pixels`` (and ``features`` with ``features_obs=True``); the
privileged keys are in ``info`` (also in the observation with ``privileged_obs=True``). The
TorchRL env keeps every key in its observation, like the maze env. As the maze's Gymnasium env
(:mod:`envs.gym_common`): ``obs_keys=``, ``view_for=``, ``reset(options={"layout": i or name})``
on a fixed suite's wires, and :meth:`BuzzWireEnv.expert_label` (the scripted expert's label).
"""

from __future__ import annotations

import math

import numpy as np
import torch
from gymnasium import spaces
from tensordict import TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, Unbounded

from envs import gym_common
from envs.buzzwire.features import FEATURE_DIM
from envs.buzzwire.task import BuzzConfig, BuzzTask
from envs.buzzwire.wires import TRAIN_SEEDS
from envs.task_env import TaskEnv

PRIVILEGED = ("position", "heading", "progress", "geodesic_distance", "expert_action", "wire_id")
_FLAGS = ("hit", "success")


def _wire_count(task: BuzzTask) -> int:
    return TRAIN_SEEDS[1] + 1 if task.training else len(task.wires)


class BuzzWireEnv(gym_common.LabelledEnv):
    """The buzz wire as a Gymnasium environment.

    Args:
        render_mode: None or ``"rgb_array"`` (``render()``: the top-down picture).
        privileged_obs: also put :data:`PRIVILEGED` in the observation (always in ``info``).
        obs_keys: the observation's keys (None: all it has); one key gives its plain space.
        view_for: an outside network the view must fit (``"NatureCNN"``), else ValueError.
        **options: fields of :class:`envs.buzzwire.task.BuzzConfig`.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(self, render_mode: str | None = None, privileged_obs: bool = False,
                 obs_keys=None, view_for: str | None = None, **options):
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode={render_mode!r} is unsupported; use 'rgb_array' or None")
        self.render_mode, self.privileged_obs = render_mode, bool(privileged_obs)
        self.config = BuzzConfig.from_kwargs(**options)
        if not (self.config.pixels or self.config.features_obs or self.privileged_obs):
            raise ValueError("pixels=False leaves nothing to observe; set features_obs=True")
        self.task = BuzzTask(self.config)
        available = self._observation_space()
        if "pixels" in available.spaces:
            gym_common.check_view(available["pixels"].shape, view_for,
                                  "render a larger view (image_size=(H, W))")
        self.obs_keys = gym_common.observation_keys(available, obs_keys, PRIVILEGED)
        self.observation_space = gym_common.observation_space(available, self.obs_keys)
        self.action_space = spaces.Discrete(self.task.num_actions)

    def _observation_space(self) -> spaces.Dict:
        obs, box = {}, lambda lo, hi, shape: spaces.Box(lo, hi, shape, np.float32)
        if self.config.pixels:
            obs["pixels"] = spaces.Box(0, 255, (*self.config.image_size, 3), np.uint8)
        if self.config.features_obs:
            obs["features"] = box(0.0, 1.0, (FEATURE_DIM,))
        if self.privileged_obs:
            obs.update(position=box(-np.inf, np.inf, (2,)), heading=box(-math.pi, math.pi, (1,)),
                       progress=box(0.0, np.inf, (1,)),
                       geodesic_distance=box(0.0, np.inf, (1,)),
                       expert_action=spaces.Discrete(self.task.num_actions),
                       wire_id=spaces.Discrete(_wire_count(self.task)))
        return spaces.Dict(obs)

    def _split(self, full: dict, info: dict):
        info.update({key: full[key] for key in PRIVILEGED})
        self._label = int(full["expert_action"])
        return gym_common.observation(full, self.obs_keys), info

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if options and options.get("layout") is not None and self.task.training:
            raise ValueError(f"reset(options={options!r}): suite {self.config.suite!r} draws a "
                             "new wire every episode; choose a wire of a fixed suite (e.g. "
                             "suite='wire-sine-50')")
        wire = gym_common.reset_layout(options, [w.name for w in self.task.wires]
                                       ) if options else None
        if seed is not None:
            self.task.seed(seed)
        full = self.task.reset(wire)
        return self._split(full, {"wire_name": self.task.wire.name})

    def step(self, action):
        full, reward, terminated, truncated, info = self.task.step(int(action))
        obs, info = self._split(full, info)
        return obs, reward, terminated, truncated, info

    def render(self):
        """The top-down picture of the wire and the loop, as RGB."""
        return self.task.render_top_down()


class BuzzWireTorchEnv(TaskEnv):
    """The buzz wire as a TorchRL environment (batch size ``[]``).

    Args:
        seed: seed of the env's generator (wires); None for a random one.
        device: torch device of the returned tensors.
        **options: fields of :class:`envs.buzzwire.task.BuzzConfig`.
    """

    flags = _FLAGS

    def __init__(self, seed: int | None = None, device="cpu", **options):
        super().__init__(device=device, batch_size=torch.Size([]))
        self.config = BuzzConfig.from_kwargs(**options)
        self.task = BuzzTask(self.config, seed=seed)
        flag = lambda: Categorical(2, shape=(1,), dtype=torch.bool)
        n = self.task.num_actions
        obs = Composite(
            features=Bounded(0.0, 1.0, (FEATURE_DIM,), dtype=torch.float32),
            position=Unbounded((2,), dtype=torch.float32),
            heading=Bounded(-math.pi, math.pi, (1,), dtype=torch.float32),
            progress=Unbounded((1,), dtype=torch.float32),
            geodesic_distance=Unbounded((1,), dtype=torch.float32),
            expert_action=Categorical(n, shape=(), dtype=torch.int64),
            wire_id=Categorical(_wire_count(self.task), shape=(), dtype=torch.int64),
            **{name: flag() for name in _FLAGS})
        if self.config.pixels:
            obs["pixels"] = Bounded(0, 255, (*self.config.image_size, 3), dtype=torch.uint8)
        self.observation_spec = obs
        self.full_action_spec = Composite(action=Categorical(n, shape=(), dtype=torch.int64))
        self.reward_spec = Unbounded((1,), dtype=torch.float32)
        self.full_done_spec = Composite(done=flag(), terminated=flag(), truncated=flag())

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        obs, reward, terminated, truncated, info = self.task.step(int(tensordict.get("action")))
        return self._result(obs, reward, terminated, truncated, info)

    def select_layout(self, index: int | None) -> None:
        """Drive wire ``index`` of the suite from the next reset on (the evaluation's hook,
        as :meth:`envs.torchrl_env.NavTorchEnv.select_layout`)."""
        self.task.select_layout(index)

    def render_top_down(self, size: int = 320) -> np.ndarray:
        """Top-down RGB picture of the wire and the loop."""
        return self.task.render_top_down(size)
