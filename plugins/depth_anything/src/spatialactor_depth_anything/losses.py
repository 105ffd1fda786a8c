"""Losses and error metrics of depth pretraining (torch only; no transformers, no sim).

* :func:`si_log_loss`: the scale-invariant log loss of Eigen et al. (2014) in the form of BTS /
  AdaBins, ``sqrt(mean(d^2) - lambda * mean(d)^2)`` with ``d = log(pred) - log(gt)`` over the valid
  pixels of each image. ``lambda = 1`` is exactly invariant to a global scale of ``pred``;
  ``lambda < 1`` (``variance_focus``, default 0.85) keeps a small absolute-scale term so a metric
  head also learns the scene's scale.
* :func:`gradient_matching_loss`: the multi-scale gradient-matching loss of MiDaS (Ranftl et al.,
  2020) on the log-depth residual, which is invariant to a global scale of ``pred``: it penalises
  wrong edges and slopes, not the offset.
* :func:`depth_errors`: abs-rel and delta < 1.25, raw or after per-image median scaling.
"""

from __future__ import annotations

import torch
from jaxtyping import Bool, Float
from torch import Tensor

__all__ = ["depth_errors", "depth_loss", "gradient_matching_loss", "si_log_loss"]

EPS = 1e-6


def _log_residual(pred: Tensor, gt: Tensor, valid: Tensor) -> Tensor:
    """``log(pred) - log(gt)`` where valid, 0 elsewhere (no NaN or inf leaks through invalid pixels)."""
    safe_p = torch.where(valid, pred, torch.ones_like(pred)).clamp_min(EPS)
    safe_g = torch.where(valid, gt, torch.ones_like(gt)).clamp_min(EPS)
    return torch.where(valid, safe_p.log() - safe_g.log(), torch.zeros_like(pred))  # (N, H, W)


def si_log_loss(
    pred: Float[Tensor, "N H W"],
    gt: Float[Tensor, "N H W"],
    valid: Bool[Tensor, "N H W"],
    variance_focus: float = 0.85,
) -> Float[Tensor, ""]:
    """Scale-invariant log loss, the mean over images of ``sqrt(E[d^2] - lambda E[d]^2)``.

    Args:
        pred: ``(N, H, W)`` predicted depth, positive where ``valid``.
        gt: ``(N, H, W)`` ground-truth depth in metres.
        valid: ``(N, H, W)`` pixels that count; images without any are skipped.
        variance_focus: ``lambda`` in [0, 1]; 1 makes the loss invariant to ``pred * c``.

    Returns:
        A scalar (0 when no image has a valid pixel).
    """
    if not 0.0 <= variance_focus <= 1.0:
        raise ValueError(f"variance_focus={variance_focus} must be in [0, 1]")
    d = _log_residual(pred, gt, valid).flatten(1)  # (N, H*W)
    n = valid.flatten(1).sum(1)  # (N,)
    keep = n > 0
    if not keep.any():
        return pred.sum() * 0.0
    d, n = d[keep], n[keep].to(d.dtype)
    mean = d.sum(1) / n  # (N',)
    mean_sq = (d**2).sum(1) / n  # (N',)
    return (mean_sq - variance_focus * mean**2).clamp_min(0.0).add(EPS).sqrt().mean()


def gradient_matching_loss(
    pred: Float[Tensor, "N H W"],
    gt: Float[Tensor, "N H W"],
    valid: Bool[Tensor, "N H W"],
    scales: int = 4,
) -> Float[Tensor, ""]:
    """MiDaS gradient matching on the log residual ``R = log pred - log gt``, summed over scales.

    At scale ``k`` the residual and mask are subsampled by ``2**k`` (every ``2**k``-th pixel, as
    MiDaS does); ``|dR/dx| + |dR/dy|`` is averaged over the pixel pairs that are both valid.

    Args:
        pred: ``(N, H, W)`` predicted depth.
        gt: ``(N, H, W)`` ground truth.
        valid: ``(N, H, W)`` valid pixels.
        scales: number of scales.
    """
    r = _log_residual(pred, gt, valid)  # (N, H, W)
    total = pred.sum() * 0.0
    for k in range(scales):
        step = 2**k
        rk, vk = r[:, ::step, ::step], valid[:, ::step, ::step]  # (N, H/2^k, W/2^k)
        if rk.shape[-1] < 2 or rk.shape[-2] < 2:
            break
        mx = vk[:, :, 1:] & vk[:, :, :-1]  # (N, h, w-1)
        my = vk[:, 1:, :] & vk[:, :-1, :]  # (N, h-1, w)
        gx = (rk[:, :, 1:] - rk[:, :, :-1]).abs() * mx
        gy = (rk[:, 1:, :] - rk[:, :-1, :]).abs() * my
        count = mx.sum() + my.sum()
        if count > 0:
            total = total + (gx.sum() + gy.sum()) / count
    return total


def depth_loss(
    pred: Float[Tensor, "N H W"],
    gt: Float[Tensor, "N H W"],
    valid: Bool[Tensor, "N H W"],
    *,
    grad_weight: float = 0.5,
    variance_focus: float = 0.85,
) -> tuple[Float[Tensor, ""], dict[str, float]]:
    """``si_log_loss + grad_weight * gradient_matching_loss``; returns the total and both terms."""
    si = si_log_loss(pred, gt, valid, variance_focus)
    grad = gradient_matching_loss(pred, gt, valid)
    total = si + grad_weight * grad
    return total, {"loss": float(total.detach()), "si_log": float(si.detach()), "grad": float(grad.detach())}


@torch.no_grad()
def depth_errors(
    pred: Float[Tensor, "N H W"],
    gt: Float[Tensor, "N H W"],
    valid: Bool[Tensor, "N H W"],
    *,
    median_scale: bool = False,
) -> dict[str, Tensor]:
    """Per-image abs-rel and delta < 1.25 (fraction of pixels with ``max(p/g, g/p) < 1.25``).

    Args:
        pred: ``(N, H, W)`` depth; pixels with ``pred <= 0`` count as errors of abs-rel 1 and fail delta.
        gt: ``(N, H, W)`` ground truth.
        valid: ``(N, H, W)`` pixels evaluated (normally ``gt > 0``).
        median_scale: first multiply each prediction by ``median(gt) / median(pred)`` over its valid pixels.

    Returns:
        ``abs_rel (N,)`` and ``delta1 (N,)``; NaN for images without valid pixels.
    """
    pred, gt = pred.float(), gt.float()
    abs_rel, delta1 = [], []
    for p, g, m in zip(pred, gt, valid):
        p, g = p[m], g[m]
        if g.numel() == 0:
            abs_rel.append(torch.tensor(float("nan")))
            delta1.append(torch.tensor(float("nan")))
            continue
        if median_scale:
            pm = p[p > 0]
            p = p * (g.median() / pm.median()) if pm.numel() else p
        ok = p > 0
        rel = torch.where(ok, (p - g).abs() / g, torch.ones_like(g))
        ratio = torch.where(ok, torch.maximum(p / g, g / p.clamp_min(EPS)), torch.full_like(g, float("inf")))
        abs_rel.append(rel.mean())
        delta1.append((ratio < 1.25).float().mean())
    return {"abs_rel": torch.stack(abs_rel), "delta1": torch.stack(delta1)}
