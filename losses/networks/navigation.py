"""NavA3C+D1D2 (Mirowski et al. 2017; seed 003 §3.2 "a3cNav"): conv encoder, two LSTMs,
policy / value heads and two depth-prediction heads.

Data flow (TensorDict keys in quotes; shapes per sample)::

    "pixels" (H, W, 3) uint8 -> Conv 8x8/4 (16) -> ReLU -> Conv 4x4/2 (32) -> ReLU
        -> "conv_features" (32*h*w) -> Linear(256) -> ReLU -> "features" (256)
    D1: "conv_features" -> Linear(128) -> ReLU -> Linear(Hd*Wd*K) -> "depth1_logits" (Hd, Wd, K)
    LSTM 1 (64):  ["features", "prev_reward" (1)]                        -> "lstm1_out"
    LSTM 2 (256): ["lstm1_out", "features", one_hot("prev_action"), "velocity" (3)] -> "lstm2_out"
    heads: "lstm2_out" -> "logits" (num_actions), "state_value" (1)
    D2: "lstm2_out" -> Linear(128) -> ReLU -> Linear(Hd*Wd*K) -> "depth2_logits" (Hd, Wd, K)

Recurrence uses TorchRL :class:`~torchrl.modules.LSTMModule` with hidden-state keys
``"lstm1_h"``, ``"lstm1_c"``, ``"lstm2_h"``, ``"lstm2_c"`` (written to ``("next", ...)``) and the
``"is_init"`` marker of :class:`~torchrl.envs.InitTracker`. By default the modules run one step
at a time (collection); inside ``with torchrl.modules.set_recurrent_mode(True):`` they take
``[*B, T]`` sequences (training), splitting at ``is_init`` so episodes never leak state.

``"prev_action"`` is int64 with ``-1`` meaning "no previous action" (encoded as an all-zero
one-hot); ``"prev_reward"`` is float32 ``(1,)``. :class:`losses.transforms.PrevActionReward`
writes both on the environment side.
"""
from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict.nn import TensorDictModule, TensorDictSequential
from torch import nn
from torchrl.data import Categorical as CategoricalSpec
from torchrl.envs import Transform
from torchrl.modules import LSTMModule, ProbabilisticActor
from torchrl.modules.utils import get_primers_from_module

from losses.networks.pixels import check_layout, conv_out, pixels_to_nchw, restore_batch


@dataclass
class NavNetConfig:
    """Options of :func:`make_nav_a3c_d1d2` (defaults follow Mirowski et al. 2017)."""

    in_hw: tuple[int, int] = (60, 160)
    """Frame size (H, W); both sides must be at least 20 for the two convolutions."""
    num_actions: int = 4
    """Discrete actions (forward, reverse, turn left, turn right)."""
    feature_dim: int = 256
    """Width of the fully connected layer after the convolutions."""
    lstm1_hidden: int = 64
    """Hidden size of LSTM 1 (features + previous reward)."""
    lstm2_hidden: int = 256
    """Hidden size of LSTM 2 (LSTM 1 + features + previous action + velocity)."""
    velocity_dim: int = 3
    """Size of the "velocity" observation (forward, lateral, yaw rate in the body frame)."""
    depth_hw: tuple[int, int] = (4, 16)
    """Coarse depth map predicted by D1 and D2 (rows, columns)."""
    depth_bins: int = 8
    """Depth classes per coarse pixel (see :func:`losses.depth.depth_to_bins`)."""
    depth_hidden: int = 128
    """Hidden width of each depth head."""
    pixels_layout: str = "channels_last"
    """"channels_last" (env output) or "channels_first"."""
    pixels_key: str = "pixels"
    """Observation entry holding the RGB frame."""


