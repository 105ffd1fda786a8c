"""Rotation conventions, written once: quaternions, extrinsic xyz Euler angles and their bins.

* Quaternions are ``(w, x, y, z)``, unit norm, canonicalised to ``w >= 0``.
* Euler angles are **extrinsic** ``xyz`` in degrees (scipy's ``"xyz"``, RVT's convention):
  ``R = Rz(gamma) @ Ry(beta) @ Rx(alpha)`` for angles ``(alpha, beta, gamma)``.
* Angles are discretised into ``bins`` bins over ``[-180, 180)``; bin ``k`` is centred at
  ``-180 + k * 360 / bins`` and an angle goes to its nearest centre (RVT-2's rounding), with
  ``+180`` wrapping to bin 0.
"""

from __future__ import annotations

import torch
from jaxtyping import Float, Int
from torch import Tensor

__all__ = [
    "bins_to_euler",
    "euler_to_bins",
    "euler_to_matrix",
    "euler_to_quat",
    "matrix_to_euler",
    "matrix_to_quat",
    "quat_to_euler",
    "quat_to_matrix",
]


def quat_to_matrix(quat: Float[Tensor, "*B 4"]) -> Float[Tensor, "*B 3 3"]:
    """Rotation matrices of (not necessarily unit) quaternions ``(w, x, y, z)``."""
    q = quat / quat.norm(dim=-1, keepdim=True)
    w, x, y, z = q.unbind(-1)
    rows = [
        1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w),
        2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w),
        2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y),
    ]  # fmt: skip
    return torch.stack(rows, dim=-1).unflatten(-1, (3, 3))  # (*B, 3, 3)


def matrix_to_quat(matrix: Float[Tensor, "*B 3 3"]) -> Float[Tensor, "*B 4"]:
    """Unit quaternions ``(w, x, y, z)`` with ``w >= 0`` of rotation matrices.

    Uses the four candidate solutions of Shepperd's method and keeps, per matrix, the one with the
    largest (best-conditioned) denominator.
    """
    m = matrix
    m00, m01, m02 = m[..., 0, 0], m[..., 0, 1], m[..., 0, 2]
    m10, m11, m12 = m[..., 1, 0], m[..., 1, 1], m[..., 1, 2]
    m20, m21, m22 = m[..., 2, 0], m[..., 2, 1], m[..., 2, 2]
    trace_terms = torch.stack(
        [1 + m00 + m11 + m22, 1 + m00 - m11 - m22, 1 - m00 + m11 - m22, 1 - m00 - m11 + m22], dim=-1
    )  # (*B, 4): 4 w^2, 4 x^2, 4 y^2, 4 z^2
    candidates = torch.stack(
        [
            torch.stack([trace_terms[..., 0], m21 - m12, m02 - m20, m10 - m01], dim=-1),
            torch.stack([m21 - m12, trace_terms[..., 1], m10 + m01, m02 + m20], dim=-1),
            torch.stack([m02 - m20, m10 + m01, trace_terms[..., 2], m21 + m12], dim=-1),
            torch.stack([m10 - m01, m20 + m02, m21 + m12, trace_terms[..., 3]], dim=-1),
        ],
        dim=-2,
    )  # (*B, 4, 4): row i is 4 q_i * q
    best = trace_terms.argmax(dim=-1, keepdim=True)  # (*B, 1)
    q = torch.take_along_dim(candidates, best[..., None], dim=-2).squeeze(-2)  # (*B, 4)
    q = q / q.norm(dim=-1, keepdim=True)
    return torch.where(q[..., :1] < 0, -q, q)


def euler_to_matrix(euler_deg: Float[Tensor, "*B 3"]) -> Float[Tensor, "*B 3 3"]:
    """``Rz(gamma) @ Ry(beta) @ Rx(alpha)`` of extrinsic xyz angles in degrees."""
    a, b, g = torch.deg2rad(euler_deg).unbind(-1)
    ca, sa, cb, sb, cg, sg = a.cos(), a.sin(), b.cos(), b.sin(), g.cos(), g.sin()
    rows = [
        cg * cb, cg * sb * sa - sg * ca, cg * sb * ca + sg * sa,
        sg * cb, sg * sb * sa + cg * ca, sg * sb * ca - cg * sa,
        -sb, cb * sa, cb * ca,
    ]  # fmt: skip
    return torch.stack(rows, dim=-1).unflatten(-1, (3, 3))  # (*B, 3, 3)


def matrix_to_euler(matrix: Float[Tensor, "*B 3 3"]) -> Float[Tensor, "*B 3"]:
    """Extrinsic xyz angles in degrees, each in ``[-180, 180]`` (beta in ``[-90, 90]``).

    At gimbal lock (``|beta| = 90``) alpha is set to 0 and gamma absorbs the remaining rotation.
    """
    m = matrix
    sb = (-m[..., 2, 0]).clamp(-1.0, 1.0)
    beta = torch.asin(sb)
    cb = torch.sqrt(m[..., 2, 1] ** 2 + m[..., 2, 2] ** 2)
    locked = cb < 1e-6
    alpha = torch.where(locked, torch.zeros_like(beta), torch.atan2(m[..., 2, 1], m[..., 2, 2]))
    gamma = torch.where(
        locked,
        torch.atan2(-m[..., 0, 1], m[..., 1, 1]),
        torch.atan2(m[..., 1, 0], m[..., 0, 0]),
    )
    return torch.rad2deg(torch.stack([alpha, beta, gamma], dim=-1))  # (*B, 3)


def euler_to_quat(euler_deg: Float[Tensor, "*B 3"]) -> Float[Tensor, "*B 4"]:
    """Quaternion ``(w, x, y, z)`` of extrinsic xyz Euler angles in degrees."""
    return matrix_to_quat(euler_to_matrix(euler_deg))


def quat_to_euler(quat: Float[Tensor, "*B 4"]) -> Float[Tensor, "*B 3"]:
    """Extrinsic xyz Euler angles in degrees of quaternions ``(w, x, y, z)``."""
    return matrix_to_euler(quat_to_matrix(quat))


def euler_to_bins(euler_deg: Float[Tensor, "*B"], bins: int) -> Int[Tensor, "*B"]:
    """Index of the nearest bin centre ``-180 + k * 360 / bins`` for each angle (wrapping)."""
    resolution = 360.0 / bins
    return torch.round((euler_deg + 180.0) / resolution).long().remainder(bins)


def bins_to_euler(indices: Int[Tensor, "*B"], bins: int) -> Float[Tensor, "*B"]:
    """Bin centres in degrees, in ``[-180, 180)``."""
    return indices.float() * (360.0 / bins) - 180.0
