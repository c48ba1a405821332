"""Eq. (2) of the paper, its per-epoch weight schedule, and wrap-aware angle errors.

    L(y, ŷ) = α/2 Σ_{i=1..2} (y_i − ŷ_i)² + β/3 Σ_{i=3..5} (y_i − ŷ_i)² + γ/3 Σ_{i=6..8} (y_i − ŷ_i)²

evaluated per sample on the *normalised* 8-vector (``model.normalise_targets``: θ_in, θ_out,
pitch / 90°; roll, yaw / 180°; quadrant as is) and averaged over the batch.

Wrap-aware residuals (off by default, i.e. the paper's plain Eq. (2)):

* ``wrap_image_angles=True``: θ_in and θ_out are arctans of ratios, so +90° and −90° are the
  same image line; the residual of columns 1-2 is taken modulo 180°, i.e. modulo 2 in the
  normalised units, into [−1, 1). Turn it on when a sample set contains poses near a_y = 0
  (symmetry axis perpendicular to image-down), where the label jumps from +90° to −90°
  while the quadrant bit flips.
* ``wrap_euler=True``: roll and yaw live in (−180°, 180°]; their residuals are taken modulo
  360°, again modulo 2 in normalised units. Pitch (arcsin, [−90°, 90°]) never wraps.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

__all__ = ["wrap_residual", "pose_loss", "PoseLoss", "LossSchedule", "angle_error_deg"]


def wrap_residual(d: torch.Tensor, period: float = 2.0) -> torch.Tensor:
    """Map a residual into [−period/2, period/2) (gradient 1 almost everywhere)."""
    half = period / 2.0
    return torch.remainder(d + half, period) - half


def pose_loss(
    pred: torch.Tensor,
    target: torch.Tensor,
    alpha: float = 1.0,
    beta: float = 1.0,
    gamma: float = 1.0,
    *,
    wrap_image_angles: bool = False,
    wrap_euler: bool = False,
    reduction: str = "mean",
    return_terms: bool = False,
):
    """Eq. (2) on normalised [N, 8] tensors. ``reduction``: "mean" (batch mean), "sum" or "none" ([N]).

    With ``return_terms=True`` also returns a dict of the three batch-mean (unweighted) group
    means: "image" (1/2 Σ_{1,2}), "euler" (1/3 Σ_{3..5}), "quadrant" (1/3 Σ_{6..8}).
    """
    if pred.shape != target.shape or pred.dim() != 2 or pred.shape[1] != 8:
        raise ValueError(f"pred and target must both be [N, 8], got {tuple(pred.shape)} and {tuple(target.shape)}")
    target = target.to(pred.dtype)
    d = pred - target
    d_img, d_eul, d_quad = d[:, 0:2], d[:, 2:5], d[:, 5:8]
    if wrap_image_angles:
        d_img = wrap_residual(d_img, 2.0)
    if wrap_euler:
        d_eul = torch.cat([d_eul[:, :1], wrap_residual(d_eul[:, 1:], 2.0)], dim=1)
    img = (d_img ** 2).sum(dim=1) / 2.0
    eul = (d_eul ** 2).sum(dim=1) / 3.0
    quad = (d_quad ** 2).sum(dim=1) / 3.0
    per_sample = alpha * img + beta * eul + gamma * quad
    if reduction == "mean":
        out = per_sample.mean()
    elif reduction == "sum":
        out = per_sample.sum()
    elif reduction == "none":
        out = per_sample
    else:
        raise ValueError(f"reduction must be 'mean', 'sum' or 'none', got {reduction!r}")
    if return_terms:
        terms = {"image": img.mean().detach(), "euler": eul.mean().detach(), "quadrant": quad.mean().detach()}
        return out, terms
    return out


class PoseLoss(nn.Module):
    """Module form of :func:`pose_loss`; set ``alpha``/``beta``/``gamma`` per epoch (``set_weights``)."""

    def __init__(self, alpha: float = 1.0, beta: float = 1.0, gamma: float = 1.0,
                 wrap_image_angles: bool = False, wrap_euler: bool = False):
        super().__init__()
        self.alpha, self.beta, self.gamma = float(alpha), float(beta), float(gamma)
        self.wrap_image_angles = bool(wrap_image_angles)
        self.wrap_euler = bool(wrap_euler)

    def set_weights(self, alpha: float, beta: float, gamma: float) -> None:
        self.alpha, self.beta, self.gamma = float(alpha), float(beta), float(gamma)

    def forward(self, pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
        return pose_loss(pred, target, self.alpha, self.beta, self.gamma,
                         wrap_image_angles=self.wrap_image_angles, wrap_euler=self.wrap_euler)


@dataclass(frozen=True)
class LossSchedule:
    """(α, β, γ) per epoch: quadrant weight γ high at the start, image-plane weight α high at the end.

    Each weight moves from its ``(start, end)`` pair as epoch goes 0 -> num_epochs − 1, with
    t = epoch / (num_epochs − 1) (t = 1 when num_epochs == 1) and
    ``mode="linear"``: w = start + (end − start)·t, ``mode="cosine"``: t -> (1 − cos πt)/2.
    Defaults: α 1 -> 10, β 1 -> 1, γ 10 -> 1 (our choice; the paper gives only the direction).
    """

    alpha: tuple[float, float] = (1.0, 10.0)
    beta: tuple[float, float] = (1.0, 1.0)
    gamma: tuple[float, float] = (10.0, 1.0)
    mode: str = "linear"

    def __post_init__(self):
        if self.mode not in ("linear", "cosine"):
            raise ValueError(f"mode must be 'linear' or 'cosine', got {self.mode!r}")

    def fraction(self, epoch: int, num_epochs: int) -> float:
        if num_epochs < 1:
            raise ValueError(f"num_epochs must be >= 1, got {num_epochs}")
        if not 0 <= epoch < num_epochs:
            raise ValueError(f"epoch must be in [0, {num_epochs - 1}], got {epoch}")
        t = 1.0 if num_epochs == 1 else epoch / (num_epochs - 1)
        if self.mode == "cosine":
            t = (1.0 - math.cos(math.pi * t)) / 2.0
        return t

    def weights(self, epoch: int, num_epochs: int) -> tuple[float, float, float]:
        """(α, β, γ) for 0-based ``epoch`` of ``num_epochs``."""
        t = self.fraction(epoch, num_epochs)
        return tuple(float(a + (b - a) * t) for a, b in (self.alpha, self.beta, self.gamma))


def angle_error_deg(pred_deg, true_deg, period: float | None = 180.0):
    """|pred − true| in degrees, wrapped into [0, period/2] (``period=None``: no wrap).

    period 180 for θ_in/θ_out (arctan: image lines), 360 for roll/yaw, None for pitch.
    Works on numpy arrays and torch tensors.
    """
    if isinstance(pred_deg, torch.Tensor) or isinstance(true_deg, torch.Tensor):
        p = torch.as_tensor(pred_deg)
        t = torch.as_tensor(true_deg).to(p.dtype if p.is_floating_point() else torch.float64)
        d = p - t
        if period is None:
            return d.abs()
        return wrap_residual(d, float(period)).abs()
    d = np.asarray(pred_deg, dtype=np.float64) - np.asarray(true_deg, dtype=np.float64)
    if period is None:
        return np.abs(d)
    half = period / 2.0
    return np.abs(np.mod(d + half, period) - half)
