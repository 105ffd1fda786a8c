"""Camera geometry: unprojection of depth maps to world points and projection back to pixels.

Pixel ``(u, v)`` refers to the pixel centre at ``(u + 0.5, v + 0.5)`` in the continuous image
plane, the OpenCV convention that ManiSkill's intrinsics follow.

Two camera models share one matrix ``K``: a **pinhole** camera maps camera coordinates
``(x, y, z)`` to ``K (x/z, y/z, 1)``; an **orthographic** camera (the virtual views) to
``K (x, y, 1)``, with ``fx, fy`` in pixels per metre. Depth is ``z`` for both. Functions take an
optional ``orthographic`` mask over the batch dimensions; ``None`` means every camera is pinhole.
"""

from __future__ import annotations

import torch
from jaxtyping import Bool, Float
from torch import Tensor

__all__ = ["pixel_grid", "project_points", "unproject_depth", "world_to_camera_depth"]


def pixel_grid(
    height: int, width: int, *, device: torch.device | None = None, dtype: torch.dtype = torch.float32
) -> Float[Tensor, "H W 3"]:
    """Homogeneous pixel-centre coordinates ``(u + 0.5, v + 0.5, 1)`` for every pixel."""
    v, u = torch.meshgrid(
        torch.arange(height, device=device, dtype=dtype) + 0.5,
        torch.arange(width, device=device, dtype=dtype) + 0.5,
        indexing="ij",
    )
    return torch.stack([u, v, torch.ones_like(u)], dim=-1)  # (H, W, 3)


def unproject_depth(
    depth: Float[Tensor, "*B 1 H W"],
    intrinsics: Float[Tensor, "*B 3 3"],
    cam_to_world: Float[Tensor, "*B 4 4"],
    orthographic: Bool[Tensor, "*B"] | None = None,
) -> Float[Tensor, "*B 3 H W"]:
    """World coordinates of every pixel: ``[x y z 1]^T = E (d K^-1 [u v 1]^T || 1)`` (pinhole), or
    ``E (K^-1 [u v 1]^T with z := d || 1)`` (orthographic).

    Pixels with depth 0 (invalid) map to the camera's principal ray at zero depth; callers mask
    them with ``depth > 0``.
    """
    h, w = depth.shape[-2:]
    grid = pixel_grid(h, w, device=depth.device, dtype=depth.dtype)  # (H, W, 3)
    rays = torch.einsum("...ij,hwj->...ihw", torch.linalg.inv(intrinsics), grid)  # (*B, 3, H, W), z = 1
    cam = rays * depth  # (*B, 3, H, W)
    if orthographic is not None:
        ortho = torch.cat([rays[..., :2, :, :], depth], dim=-3)  # (*B, 3, H, W)
        cam = torch.where(orthographic[..., None, None, None], ortho, cam)
    rot, trans = cam_to_world[..., :3, :3], cam_to_world[..., :3, 3]
    return torch.einsum("...ij,...jhw->...ihw", rot, cam) + trans[..., :, None, None]  # (*B, 3, H, W)


def world_to_camera_depth(
    xyz: Float[Tensor, "*B 3 H W"], cam_to_world: Float[Tensor, "*B 4 4"]
) -> Float[Tensor, "*B 1 H W"]:
    """Depth along the optical axis of world points ``xyz`` seen from the camera ``cam_to_world``."""
    world_to_cam = torch.linalg.inv(cam_to_world)
    rot, trans = world_to_cam[..., 2:3, :3], world_to_cam[..., 2:3, 3]
    return torch.einsum("...ij,...jhw->...ihw", rot, xyz) + trans[..., :, None, None]  # (*B, 1, H, W)


def project_points(
    points: Float[Tensor, "*B N 3"],
    intrinsics: Float[Tensor, "*B 3 3"],
    cam_to_world: Float[Tensor, "*B 4 4"],
    orthographic: Bool[Tensor, "*B"] | None = None,
) -> tuple[Float[Tensor, "*B N 2"], Float[Tensor, "*B N"], Bool[Tensor, "*B N"]]:
    """Project world points to continuous pixel coordinates.

    Returns:
        ``(uv, depth, in_front)``: pixel coordinates in the continuous image plane (pixel ``i``
        spans ``[i, i + 1)``), depth along the optical axis, and whether the point is in front of
        the camera.
    """
    world_to_cam = torch.linalg.inv(cam_to_world)
    cam = torch.einsum("...ij,...nj->...ni", world_to_cam[..., :3, :3], points) + world_to_cam[..., None, :3, 3]
    z = cam[..., 2]  # (*B, N)
    in_front = z > 1e-6
    if orthographic is not None:
        planar = torch.cat([cam[..., :2], torch.ones_like(cam[..., 2:])], dim=-1)  # (*B, N, 3)
        cam = torch.where(orthographic[..., None, None], planar, cam)
        z_div = torch.where(orthographic[..., None], torch.ones_like(z), z)
    else:
        z_div = z
    pix = torch.einsum("...ij,...nj->...ni", intrinsics, cam)  # (*B, N, 3)
    uv = pix[..., :2] / z_div.clamp_min(1e-6)[..., None]  # (*B, N, 2)
    return uv, z, in_front
