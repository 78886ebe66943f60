"""The reactive CNN of seed 000 (MinDagger, §4.1) and a Q-network on the same trunk.

Architecture for a ``3x60x160`` frame (the bottom half of a 120x160 view)::

    BatchNorm2d(3)                                  # spatial BN on the incoming frame
    5 x [Conv 5x5 stride 2 padding 2 -> BN -> ELU -> Dropout2d]
        channels 16-32-32-64-64, spatial 60x160 -> 30x80 -> 15x40 -> 8x20 -> 4x10 -> 2x5
    Conv 2x5 (no padding) -> BN -> ELU -> Dropout2d  # 64x2x5 -> 128x1x1
    flatten -> Linear(128, 64) -> ELU -> Linear(64, 4)

With ``compass=True`` (not seed 000: its network sees pixels only) the (cos, sin) of the
heading (:class:`losses.transforms.Compass`) joins the 128 features before the 64-unit layer:
``Linear(130, 64)``, 128 more parameters.

Padding rule: every 5x5 stride-2 convolution uses padding 2, so each one maps a length
``n`` to ``ceil(n / 2)`` and the five of them map ``(H, W)`` to ``(ceil(H/32), ceil(W/32))``.
The last convolution's kernel is exactly that remaining size, which reduces every feature
map to a single neuron as the paper prescribes: ``2x5`` for 60x160 (the paper's kernel),
``4x5`` for the full 120x160 view, ``1x1`` for 32x32, ``1x2`` for 30x40.

Parameter count for 60x160 input and 4 actions: **284,650** trainable parameters
(convolutions 275,456 with biases, batch-norm affine 678, fully connected 8,516); the
running statistics of the batch-norm layers are buffers, not parameters. The count does
not depend on the input size except through the last kernel (``64 * 128 * kh * kw``).

With ``input_norm="image"`` (not seed 000) each frame is first standardised on its own: every
channel less its mean over the frame, divided by its standard deviation (plus 0.05), before
the input batch norm. A floor or wall of an unseen colour then reaches the convolutions as the
same near-zero background a familiar one does; no parameters are added. It also takes away the
absolute colour that tells lava and water from the floor, so ``"batch"`` stays the default
(docs/results/decisions.md#input-norm).

Not fixed by the paper, so chosen here and documented as options: ELU after the 64-unit
layer too (footnote 2: "ELU in each layer"), spatial dropout after every convolution block
with probability ``dropout`` (default 0.1), convolution biases kept.
"""
from __future__ import annotations

import math

import torch
from tensordict.nn import TensorDictModule
from torch import nn
from torchrl.data import Categorical
from torchrl.modules import QValueActor

from losses.networks.pixels import check_layout, pixels_to_nchw, restore_batch

SEED000_CHANNELS = (16, 32, 32, 64, 64)
#: How the incoming frame is normalised: over the batch (seed 000) or each frame on its own too.
INPUT_NORMS = ("batch", "image")


class FrameStandardise(nn.Module):
    """Each frame (N, C, H, W) minus its per-channel mean, over its per-channel std + ``eps``."""

    def __init__(self, eps: float = 0.05) -> None:
        super().__init__()
        self.eps = float(eps)

    def forward(self, frames: torch.Tensor) -> torch.Tensor:
        mean, std = frames.mean((2, 3), keepdim=True), frames.std((2, 3), keepdim=True)
        return (frames - mean) / (std + self.eps)


def last_kernel(in_hw: tuple[int, int], num_convs: int = len(SEED000_CHANNELS)) -> tuple[int, int]:
    """Kernel of the final convolution: the spatial size left after the stride-2 convs."""
    h, w = in_hw
    if h < 1 or w < 1:
        raise ValueError(f"in_hw must be positive, got {in_hw}.")
    scale = 2**num_convs
    return math.ceil(h / scale), math.ceil(w / scale)


