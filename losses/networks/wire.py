"""Seed 002's buzz-wire networks: FENet (image -> four one-hot features) and the feature DQN.

* :class:`FENet` -- the branching CNN of seed 002's Figure 3.7: a convolutional trunk and a
  shared dense layer, then one dense branch per feature ending in a softmax over its sections
  (front edge 8, back edge 8, orientation 21, future point 9: :data:`FEATURE_SIZES`). The
  figure itself is not in the seed's text; the widths here are ours (ReLU everywhere, as it
  says). :meth:`FENet.predict` returns the concatenated one-hot argmax of every head: the
  46-entry ``features`` vector the DQN reads, as the simulation computes it.
* :func:`make_feature_q_network` -- the DQN on those 46 entries (Figure 3.8: dense layers, one
  Q-value per action), as a TorchRL :class:`~torchrl.modules.QValueActor`.
* :func:`make_pixel_q_network` -- the end-to-end DQN of seed 002's Figure 4.6: FENet's trunk
  (its convolutions and shared dense layer) and a dense Q head, on the camera image;
  :meth:`PixelQNet.load_trunk` initialises the trunk from a trained FENet and can freeze it,
  as seed 002 did.
"""

from __future__ import annotations

import torch
from torch import nn
from torchrl.data import Categorical
from torchrl.modules import QValueActor

from envs.buzzwire.features import FEATURE_DIM, FEATURE_SIZES
from losses.networks.pixels import pixels_to_nchw, restore_batch

FENET_CHANNELS = (16, 32, 64, 64)


class FENet(nn.Module):
    """Pixels ``(*B, H, W, 3)`` uint8 -> the four heads' logits, concatenated ``(*B, 46)``.

    Args:
        in_hw: (H, W) of the loop camera's view.
        channels: feature maps of the 3x3 stride-2 convolutions of the trunk.
        hidden: width of the shared dense layer; branch: width of each head's dense layer.
    """

    def __init__(self, in_hw=(64, 64), *, channels=FENET_CHANNELS, hidden: int = 256,
                 branch: int = 128):
        super().__init__()
        self.in_hw = (int(in_hw[0]), int(in_hw[1]))
        layers, c_in = [], 3
        for c_out in channels:
            layers += [nn.Conv2d(c_in, c_out, 3, stride=2, padding=1), nn.ReLU()]
            c_in = c_out
        self.convs = nn.Sequential(*layers)
        with torch.no_grad():
            flat = self.convs(torch.zeros(1, 3, *self.in_hw)).numel()
        self.shared = nn.Sequential(nn.Flatten(), nn.Linear(flat, hidden), nn.ReLU())
        self.heads = nn.ModuleList(
            nn.Sequential(nn.Linear(hidden, branch), nn.ReLU(), nn.Linear(branch, size))
            for size in FEATURE_SIZES.values())

    def trunk(self, pixels: torch.Tensor) -> tuple[torch.Tensor, torch.Size]:
        """The shared layer's output ``(N, hidden)`` for pixels ``(*B, H, W, 3)``, and ``*B``."""
        frames, batch_shape = pixels_to_nchw(pixels, "channels_last", self.in_hw)
        return self.shared(self.convs(frames)), batch_shape

    def forward(self, pixels: torch.Tensor) -> torch.Tensor:
        shared, batch_shape = self.trunk(pixels)
        return restore_batch(torch.cat([head(shared) for head in self.heads], -1), batch_shape)

    @staticmethod
    def split(values: torch.Tensor) -> list[torch.Tensor]:
        """``(*B, 46)`` -> one ``(*B, size)`` block per feature, in :data:`FEATURE_SIZES` order."""
        return list(values.split(tuple(FEATURE_SIZES.values()), dim=-1))

    def loss(self, pixels: torch.Tensor, features: torch.Tensor) -> tuple[torch.Tensor, dict]:
        """Sum over the heads of the cross-entropy against the one-hot ``features``; and the
        per-feature accuracy of the batch."""
        total, accuracy = 0.0, {}
        for name, logits, target in zip(FEATURE_SIZES, self.split(self(pixels)),
                                        self.split(features)):
            label = target.argmax(-1)
            total = total + nn.functional.cross_entropy(logits, label)
            accuracy[name] = float((logits.argmax(-1) == label).float().mean())
        return total, accuracy

    @torch.no_grad()
    def predict(self, pixels: torch.Tensor) -> torch.Tensor:
        """The one-hot argmax of every head, ``(*B, 46)`` float32 (the ``features`` layout)."""
        blocks = [nn.functional.one_hot(b.argmax(-1), b.shape[-1]).float()
                  for b in self.split(self(pixels))]
        return torch.cat(blocks, -1)


class FeatureQNet(nn.Module):
    """``features (*B, 46)`` -> Q-values ``(*B, num_actions)``: dense ReLU layers."""

    def __init__(self, num_actions: int = 27, hidden=(256, 256), in_features: int = FEATURE_DIM):
        super().__init__()
        layers, width = [], int(in_features)
        for size in hidden:
            layers += [nn.Linear(width, int(size)), nn.ReLU()]
            width = int(size)
        layers.append(nn.Linear(width, int(num_actions)))
        self.mlp = nn.Sequential(*layers)

    def forward(self, features: torch.Tensor) -> torch.Tensor:
        return self.mlp(features.float())


def make_feature_q_network(num_actions: int = 27, hidden=(256, 256), *,
                           in_key: str = "features") -> QValueActor:
    """The feature DQN as a TorchRL ``QValueActor`` (writes ``action_value``,
    ``chosen_action_value`` and the greedy ``action``)."""
    return QValueActor(FeatureQNet(num_actions, hidden), in_keys=[in_key],
                       spec=Categorical(int(num_actions)), action_space="categorical")


class PixelQNet(nn.Module):
    """Pixels ``(*B, H, W, 3)`` uint8 -> Q-values ``(*B, num_actions)``: a FENet trunk (its
    convolutions and shared dense layer; the heads unused) and a dense ReLU head."""

    def __init__(self, in_hw=(64, 64), num_actions: int = 26, hidden: int = 256):
        super().__init__()
        self.fenet = FENet(in_hw)
        del self.fenet.heads  # the trunk only
        width = self.fenet.shared[1].out_features
        self.head = nn.Sequential(nn.Linear(width, hidden), nn.ReLU(),
                                  nn.Linear(hidden, int(num_actions)))

    def forward(self, pixels: torch.Tensor) -> torch.Tensor:
        shared, batch_shape = self.fenet.trunk(pixels)
        return restore_batch(self.head(shared), batch_shape)

    def load_trunk(self, fenet: FENet, freeze: bool = True) -> None:
        """Copy a trained FENet's convolutions and shared layer; ``freeze`` keeps them fixed."""
        trunk = {k: v for k, v in fenet.state_dict().items() if not k.startswith("heads.")}
        self.fenet.load_state_dict(trunk)
        for parameter in self.fenet.parameters():
            parameter.requires_grad_(not freeze)


def make_pixel_q_network(in_hw=(64, 64), num_actions: int = 26, *,
                         in_key: str = "pixels") -> QValueActor:
    """The end-to-end buzz-wire DQN as a TorchRL ``QValueActor`` on ``pixels``."""
    return QValueActor(PixelQNet(in_hw, num_actions), in_keys=[in_key],
                       spec=Categorical(int(num_actions)), action_space="categorical")
