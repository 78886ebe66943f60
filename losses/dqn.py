"""DQN on the seed-000 trunk (seed 002 §2.2.1 and §4.2): TD loss, target updates, epsilon-greedy.

Factories around TorchRL: :func:`make_dqn_loss` (a :class:`~torchrl.objectives.DQNLoss`,
optionally double DQN, discount ``gamma`` = 0.4 as in seed 002), :func:`make_target_updater`
(:class:`~torchrl.objectives.HardUpdate` every N optimiser steps, or
:class:`~torchrl.objectives.SoftUpdate` with Polyak ``tau``) and :func:`make_egreedy_policy`
(:class:`~torchrl.modules.EGreedyModule`, epsilon decayed linearly 1.0 -> 1e-4).

Training loop sketch::

    qnet = make_q_network(in_hw=(60, 160))
    loss = make_dqn_loss(qnet, gamma=0.4, double_dqn=True)
    updater = make_target_updater(loss, mode="hard", interval=100)
    policy = make_egreedy_policy(qnet, annealing_num_steps=100_000)   # for the collector
    for batch in replay:                      # TensorDicts with ("next", ...) entries
        loss(batch)["loss"].backward(); optim.step(); optim.zero_grad(); updater.step()
        policy[-1].step(frames_collected)     # epsilon decay
"""
from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictSequential, dispatch
from torchrl.data import Categorical
from torchrl.modules import EGreedyModule, QValueActor
from torchrl.objectives import DQNLoss, HardUpdate, SoftUpdate
from torchrl.objectives.utils import TargetNetUpdater

TARGET_UPDATES = ("hard", "soft")


class FrozenTargetDQNLoss(DQNLoss):
    """:class:`~torchrl.objectives.DQNLoss` whose target network is frozen between updates.

    With batch-norm layers (the seed-000 trunk has them) TorchRL's DQNLoss runs the target
    parameters in training mode, which updates the target's running statistics in place
    on every call. This subclass restores the target buffers after each forward, so the
    target network changes only through its updater (:func:`make_target_updater`), whose
    hard/soft updates carry the buffers along with the parameters (TorchRL's updaters copy
    parameters only). The arguments are those of DQNLoss.
    """

    def _target_buffer_keys(self) -> list[tuple[str, ...]]:
        keys = self.__dict__.get("_frozen_buffer_keys")
        if keys is None:
            names = {tuple(name.split(".")) for name, _ in self.value_network.named_buffers()}
            target = self.target_value_network_params
            keys = [k for k in target.keys(True, True) if k in names] if self.delay_value else []
            self.__dict__["_frozen_buffer_keys"] = keys
        return keys

    @dispatch
    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        keys = self._target_buffer_keys()
        target = self.target_value_network_params if keys else None
        saved = [target.get(k).clone() for k in keys]
        out = super().forward(tensordict)
        with torch.no_grad():
            for key, value in zip(keys, saved):
                target.get(key).copy_(value)
        return out


class _BufferSync:
    """Mixin for TorchRL target updaters: also move the batch-norm buffers of the target."""

    def _sync_buffers(self, weight: float) -> None:
        loss = self.loss_module
        keys = loss._target_buffer_keys() if isinstance(loss, FrozenTargetDQNLoss) else []
        online, target = loss.value_network_params, loss.target_value_network_params
        with torch.no_grad():
            for key in keys:
                t, s = target.get(key), online.get(key)
                t.lerp_(s, weight) if t.is_floating_point() and weight < 1.0 else t.copy_(s)


class BufferSyncHardUpdate(_BufferSync, HardUpdate):
    """:class:`~torchrl.objectives.HardUpdate` that copies the buffers too."""

    def step(self) -> None:
        copying = self.counter == self.value_network_update_interval
        super().step()
        if copying:
            self._sync_buffers(1.0)


class BufferSyncSoftUpdate(_BufferSync, SoftUpdate):
    """:class:`~torchrl.objectives.SoftUpdate` that moves the float buffers too (ints are copied)."""

    def step(self) -> None:
        super().step()
        self._sync_buffers(1.0 - self.eps)


def make_dqn_loss(
    q_network: QValueActor,
    *,
    gamma: float = 0.4,
    double_dqn: bool = False,
    loss_function: str = "l2",
) -> FrozenTargetDQNLoss:
    """A TD(0) DQN loss with a target network.

    Args:
        q_network: e.g. :func:`losses.networks.make_q_network`; writes ``"action_value"``.
        gamma: discount factor (seed 002 used 0.4).
        double_dqn: pick the next action with the online network, value it with the target.
        loss_function: ``"l2"``, ``"l1"`` or ``"smooth_l1"`` on the TD error.

    Output: ``{"loss"}``; the squared TD error is written in place to the input's
    ``"td_error"`` (for a prioritised replay buffer).
    """
    if not 0.0 <= gamma <= 1.0:
        raise ValueError(f"gamma must be in [0, 1], got {gamma}.")
    loss = FrozenTargetDQNLoss(
        q_network, loss_function=loss_function, delay_value=True, double_dqn=double_dqn,
        action_space="categorical",
    )
    loss.make_value_estimator(gamma=gamma)
    return loss


def make_target_updater(
    loss: DQNLoss, *, mode: str = "hard", interval: int = 100, tau: float = 0.005
) -> TargetNetUpdater:
    """Target-network updater; call ``.step()`` after every optimiser step.

    Args:
        loss: the DQN loss holding the online and target parameters.
        mode: ``"hard"`` (copy every ``interval`` steps; seed 002: 100) or ``"soft"``
            (``target <- (1 - tau) * target + tau * online`` every step).
        interval: hard-update period in optimiser steps (>= 1).
        tau: soft-update rate in (0, 1].
    """
    if mode not in TARGET_UPDATES:
        raise ValueError(f"mode={mode!r}: use one of {TARGET_UPDATES}.")
    if mode == "hard":
        if interval < 1:
            raise ValueError(f"interval must be >= 1 optimiser step, got {interval}.")
        # TorchRL's HardUpdate copies on the (value_network_update_interval + 1)-th step().
        return BufferSyncHardUpdate(loss, value_network_update_interval=interval - 1)
    if not 0.0 < tau <= 1.0:
        raise ValueError(f"tau must be in (0, 1], got {tau}.")
    return BufferSyncSoftUpdate(loss, tau=tau)


def make_egreedy_policy(
    q_network: QValueActor,
    *,
    eps_init: float = 1.0,
    eps_end: float = 1e-4,
    annealing_num_steps: int = 100_000,
    num_actions: int | None = None,
    action_key: str = "action",
) -> TensorDictSequential:
    """``q_network`` followed by an :class:`~torchrl.modules.EGreedyModule`.

    Epsilon falls linearly from ``eps_init`` to ``eps_end`` over ``annealing_num_steps``
    calls-worth of ``policy[-1].step(frames)`` (seed 002: 1.0 -> 1e-4, linear).
    ``num_actions`` defaults to the size of the Q-network's action spec.
    """
    if not 0.0 <= eps_end <= eps_init <= 1.0:
        raise ValueError(f"need 0 <= eps_end <= eps_init <= 1, got {eps_init} -> {eps_end}.")
    if annealing_num_steps < 1:
        raise ValueError(f"annealing_num_steps must be >= 1, got {annealing_num_steps}.")
    if num_actions is None:
        num_actions = int(q_network.spec[action_key].space.n)
    egreedy = EGreedyModule(
        Categorical(num_actions), eps_init=float(eps_init), eps_end=float(eps_end),
        annealing_num_steps=annealing_num_steps, action_key=action_key,
    )
    return TensorDictSequential(q_network, egreedy)
