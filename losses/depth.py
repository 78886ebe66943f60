"""Depth auxiliary targets and losses (Mirowski et al. 2017; seed 003's D1/D2 terms).

The envs give a metric depth image ``"depth"`` (H, W) float32 in metres, rendered with the
RGB frame. The auxiliary task is a classification: the image is area-averaged down to a
coarse map (default 4x16) and each coarse pixel is put in one of ``num_bins`` depth classes.
Bin edges are ``max_depth * (i / num_bins) ** power`` for ``i = 1 .. num_bins - 1``; with
``power > 1`` the near bins are narrower (Mirowski et al. quantise non-uniformly to favour
close obstacles; ``power=1`` gives uniform bins); a value equal to an edge falls in the
lower bin. Non-finite depth (nothing hit) and depth
beyond ``max_depth`` fall in the last bin.

:class:`DepthAuxiliary` is the one mechanism both actor-critic losses use
(:class:`losses.actor_critic.PPODepthLoss` and :class:`losses.actor_critic.A2CDepthLoss`).
"""
from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import nn


@dataclass(frozen=True)
class DepthBinning:
    """How a metric depth image becomes coarse classification targets."""

    out_hw: tuple[int, int] = (4, 16)
    """Coarse map size (rows, columns); must match the depth heads' ``depth_hw``."""
    num_bins: int = 8
    """Number of depth classes; must match the depth heads' ``depth_bins``."""
    max_depth: float = 10.0
    """Depth (metres) at and beyond which a pixel is in the last class."""
    power: float = 2.0
    """Edge spacing exponent: 1 = uniform bins, > 1 = finer bins near the camera."""

    def __post_init__(self) -> None:
        if self.num_bins < 2:
            raise ValueError(f"num_bins must be >= 2, got {self.num_bins}.")
        if not self.max_depth > 0:
            raise ValueError(f"max_depth must be > 0 metres, got {self.max_depth}.")
        if not self.power > 0:
            raise ValueError(f"power must be > 0, got {self.power}.")
        if min(self.out_hw) < 1:
            raise ValueError(f"out_hw must be positive, got {self.out_hw}.")

    def edges(self, device=None) -> torch.Tensor:
        """The ``num_bins - 1`` inner bin edges in metres, increasing."""
        frac = torch.arange(1, self.num_bins, dtype=torch.float32, device=device) / self.num_bins
        return self.max_depth * frac.pow(self.power)


def depth_to_bins(depth: torch.Tensor, binning: DepthBinning | None = None) -> torch.Tensor:
    """Metric depth ``(*B, H, W)`` float metres -> class targets ``(*B, Hd, Wd)`` int64.

    Each coarse pixel is the mean of its area of the (clamped) depth image, then bucketed
    with :meth:`DepthBinning.edges`. ``H >= Hd`` and ``W >= Wd`` are required.
    """
    binning = binning or DepthBinning()
    if depth.ndim < 2 or not depth.is_floating_point():
        raise ValueError(
            f"depth must be a float tensor (*B, H, W) in metres, got {depth.dtype} {tuple(depth.shape)}."
        )
    h, w = depth.shape[-2:]
    hd, wd = binning.out_hw
    if h < hd or w < wd:
        raise ValueError(f"depth image {h}x{w} is smaller than the coarse map {hd}x{wd}.")
    batch_shape = depth.shape[:-2]
    d = torch.nan_to_num(depth.reshape(-1, 1, h, w), nan=binning.max_depth, posinf=binning.max_depth)
    d = d.clamp(0.0, binning.max_depth)
    coarse = F.adaptive_avg_pool2d(d, (hd, wd)).reshape(*batch_shape, hd, wd)
    return torch.bucketize(coarse.contiguous(), binning.edges(depth.device))


class DepthAuxiliary(nn.Module):
    """lambda1 * CE(D1) + lambda2 * CE(D2) on coarse depth classes.

    Args:
        binning: target construction (see :class:`DepthBinning`).
        lambda_depth1: weight of the D1 term (depth from the conv features); 0 removes it.
        lambda_depth2: weight of the D2 term (depth from LSTM 2's output); 0 removes it.

    The weights are buffers, so they can be scheduled (``aux.lambda_depth1.fill_(0.5)``).
    A term whose weight is 0 is not computed: it is returned as an exact 0 with no graph.
    """

    def __init__(
        self, binning: DepthBinning | None = None, *, lambda_depth1: float = 1.0, lambda_depth2: float = 1.0
    ) -> None:
        super().__init__()
        if lambda_depth1 < 0 or lambda_depth2 < 0:
            raise ValueError(f"depth weights must be >= 0, got {lambda_depth1}, {lambda_depth2}.")
        self.binning = binning or DepthBinning()
        self.register_buffer("lambda_depth1", torch.tensor(float(lambda_depth1)))
        self.register_buffer("lambda_depth2", torch.tensor(float(lambda_depth2)))

    def cross_entropy(self, logits: torch.Tensor, target: torch.Tensor, reduction: str) -> torch.Tensor:
        """CE between logits ``(*B, Hd, Wd, K)`` and classes ``(*B, Hd, Wd)``."""
        expected = (*self.binning.out_hw, self.binning.num_bins)
        if tuple(logits.shape[-3:]) != expected or logits.shape[:-1] != target.shape:
            raise ValueError(
                f"depth logits {tuple(logits.shape)} do not match targets {tuple(target.shape)} and "
                f"binning {expected}: build the network with depth_hw={self.binning.out_hw}, "
                f"depth_bins={self.binning.num_bins}."
            )
        ce = F.cross_entropy(logits.reshape(-1, logits.shape[-1]), target.reshape(-1), reduction="none")
        ce = ce.reshape(target.shape).mean((-2, -1))  # mean over the coarse pixels
        if reduction == "none":
            return ce
        return ce.sum() if reduction == "sum" else ce.mean()

    def forward(
        self, depth: torch.Tensor, depth1_logits: torch.Tensor | None, depth2_logits: torch.Tensor | None,
        reduction: str = "mean",
    ) -> dict[str, torch.Tensor]:
        """Return ``{"loss_depth1", "loss_depth2"}`` (already weighted)."""
        target = None
        out = {}
        for name, logits, weight in (
            ("loss_depth1", depth1_logits, self.lambda_depth1),
            ("loss_depth2", depth2_logits, self.lambda_depth2),
        ):
            if float(weight) == 0.0:
                out[name] = torch.zeros((), device=weight.device)
                continue
            if logits is None:
                raise KeyError(f"{name} has weight {float(weight)} but the network wrote no depth logits for it.")
            if target is None:
                target = depth_to_bins(depth, self.binning)
            out[name] = weight * self.cross_entropy(logits, target, reduction)
        return out
