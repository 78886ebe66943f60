"""Networks shared by the losses and the collectors.

- :mod:`losses.networks.reactive`: the seed-000 CNN (imitation policy) and a Q-network on its trunk.
- :mod:`losses.networks.wire`: seed 002's FENet and the DQN on its four one-hot features.
- :mod:`losses.networks.siamese`: seed 001's target-conditioned siamese network and its
  random-walk baseline (:class:`UniformPolicyNet`).
- :mod:`losses.networks.navigation`: NavA3C+D1D2 (two LSTMs, policy/value and depth heads)
  and the maze DQN on its encoder (:class:`NavQNet`).
"""
from losses.networks.wire import (FENet, FeatureQNet, PixelQNet, make_feature_q_network,
                                  make_pixel_q_network)
from losses.networks.navigation import (NavModules, NavNetConfig, NavQNet, make_nav_a3c_d1d2,
                                        make_nav_q_network)
from losses.networks.siamese import SiameseTargetNet, UniformPolicyNet
from losses.networks.reactive import (
    Seed000Head,
    Seed000Net,
    Seed000Trunk,
    last_kernel,
    make_q_network,
    make_seed000_policy,
)

__all__ = [
    "FENet",
    "FeatureQNet",
    "make_feature_q_network",
    "make_pixel_q_network",
    "PixelQNet",
    "NavModules",
    "NavNetConfig",
    "NavQNet",
    "Seed000Head",
    "Seed000Net",
    "Seed000Trunk",
    "SiameseTargetNet",
    "UniformPolicyNet",
    "last_kernel",
    "make_nav_a3c_d1d2",
    "make_nav_q_network",
    "make_q_network",
    "make_seed000_policy",
]