def _conv_block(c_in: int, c_out: int, kernel, stride: int, padding: int, dropout: float,
                batch_norm: bool = True):
    return [
        nn.Conv2d(c_in, c_out, kernel, stride=stride, padding=padding),
        nn.BatchNorm2d(c_out) if batch_norm else nn.Identity(),
        nn.ELU(),
        nn.Dropout2d(dropout) if dropout > 0 else nn.Identity(),
    ]


class Seed000Trunk(nn.Module):
    """Convolutional trunk of seed 000: pixels ``(*B, H, W, 3)`` -> features ``(*B, 128)``.

    Args:
        in_hw: frame size (H, W) the trunk is built for; the last kernel follows the
            padding rule of the module docstring. Default ``(60, 160)``.
        channels: feature maps of the five 5x5 stride-2 convolutions.
        out_channels: feature maps of the final convolution (= feature size), 128 in seed 000.
        dropout: spatial dropout probability after each convolution block (0 disables it).
        pixels_layout: ``"channels_last"`` (env output, default) or ``"channels_first"``.
        batch_norm: batch normalisation of the input and after each convolution (seed 000);
            ``False`` leaves it out (the input stays uint8 scaled to [0, 1]): for actor-critic
            learners, whose nodes act on one state at a time in training mode.
        input_norm: ``"batch"`` (seed 000) or ``"image"``: each frame standardised on its own
            first (:class:`FrameStandardise`; module docstring).
    """

    def __init__(
        self,
        in_hw: tuple[int, int] = (60, 160),
        *,
        channels: tuple[int, ...] = SEED000_CHANNELS,
        out_channels: int = 128,
        dropout: float = 0.1,
        pixels_layout: str = "channels_last",
        batch_norm: bool = True,
        input_norm: str = "batch",
    ) -> None:
        super().__init__()
        if not 0.0 <= dropout < 1.0:
            raise ValueError(f"dropout must be in [0, 1), got {dropout}.")
        if input_norm not in INPUT_NORMS:
            raise ValueError(f"input_norm={input_norm!r} is unknown; use 'batch' (seed 000) or "
                             "'image' (each frame standardised on its own first)")
        self.input_norm = input_norm
        self.standardise = FrameStandardise() if input_norm == "image" else nn.Identity()
        self.in_hw = (int(in_hw[0]), int(in_hw[1]))
        self.pixels_layout = check_layout(pixels_layout)
        self.out_features = out_channels
        layers: list[nn.Module] = [nn.BatchNorm2d(3) if batch_norm else nn.Identity()]
        c_in = 3
        for c_out in channels:
            layers += _conv_block(c_in, c_out, 5, 2, 2, dropout, batch_norm)
            c_in = c_out
        kernel = last_kernel(self.in_hw, len(channels))
        layers += _conv_block(c_in, out_channels, kernel, 1, 0, dropout, batch_norm)
        self.convs = nn.Sequential(*layers)

    def forward(self, pixels: torch.Tensor) -> torch.Tensor:
        frames, batch_shape = pixels_to_nchw(pixels, self.pixels_layout, self.in_hw)
        feats = self.convs(self.standardise(frames)).flatten(1)
        return restore_batch(feats, batch_shape)


class Seed000Head(nn.Module):
    """Fully connected head: features -> Linear(64) -> ELU -> Linear(num_outputs)."""

    def __init__(self, in_features: int = 128, hidden: int = 64, num_outputs: int = 4) -> None:
        super().__init__()
        self.mlp = nn.Sequential(nn.Linear(in_features, hidden), nn.ELU(), nn.Linear(hidden, num_outputs))

    def forward(self, features: torch.Tensor) -> torch.Tensor:
        return self.mlp(features)


