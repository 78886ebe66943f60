"""TorchRL interface: :func:`make_env` returns an ``EnvBase`` usable by TorchRL collectors.

Keys (root): ``pixels`` uint8 (H, W, 3); ``depth`` float32 (H, W) metres (``depth=True``);
``position`` float32 (2,); ``heading`` float32 (1,); ``velocity`` float32 (3,) body frame
(forward, lateral, yaw rate); ``geodesic_distance`` float32 (1,); ``expert_action`` int64 ()
(pi_t's label); ``geodesic_action`` int64 (); ``layout_id`` int64 (); ``success``, ``death``,
``collision`` bool (1,); ``world="target"`` (seed 001, :mod:`envs.targets`) adds ``target``
uint8 (H, W, 3), ``scene_id`` and ``target_kind`` int64 (). Action: ``action`` int64 () in {0 forward, 1 reverse, 2 turn left,
3 turn right}; with ``speed_action=True`` also ``speed`` float32 (1,) in [0, 1].
``reward`` float32 (1,); ``done``/``terminated``/``truncated`` bool (1,).

Unlike the Gymnasium env (:mod:`envs.gym_env`, which returns them in ``info``), this env keeps
the privileged keys in its observation: the pipeline's labels, write filters and evaluation read
them, and every policy reads only its own ``in_keys``.
"""

from __future__ import annotations

import math
import operator

import numpy as np
import torch
from tensordict import TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from envs.task_env import TaskEnv

from envs.actions import NUM_ACTIONS
from envs.core import NavConfig, renamed_world
from envs.target_task import make_task
from envs.world import TARGET_KINDS

_FLAGS = ("success", "death", "collision")


class NavTorchEnv(TaskEnv):
    """A mindagger maze as a TorchRL environment (batch size ``[]``).

    Args:
        seed: seed of the env's generator (layouts, textures, spawns); None for a random one.
        device: torch device of the returned tensors.
        **options: fields of :class:`envs.core.NavConfig`.
    """

    flags = _FLAGS

    def __init__(self, seed: int | None = None, device="cpu", **options):
        super().__init__(device=device, batch_size=torch.Size([]))
        self.config = NavConfig.from_kwargs(**options)
        self.task = make_task(self.config, seed=seed)
        self._make_specs()

    def _make_specs(self) -> None:
        shapes = self.task.observation_shapes
        flag = lambda: Categorical(2, shape=(1,), dtype=torch.bool)
        obs = Composite(
            pixels=Bounded(0, 255, shapes["pixels"], dtype=torch.uint8),
            position=Unbounded((2,), dtype=torch.float32),
            heading=Bounded(-math.pi, math.pi, (1,), dtype=torch.float32),
            velocity=Unbounded((3,), dtype=torch.float32),
            geodesic_distance=Unbounded((1,), dtype=torch.float32),
            expert_action=Categorical(NUM_ACTIONS, shape=(), dtype=torch.int64),
            geodesic_action=Categorical(NUM_ACTIONS, shape=(), dtype=torch.int64),
            layout_id=Categorical(len(self.task.layouts), shape=(), dtype=torch.int64),
            **{name: flag() for name in _FLAGS})
        if "depth" in shapes:
            obs["depth"] = Unbounded(shapes["depth"], dtype=torch.float32)
        if "target" in shapes:  # world 'target' (seed 001)
            obs["target"] = Bounded(0, 255, shapes["target"], dtype=torch.uint8)
            obs["scene_id"] = Categorical(len(self.task.scenes), shape=(), dtype=torch.int64)
            obs["target_kind"] = Categorical(len(TARGET_KINDS), shape=(), dtype=torch.int64)
        self.observation_spec = obs
        actions = Composite(action=Categorical(NUM_ACTIONS, shape=(), dtype=torch.int64))
        if self.config.speed_action:
            actions["speed"] = Bounded(0.0, 1.0, (1,), dtype=torch.float32)
        self.full_action_spec = actions
        self.reward_spec = Unbounded((1,), dtype=torch.float32)
        self.full_done_spec = Composite(done=flag(), terminated=flag(), truncated=flag())

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        speed = tensordict.get("speed", None)
        speed = float(speed.reshape(-1)[0]) if speed is not None else 1.0
        obs, reward, terminated, truncated, info = self.task.step(
            int(tensordict.get("action")), speed)
        return self._result(obs, reward, terminated, truncated, info)

    def select_layout(self, index: int | None) -> None:
        """Fix the layout of the next resets to ``index`` (into ``task.layouts``); ``None``
        draws a random layout at every reset again (the ``layout`` option of NavConfig)."""
        count = len(self.task.layouts)
        if index is not None:
            if isinstance(index, bool):
                raise TypeError(f"layout index must be an int or None, got {index!r}")
            try:
                index = operator.index(index)
            except TypeError:
                raise TypeError(f"layout index must be an int or None, got {index!r}") from None
            if not 0 <= index < count:
                raise ValueError(f"layout index {index} is out of range: this env's suite has "
                                 f"{count} layouts (0..{count - 1}); pass None for random ones")
        self.task.config.layout = index

    def render_top_down(self, size: int = 320) -> np.ndarray:
        """Top-down RGB picture of the current world."""
        return self.task.render_top_down(size)


def make_env(seed: int | None = None, device="cpu", **options) -> EnvBase:
    """Build a TorchRL env; ``options`` are :class:`envs.core.NavConfig` fields, e.g.
    ``make_env(world="course", suite="course-train", image_size=(60, 80), textures="random")``.
    ``world="buzzwire"`` builds seed 002's buzz wire instead (options: the fields of
    :class:`envs.buzzwire.task.BuzzConfig`, e.g. ``suite="wire-sine-50"``).
    ``family=`` is the old name of ``world=`` (a DeprecationWarning; it goes in 0.3.0).
    """
    options = renamed_world(options)
    if "algo" in options:
        raise TypeError(f"make_env(algo={options['algo']!r}): an algorithm preset's world is "
                        f"pipeline.make_env({options['algo']!r}, seed=..., **overrides) (envs "
                        "knows the worlds, not the presets)")
    if options.get("world") == "buzzwire":
        from envs.buzzwire.interfaces import BuzzWireTorchEnv
        options.pop("world")
        return BuzzWireTorchEnv(seed=seed, device=device, **options)
    return NavTorchEnv(seed=seed, device=device, **options)
