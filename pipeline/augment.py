"""Batch augmentation of the imitation learner.

The worlds are mirror-symmetric: a view flipped left-right is a view of the mirrored maze, in
which pi_t turns the other way. Mirroring half of each batch therefore doubles the layouts the
network learns from without collecting anything, and keeps it from preferring one turn.
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase

from envs.actions import MIRRORED

#: Action permutation under a left-right mirror: forward, reverse stay; left <-> right.
MIRRORED_ACTION = torch.tensor(MIRRORED)


def mirror_half(batch: TensorDictBase, generator: torch.Generator | None = None, *,
                pixels_key: str = "pixels", label_key: str = "expert_action") -> TensorDictBase:
    """Mirror a random half of ``batch`` in place: pixels (B, H, W, C) flipped along W and
    turn labels swapped. Returns ``batch``."""
    pixels, labels = batch.get(pixels_key), batch.get(label_key)
    if pixels.dim() != 4 or pixels.shape[-1] not in (1, 3):
        raise ValueError(f"mirror_half needs channels-last pixels (B, H, W, C); got shape "
                         f"{tuple(pixels.shape)} under {pixels_key!r}")
    flip = torch.rand(pixels.shape[0], generator=generator) < 0.5
    batch.set(pixels_key, torch.where(flip.view(-1, 1, 1, 1), pixels.flip(2), pixels))
    batch.set(label_key, torch.where(flip, MIRRORED_ACTION.to(labels.device)[labels], labels))
    return batch
