"""Env-side transforms: the recurrent navigation network's extra inputs (:class:`PrevActionReward`),
the reactive network's heading sensor (:class:`Compass`) and the buzz-wire DQN's observation
conditions (:class:`WireObservation`).

TorchRL 0.14.1 ships no transform that exposes the previous action and reward as
observations, so :class:`PrevActionReward` does it. Keys written (root and ``"next"``):

- ``"prev_action"`` int64, shape ``batch`` (like ``"action"``): the action that led to this
  observation, ``-1`` right after a reset (encoded by the network as an all-zero one-hot).
- ``"prev_reward"`` float32, shape ``batch + (1,)``: the reward received with this
  observation, ``0`` right after a reset.

Use with the network's primers and :class:`~torchrl.envs.InitTracker`::

    env = TransformedEnv(base_env, Compose(InitTracker(), PrevActionReward(), nav.make_primers()))
"""
from __future__ import annotations

import numpy as np
import torch
from tensordict import TensorDictBase
from torchrl.data import Bounded, Composite, Unbounded
from torchrl.envs import Transform

from envs.sensors import compass_reading  # noqa: F401  (what Compass writes; re-exported)


class PrevActionReward(Transform):
    """Write ``prev_action`` / ``prev_reward`` observations (see the module docstring).

    Args:
        num_actions: size of the categorical action space (bounds the spec: -1 .. n-1).
        action_key: the env's action entry (int64, categorical encoding).
        reward_key: the env's reward entry.
        prev_action_key: output entry for the previous action.
        prev_reward_key: output entry for the previous reward.
    """

    def __init__(
        self,
        num_actions: int = 4,
        *,
        action_key: str = "action",
        reward_key: str = "reward",
        prev_action_key: str = "prev_action",
        prev_reward_key: str = "prev_reward",
    ) -> None:
        super().__init__(in_keys=[], out_keys=[prev_action_key, prev_reward_key])
        self.num_actions = num_actions
        self.action_key, self.reward_key = action_key, reward_key
        self.prev_action_key, self.prev_reward_key = prev_action_key, prev_reward_key

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        action = tensordict.get(self.action_key, None)
        if action is None or action.is_floating_point():
            raise ValueError(
                f"PrevActionReward needs an integer (categorical) action at {self.action_key!r}; "
                "one-hot or continuous actions are not supported."
            )
        if action.shape[-1:] == (1,) and action.ndim > len(tensordict.batch_size):
            action = action.squeeze(-1)
        next_tensordict.set(self.prev_action_key, action.long().clone())
        next_tensordict.set(self.prev_reward_key, next_tensordict.get(self.reward_key).float().clone())
        return next_tensordict

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        shape = tensordict_reset.batch_size
        device = tensordict_reset.device
        prev_action = torch.full(shape, -1, dtype=torch.int64, device=device)
        prev_reward = torch.zeros(*shape, 1, dtype=torch.float32, device=device)
        reset = tensordict.get("_reset", None) if tensordict is not None else None
        if reset is not None and self.prev_action_key in tensordict.keys():
            mask = reset.reshape(shape)
            prev_action = torch.where(mask, prev_action, tensordict.get(self.prev_action_key))
            prev_reward = torch.where(mask.unsqueeze(-1), prev_reward, tensordict.get(self.prev_reward_key))
        tensordict_reset.set(self.prev_action_key, prev_action)
        tensordict_reset.set(self.prev_reward_key, prev_reward)
        return tensordict_reset

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        shape = observation_spec.shape
        device = observation_spec.device
        observation_spec[self.prev_action_key] = Bounded(
            -1, self.num_actions - 1, shape=shape, dtype=torch.int64, device=device
        )
        observation_spec[self.prev_reward_key] = Unbounded(shape=(*shape, 1), dtype=torch.float32, device=device)
        return observation_spec


class Compass(Transform):
    """A heading sensor: ``"compass"`` float32 ``(..., 2)`` = (cos, sin) of the world heading.

    The mazes' ``"heading"`` is a privileged entry (the Gymnasium env hides it); this transform
    turns it into what a robot's compass (or IMU heading) reads, so a network may take it as an
    input (``net.compass``). The view alone does not say which way a doorway leads: the same
    doorway seen from either side looks alike, and the courses run from the west (spawn) to the
    east (goal). Under the left-right mirror of :func:`pipeline.build.augment.mirror_half` (a world
    reflected about the east-west axis) the heading becomes its negative, so the sine flips.

    Args:
        in_key: the heading entry (radians, shape ``(..., 1)``).
        out_key: the compass entry written on reset and on every step.
    """

    def __init__(self, in_key: str = "heading", out_key: str = "compass") -> None:
        super().__init__(in_keys=[in_key], out_keys=[out_key])

    def _apply_transform(self, heading: torch.Tensor) -> torch.Tensor:
        return compass_reading(heading)

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        return self._call(tensordict_reset)

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        heading = observation_spec[self.in_keys[0]]
        observation_spec[self.out_keys[0]] = Bounded(
            -1.0, 1.0, shape=(*heading.shape[:-1], 2), dtype=torch.float32, device=heading.device)
        return observation_spec


class WireObservation(Transform):
    """What the buzz-wire DQN observes under seed 002's conditions (env-side transform).

    In order, on every reset and step: blur the camera image ``pixels`` (Gaussian, then motion
    blur along the loop's ``heading``; :func:`envs.buzzwire.noise.blur`), replace ``features``
    by FENet's estimate from the (blurred) image, then apply the feature-noise profile
    (:func:`envs.buzzwire.noise.perturb_features`). The noise draws from torch's global RNG, so
    a seeded evaluation episode repeats.

    Args:
        fenet: a trained :class:`~losses.networks.FENet` (None: keep the env's ``features``).
        noise: apply the feature-noise profile.
        gaussian_blur, motion_blur: kernel sizes in pixels of a 256-pixel-wide view (0: off).
    """

    def __init__(self, fenet=None, *, noise: bool = False, gaussian_blur: int = 0,
                 motion_blur: int = 0) -> None:
        super().__init__(in_keys=["pixels", "features"], out_keys=["pixels", "features"])
        self.fenet = fenet.eval() if fenet is not None else None
        self.noise, self.gaussian, self.motion = bool(noise), int(gaussian_blur), int(motion_blur)

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        from envs.buzzwire.noise import blur, perturb_features

        if (self.gaussian or self.motion or self.fenet is not None) and \
                "pixels" not in next_tensordict.keys():
            raise ValueError("WireObservation needs the camera image: build the env with "
                             "pixels=True")
        if self.gaussian or self.motion:
            pixels = next_tensordict.get("pixels")
            heading = next_tensordict.get("heading").reshape(-1)
            flat = pixels.reshape(-1, *pixels.shape[-3:]).numpy()
            blurred = [blur(image, self.gaussian, self.motion, float(angle))
                       for image, angle in zip(flat, heading.expand(len(flat)))]
            next_tensordict.set("pixels", torch.from_numpy(np.stack(blurred)).reshape(
                pixels.shape))
        if self.fenet is not None:
            next_tensordict.set("features", self.fenet.predict(next_tensordict.get("pixels")))
        if self.noise:
            features = next_tensordict.get("features")
            rng = np.random.default_rng(int(torch.randint(2**62, ())))
            next_tensordict.set("features", torch.from_numpy(
                perturb_features(features.numpy(), rng)).to(features.dtype))
        return next_tensordict

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase):
        return self._call(tensordict_reset)