class Seed000Net(nn.Module):
    """The full seed-000 policy network: pixels -> 4 action logits.

    Args:
        in_hw, dropout, pixels_layout: passed to :class:`Seed000Trunk`.
        num_actions: number of logits (4: forward, reverse, turn left, turn right).
        trunk: an existing :class:`Seed000Trunk` to share (weights are shared, not copied).
        compass: also read the heading sensor ``compass`` (*B, 2) = (cos, sin), joined to the
            trunk's features; ``forward(pixels, compass)`` then needs it.
        input_norm: passed to :class:`Seed000Trunk` (``"batch"`` or ``"image"``).
    """

    def __init__(
        self,
        in_hw: tuple[int, int] = (60, 160),
        *,
        num_actions: int = 4,
        dropout: float = 0.1,
        pixels_layout: str = "channels_last",
        trunk: Seed000Trunk | None = None,
        compass: bool = False,
        input_norm: str = "batch",
    ) -> None:
        super().__init__()
        self.trunk = trunk if trunk is not None else Seed000Trunk(
            in_hw, dropout=dropout, pixels_layout=pixels_layout, input_norm=input_norm)
        self.compass = bool(compass)
        self.head = Seed000Head(self.trunk.out_features + 2 * self.compass, num_outputs=num_actions)

    def forward(self, pixels: torch.Tensor, compass: torch.Tensor | None = None) -> torch.Tensor:
        features = self.trunk(pixels)
        if self.compass != (compass is not None):
            raise ValueError("this network was built with compass=" + str(self.compass)
                             + ("; pass the 'compass' entry (cos, sin) of the heading" if self.compass
                                else "; it reads pixels only: drop the compass input"))
        if compass is not None:
            if compass.shape[-1] != 2:
                raise ValueError(f"compass must end in (cos, sin), shape (*B, 2); got "
                                 f"{tuple(compass.shape)}")
            features = torch.cat([features, compass.reshape(*features.shape[:-1], 2)
                                  .to(features.dtype)], dim=-1)
        return self.head(features)


def make_seed000_policy(
    net: Seed000Net | None = None,
    *,
    in_key: str = "pixels",
    out_key: str = "logits",
    **net_kwargs,
) -> TensorDictModule:
    """Wrap a :class:`Seed000Net` as a TensorDictModule ``in_key -> out_key`` (logits); a
    network built with ``compass=True`` also reads ``"compass"``.

    This is the network policy pi_n the NLL loss trains and the collectors' mixture policy
    reads; ``net_kwargs`` go to :class:`Seed000Net` when ``net`` is not given.
    """
    if net is None:
        net = Seed000Net(**net_kwargs)
    elif net_kwargs:
        raise TypeError(f"pass either net or network options, not both (got {sorted(net_kwargs)}).")
    in_keys = [in_key, "compass"] if net.compass else [in_key]
    return TensorDictModule(net, in_keys=in_keys, out_keys=[out_key])


def make_q_network(
    trunk: Seed000Trunk | None = None,
    *,
    in_key: str = "pixels",
    num_actions: int = 4,
    **trunk_kwargs,
) -> QValueActor:
    """A Q-network on the seed-000 trunk, as a TorchRL :class:`~torchrl.modules.QValueActor`.

    Writes the TorchRL defaults ``"action_value"`` (*B, num_actions), ``"chosen_action_value"``
    (*B, 1) and the greedy ``"action"`` (int64, shape *B, categorical encoding).

    Args:
        trunk: a :class:`Seed000Trunk` to reuse (e.g. the one of an imitation policy, for
            shared or pre-trained features); a new one is built from ``trunk_kwargs`` otherwise.
        in_key: pixel entry read by the network.
        num_actions: size of the discrete action space.
    """
    if trunk is None:
        trunk = Seed000Trunk(**trunk_kwargs)
    elif trunk_kwargs:
        raise TypeError(f"pass either trunk or trunk options, not both (got {sorted(trunk_kwargs)}).")
    module = Seed000Net(trunk=trunk, num_actions=num_actions)
    return QValueActor(module, in_keys=[in_key], spec=Categorical(num_actions), action_space="categorical")