class NavEncoder(nn.Module):
    """pixels -> (flattened conv features, 256-d features)."""

    def __init__(self, cfg: NavNetConfig) -> None:
        super().__init__()
        h, w = cfg.in_hw
        if min(h, w) < 20:
            raise ValueError(f"NavEncoder needs frames of at least 20x20, got in_hw={cfg.in_hw}.")
        self.in_hw = (int(h), int(w))
        self.pixels_layout = check_layout(cfg.pixels_layout)
        self.convs = nn.Sequential(
            nn.Conv2d(3, 16, 8, stride=4), nn.ReLU(), nn.Conv2d(16, 32, 4, stride=2), nn.ReLU()
        )
        oh, ow = (conv_out(conv_out(n, 8, 4), 4, 2) for n in self.in_hw)
        self.conv_dim = 32 * oh * ow
        self.fc = nn.Sequential(nn.Linear(self.conv_dim, cfg.feature_dim), nn.ReLU())

    def forward(self, pixels: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        frames, batch_shape = pixels_to_nchw(pixels, self.pixels_layout, self.in_hw)
        conv = self.convs(frames).flatten(1)
        return restore_batch(conv, batch_shape), restore_batch(self.fc(conv), batch_shape)


class DepthHead(nn.Module):
    """features -> depth logits shaped ``(*B, Hd, Wd, K)`` (classes last)."""

    def __init__(self, in_features: int, depth_hw: tuple[int, int], bins: int, hidden: int) -> None:
        super().__init__()
        self.out_shape = (int(depth_hw[0]), int(depth_hw[1]), int(bins))
        out = self.out_shape[0] * self.out_shape[1] * self.out_shape[2]
        self.mlp = nn.Sequential(nn.Linear(in_features, hidden), nn.ReLU(), nn.Linear(hidden, out))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.mlp(x).unflatten(-1, self.out_shape)


class Lstm1Input(nn.Module):
    """Concatenate the visual features with the previous reward (*B, 1)."""

    def forward(self, features: torch.Tensor, prev_reward: torch.Tensor) -> torch.Tensor:
        return torch.cat([features, prev_reward.to(features.dtype)], -1)


class Lstm2Input(nn.Module):
    """Concatenate LSTM 1's output, the features, one_hot(prev_action) and the velocity."""

    def __init__(self, num_actions: int) -> None:
        super().__init__()
        self.num_actions = num_actions

    def forward(self, lstm1_out, features, prev_action, velocity) -> torch.Tensor:
        if prev_action.shape == features.shape[:-1] + (1,):
            prev_action = prev_action.squeeze(-1)
        if prev_action.shape != features.shape[:-1]:
            raise ValueError(
                f"prev_action must be int64 shaped like the batch {tuple(features.shape[:-1])}, "
                f"got {tuple(prev_action.shape)}."
            )
        valid = prev_action >= 0
        one_hot = nn.functional.one_hot(prev_action.clamp_min(0).long(), self.num_actions)
        one_hot = one_hot.to(features.dtype) * valid.unsqueeze(-1).to(features.dtype)
        return torch.cat([lstm1_out, features, one_hot, velocity.to(features.dtype)], -1)


class PolicyValueHeads(nn.Module):
    """LSTM 2's output -> (policy logits, state value)."""

    def __init__(self, in_features: int, num_actions: int) -> None:
        super().__init__()
        self.policy = nn.Linear(in_features, num_actions)
        self.value = nn.Linear(in_features, 1)

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return self.policy(x), self.value(x)


@dataclass
class NavModules:
    """What :func:`make_nav_a3c_d1d2` returns; all fields share one set of parameters."""

    network: TensorDictSequential
    """Everything: writes "logits", "state_value", "depth1_logits", "depth2_logits" (training)."""
    core: TensorDictSequential
    """The same without the depth heads: "logits" and "state_value" (collection, GAE)."""
    policy: ProbabilisticActor
    """``core`` + a Categorical over "logits" writing "action" (int64) and "action_log_prob"."""
    config: NavNetConfig

    def make_primers(self) -> Transform:
        """A Compose of TensorDictPrimers for the four hidden states: append it to the env
        (with :class:`~torchrl.envs.InitTracker` and :class:`losses.transforms.PrevActionReward`)."""
        return get_primers_from_module(self.core)


def _lstm(name: str, in_key: str, input_size: int, hidden: int) -> LSTMModule:
    return LSTMModule(
        input_size=input_size,
        hidden_size=hidden,
        in_keys=[in_key, f"{name}_h", f"{name}_c"],
        out_keys=[f"{name}_out", ("next", f"{name}_h"), ("next", f"{name}_c")],
    )


def make_nav_a3c_d1d2(config: NavNetConfig | None = None, **overrides) -> NavModules:
    """Build the NavA3C+D1D2 network of seed 003 (a3cNav / appoNav) as TensorDict modules.

    ``overrides`` replace fields of ``config`` (e.g. ``in_hw=(32, 32)``).
    """
    cfg = NavNetConfig(**{**(vars(config) if config else {}), **overrides})
    encoder = NavEncoder(cfg)
    enc = TensorDictModule(encoder, in_keys=[cfg.pixels_key], out_keys=["conv_features", "features"])
    d1 = TensorDictModule(
        DepthHead(encoder.conv_dim, cfg.depth_hw, cfg.depth_bins, cfg.depth_hidden),
        in_keys=["conv_features"], out_keys=["depth1_logits"],
    )
    in1 = TensorDictModule(Lstm1Input(), in_keys=["features", "prev_reward"], out_keys=["lstm1_in"])
    lstm1 = _lstm("lstm1", "lstm1_in", cfg.feature_dim + 1, cfg.lstm1_hidden)
    in2 = TensorDictModule(
        Lstm2Input(cfg.num_actions),
        in_keys=["lstm1_out", "features", "prev_action", "velocity"], out_keys=["lstm2_in"],
    )
    size2 = cfg.lstm1_hidden + cfg.feature_dim + cfg.num_actions + cfg.velocity_dim
    lstm2 = _lstm("lstm2", "lstm2_in", size2, cfg.lstm2_hidden)
    heads = TensorDictModule(
        PolicyValueHeads(cfg.lstm2_hidden, cfg.num_actions),
        in_keys=["lstm2_out"], out_keys=["logits", "state_value"],
    )
    d2 = TensorDictModule(
        DepthHead(cfg.lstm2_hidden, cfg.depth_hw, cfg.depth_bins, cfg.depth_hidden),
        in_keys=["lstm2_out"], out_keys=["depth2_logits"],
    )
    core = TensorDictSequential(enc, in1, lstm1, in2, lstm2, heads)
    network = TensorDictSequential(enc, d1, in1, lstm1, in2, lstm2, heads, d2)
    policy = ProbabilisticActor(
        core,
        in_keys=["logits"],
        out_keys=["action"],
        distribution_class=torch.distributions.Categorical,
        spec=CategoricalSpec(cfg.num_actions),
        return_log_prob=True,
    )
    return NavModules(network=network, core=core, policy=policy, config=cfg)


class NavQNet(nn.Module):
    """pixels -> Q-values: NavA3C's encoder (Mnih et al. 2013's DQN: Conv 8x8/4 (16), Conv
    4x4/2 (32), Linear 256) and a linear Q head; no recurrence, no depth heads."""

    def __init__(self, in_hw=(48, 64), num_actions: int = 4, feature_dim: int = 256) -> None:
        super().__init__()
        self.encoder = NavEncoder(NavNetConfig(in_hw=tuple(in_hw), feature_dim=feature_dim))
        self.head = nn.Linear(feature_dim, int(num_actions))

    def forward(self, pixels: torch.Tensor) -> torch.Tensor:
        return self.head(self.encoder(pixels)[1])


def make_nav_q_network(in_hw=(48, 64), num_actions: int = 4, *, in_key: str = "pixels"):
    """:class:`NavQNet` as a TorchRL ``QValueActor`` (``action_value``, ``chosen_action_value``
    and the greedy ``action``)."""
    from torchrl.modules import QValueActor

    return QValueActor(NavQNet(in_hw, num_actions), in_keys=[in_key],
                       spec=CategoricalSpec(int(num_actions)), action_space="categorical")
