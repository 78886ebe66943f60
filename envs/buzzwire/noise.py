"""Seed 002's robustness conditions: feature noise, and Gaussian / motion blur of the camera image.

* :data:`PROFILE` and :func:`perturb_features` -- the feature-noise profile (seed 002's Figure
  4.5 is not in its text; this is our reading of it, stated here): each of the four one-hot
  features is, independently per step, moved to a neighbouring section with probability
  ``near`` (either side, clipped at the ends) or replaced by a uniformly drawn section with
  probability ``far``; otherwise it is kept.
* :func:`gaussian_kernel`, :func:`motion_kernel`, :func:`blur` -- OpenCV kernels applied to the
  loop camera's uint8 image. Kernel sizes are given in pixels of seed 002's 256-pixel-wide view
  (its 21 / 31 / 41 and 5 / 10 / 20) and scaled to the view's width, so a blur covers the same
  share of the image at every resolution.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from envs.buzzwire.features import FEATURE_SIZES

#: Seed 002's view width: the reference of the kernel sizes.
REFERENCE_WIDTH = 256
#: Feature -> (near, far): probabilities of a neighbouring section and of a random one.
PROFILE = {"front": (0.15, 0.05), "back": (0.15, 0.05), "orientation": (0.10, 0.02),
           "future": (0.15, 0.05)}


def perturb_features(features: np.ndarray, rng: np.random.Generator,
                     profile: dict = PROFILE) -> np.ndarray:
    """A copy of the 46 one-hot ``features`` (any leading batch shape) with :data:`PROFILE`'s
    noise; every feature stays one-hot."""
    out = np.array(features, dtype=np.float32, copy=True)
    flat = out.reshape(-1, out.shape[-1])
    start = 0
    for name, size in FEATURE_SIZES.items():
        near, far = profile[name]
        block = flat[:, start:start + size]
        index = block.argmax(-1)
        draw = rng.random(len(flat))
        step = np.where(rng.random(len(flat)) < 0.5, -1, 1)
        moved = np.where(draw < near, np.clip(index + step, 0, size - 1), index)
        moved = np.where((draw >= near) & (draw < near + far), rng.integers(0, size, len(flat)),
                         moved)
        block[:] = 0.0
        block[np.arange(len(flat)), moved] = 1.0
        start += size
    return out


def scaled_size(size: int, width: int) -> int:
    """Kernel ``size`` (pixels of a :data:`REFERENCE_WIDTH` view) at a view ``width`` wide."""
    return max(1, int(round(size * width / REFERENCE_WIDTH)))


def gaussian_kernel(size: int) -> np.ndarray:
    """The (size, size) Gaussian kernel OpenCV's ``GaussianBlur`` uses (odd ``size``; sigma
    from the size as OpenCV chooses it), summing to 1."""
    if size < 1 or size % 2 == 0:
        raise ValueError(f"gaussian kernel size {size} must be odd and positive (e.g. 21, 31, 41)")
    column = cv2.getGaussianKernel(size, 0)
    return column @ column.T


def motion_kernel(length: int, angle: float) -> np.ndarray:
    """A (2 length - 1)-square kernel averaging ``length`` pixels on a line from the centre
    backwards along ``angle`` (radians, counter-clockwise from image right): the image smeared
    over the last ``length`` pixels of a motion in that direction (pixels counted along the
    line's dominant axis, so every angle averages ``length`` distinct pixels). Sums to 1."""
    if length < 1:
        raise ValueError(f"motion blur length {length} must be at least 1 (e.g. 5, 10, 20)")
    side = 2 * length - 1
    kernel = np.zeros((side, side), np.float32)
    c = length - 1
    dx, dy = math.cos(angle), -math.sin(angle)  # image rows grow downwards
    dominant = max(abs(dx), abs(dy))
    dx, dy = dx / dominant, dy / dominant
    for k in range(length):
        kernel[int(round(c - k * dy)), int(round(c - k * dx))] = 1.0
    return kernel / kernel.sum()


def blur(image: np.ndarray, gaussian: int = 0, motion: int = 0, angle: float = 0.0) -> np.ndarray:
    """``image`` (uint8 H x W x 3) with a Gaussian blur of ``gaussian`` and then a motion blur
    of ``motion`` along ``angle``; sizes in pixels of a :data:`REFERENCE_WIDTH` view (0: off)."""
    width = image.shape[1]
    out = image
    if gaussian:
        size = scaled_size(gaussian, width)
        size += size % 2 == 0
        if size > 1:
            out = cv2.GaussianBlur(out, (size, size), 0, borderType=cv2.BORDER_REPLICATE)
    if motion:
        length = scaled_size(motion, width)
        if length > 1:
            out = cv2.filter2D(out, -1, motion_kernel(length, angle),
                               borderType=cv2.BORDER_REPLICATE)
    return np.ascontiguousarray(out)
