"""Pixel plumbing shared by every network: layout checks and uint8 -> float conversion.

The environments of this project emit ``"pixels"`` as ``uint8`` tensors shaped
``(*B, H, W, 3)`` (channels last). Networks convolve ``(N, 3, H, W)`` float tensors, so
every network calls :func:`pixels_to_nchw` first and :func:`restore_batch` on its output.
"""
from __future__ import annotations

import torch

PIXEL_LAYOUTS = ("channels_last", "channels_first")


def check_layout(layout: str) -> str:
    """Return ``layout`` if it is one of :data:`PIXEL_LAYOUTS`, else raise a ValueError."""
    if layout not in PIXEL_LAYOUTS:
        raise ValueError(
            f"pixels_layout={layout!r} is not supported: use 'channels_last' for (..., H, W, 3) "
            "frames as the envs emit them, or 'channels_first' for (..., 3, H, W)."
        )
    return layout


def pixels_to_nchw(
    pixels: torch.Tensor, layout: str, in_hw: tuple[int, int] | None = None
) -> tuple[torch.Tensor, torch.Size]:
    """Flatten any batch dims and return ``(frames (N, 3, H, W) float, batch_shape)``.

    ``uint8`` input is scaled to ``[0, 1]``; floating input is taken as already scaled.
    ``in_hw``, when given, is the (H, W) the network was built for; a mismatch raises a
    ValueError that names the size to build with.
    """
    if pixels.ndim < 3:
        raise ValueError(f"pixels must be at least 3-D (H, W, C), got shape {tuple(pixels.shape)}.")
    if layout == "channels_last":
        if pixels.shape[-1] != 3:
            raise ValueError(
                f"expected channels-last RGB pixels (..., H, W, 3), got shape {tuple(pixels.shape)}; "
                "pass pixels_layout='channels_first' for (..., 3, H, W) input."
            )
        batch_shape = pixels.shape[:-3]
        frames = pixels.reshape(-1, *pixels.shape[-3:]).permute(0, 3, 1, 2)
    else:
        if pixels.shape[-3] != 3:
            raise ValueError(
                f"expected channels-first RGB pixels (..., 3, H, W), got shape {tuple(pixels.shape)}; "
                "pass pixels_layout='channels_last' for (..., H, W, 3) input."
            )
        batch_shape = pixels.shape[:-3]
        frames = pixels.reshape(-1, *pixels.shape[-3:])
    if in_hw is not None and tuple(frames.shape[-2:]) != tuple(in_hw):
        raise ValueError(
            f"the network was built for {in_hw[0]}x{in_hw[1]} frames but got "
            f"{frames.shape[-2]}x{frames.shape[-1]}: build it with in_hw="
            f"({frames.shape[-2]}, {frames.shape[-1]})."
        )
    if frames.dtype == torch.uint8:
        frames = frames.float().div_(255.0)
    elif not frames.is_floating_point():
        raise TypeError(f"pixels must be uint8 or floating point, got {pixels.dtype}.")
    # contiguous NCHW: on CPU, convolutions over channels-last strides measured ~7x slower
    return frames.contiguous(), batch_shape


def restore_batch(x: torch.Tensor, batch_shape: torch.Size) -> torch.Tensor:
    """Reshape an ``(N, *F)`` output back to ``(*batch_shape, *F)``."""
    return x.reshape(*batch_shape, *x.shape[1:])


def conv_out(size: int, kernel: int, stride: int, padding: int = 0) -> int:
    """Output length of a convolution along one axis (PyTorch's floor rule)."""
    return (size + 2 * padding - kernel) // stride + 1
