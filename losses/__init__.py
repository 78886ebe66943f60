"""mindagger `losses` package: TorchRL loss modules and the networks they train.

- :class:`NLLLoss` — seed 000's imitation loss (``loss_nll`` + ``accuracy``).
- :func:`make_dqn_loss`, :func:`make_target_updater`, :func:`make_egreedy_policy` — DQN (seed 002).
- :class:`PPODepthLoss`, :class:`A2CDepthLoss` — NavA3C+D1D2 with depth auxiliaries (seed 003).
- :mod:`losses.networks` — seed-000 CNN, Q-networks, NavA3C+D1D2.
- :func:`depth_to_bins` — metric depth -> coarse depth classes; :class:`PrevActionReward` — env transform.
"""
from losses.actor_critic import A2CDepthLoss, ActorCriticDepthLoss, PPODepthLoss
from losses.depth import DepthAuxiliary, DepthBinning, depth_to_bins
from losses.dqn import FrozenTargetDQNLoss, make_dqn_loss, make_egreedy_policy, make_target_updater
from losses.networks import (
    FENet,
    NavModules,
    NavNetConfig,
    Seed000Net,
    Seed000Trunk,
    make_feature_q_network,
    make_pixel_q_network,
    make_nav_a3c_d1d2,
    make_nav_q_network,
    make_q_network,
    make_seed000_policy,
)
from losses.nll import NLLLoss
from losses.transforms import Compass, PrevActionReward, WireObservation

__all__ = [
    "FENet",
    "make_feature_q_network",
    "make_pixel_q_network",
    "A2CDepthLoss",
    "ActorCriticDepthLoss",
    "DepthAuxiliary",
    "DepthBinning",
    "FrozenTargetDQNLoss",
    "NLLLoss",
    "NavModules",
    "NavNetConfig",
    "PPODepthLoss",
    "PrevActionReward",
    "WireObservation",
    "Compass",
    "Seed000Net",
    "Seed000Trunk",
    "depth_to_bins",
    "make_dqn_loss",
    "make_egreedy_policy",
    "make_nav_a3c_d1d2",
    "make_nav_q_network",
    "make_q_network",
    "make_seed000_policy",
    "make_target_updater",
]
