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


def _views(batch: TensorDictBase, key: str, who: str) -> torch.Tensor:
    """The channels-last views (B, H, W, C) under ``key``, or a ValueError naming ``who``."""
    pixels = batch.get(key)
    if pixels.dim() != 4 or pixels.shape[-1] not in (1, 3):
        raise ValueError(f"{who} needs channels-last pixels (B, H, W, C); got shape "
                         f"{tuple(pixels.shape)} under {key!r}")
    return pixels


def mirror_half(batch: TensorDictBase, generator: torch.Generator | None = None, *,
                pixels_key: str | tuple = "pixels",
                label_key: str = "expert_action") -> TensorDictBase:
    """Mirror a random half of ``batch`` in place: pixels (B, H, W, C) flipped along W and
    turn labels swapped. ``pixels_key`` may name several views of each state (the target
    world's ``("pixels", "target")``): a mirrored row flips all of them. A ``"compass"`` entry
    (cos, sin of the heading) is mirrored with it: the sine changes sign, as the view's world
    is reflected about the east-west axis. Returns ``batch``."""
    keys = (pixels_key,) if isinstance(pixels_key, str) else tuple(pixels_key)
    views, labels = [_views(batch, k, "mirror_half") for k in keys], batch.get(label_key)
    flip = torch.rand(views[0].shape[0], generator=generator) < 0.5
    for key, pixels in zip(keys, views):
        batch.set(key, torch.where(flip.view(-1, 1, 1, 1), pixels.flip(2), pixels))
    batch.set(label_key, torch.where(flip, MIRRORED_ACTION.to(labels.device)[labels], labels))
    compass = batch.get("compass", None)
    if compass is not None:
        sign = torch.ones(compass.shape[0], 2, dtype=compass.dtype, device=compass.device)
        sign[flip.to(compass.device), 1] = -1
        batch.set("compass", compass * sign)
    return batch


def random_shift(batch: TensorDictBase, pad: int, generator: torch.Generator | None = None, *,
                 pixels_key: str = "pixels") -> TensorDictBase:
    """Shift each view of ``batch`` in place by its own random offset of up to ``pad`` pixels
    in each direction, repeating the border (DrQ's pad-and-crop, with replicate padding).

    The learner sees each stored state many times (a few thousand updates per minute on a
    dataset of ~10^4 states); small shifts keep it from memorising exact pixel positions, which
    held-out courses do not repeat. Labels are unchanged: a shift of a few pixels does not change
    which way pi_t turns. ``pad=0`` returns ``batch`` untouched.
    """
    if pad <= 0:
        return batch
    pixels = _views(batch, pixels_key, "random_shift")
    b, h, w, c = pixels.shape
    dy, dx = torch.randint(-pad, pad + 1, (2, b), generator=generator).unbind(0)
    rows = (torch.arange(h) + dy[:, None]).clamp_(0, h - 1)  # clamped: the border repeats
    cols = (torch.arange(w) + dx[:, None]).clamp_(0, w - 1)
    flat = torch.arange(b)[:, None, None] * (h * w) + rows[:, :, None] * w + cols[:, None, :]
    shifted = pixels.reshape(b * h * w, c).index_select(0, flat.reshape(-1).to(pixels.device))
    batch.set(pixels_key, shifted.reshape(b, h, w, c))
    return batch


def colour_jitter(batch: TensorDictBase, strength: float,
                  generator: torch.Generator | None = None, *,
                  pixels_key: str = "pixels") -> TensorDictBase:
    """Change each view of ``batch`` in place by its own random brightness, contrast and
    per-channel gain (each a factor in ``[1 - strength, 1 + strength]``; the channel gains in
    half that range, so a red goal stays the reddest thing), rounded back to ``uint8``.

    With random textures every episode paints walls and floors anew; the network must read
    geometry (edges, the floor's boundary, the goal) and not the colours of the few hundred
    textures it happened to be trained on. ``strength=0`` returns ``batch`` untouched.
    """
    if strength <= 0:
        return batch
    pixels = _views(batch, pixels_key, "colour_jitter")
    b, c = pixels.shape[0], pixels.shape[-1]
    factors = 1.0 + strength * (2.0 * torch.rand(3, b, generator=generator) - 1.0)
    brightness, contrast = factors[0].view(b, 1, 1, 1), factors[1].view(b, 1, 1, 1)
    gains = 1.0 + 0.5 * strength * (2.0 * torch.rand(b, 1, 1, c, generator=generator) - 1.0)
    x = pixels.float()
    mean = x.mean(dim=(1, 2, 3), keepdim=True)
    x = ((x - mean) * contrast + mean) * brightness * gains.to(x.device)
    out = x.round_().clamp_(0, 255)
    batch.set(pixels_key, out.to(pixels.dtype) if not pixels.dtype.is_floating_point else out)
    return batch
