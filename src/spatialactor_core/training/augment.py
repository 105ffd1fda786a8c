"""The paper's SE(3) augmentation: one random rigid motion of the scene per sample.

The motion (a yaw about the vertical axis through the workspace centre, then a translation) is
applied to the world frame: each camera's ``cam_to_world`` is premultiplied by it and the target
pose is moved with it (and ``Observation.points``, when the observation carries its cloud). Images
and depth maps are unchanged, so the point cloud each pixel unprojects to moves exactly as the
target does, and features of frozen image encoders can be
cached across augmentations. Proprioception is left as it is, unless ``tcp`` names where the
proprio vector holds the TCP pose (robot-base xyz and wxyz quaternion): then that pose moves with
the scene too, as the gripper in the cloud does (joint positions stay as recorded: no motion of the
world changes them consistently).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import torch
from jaxtyping import Bool, Float
from torch import Tensor

from ..interfaces.types import Observation
from ..rotation import matrix_to_quat, quat_to_matrix

__all__ = ["SE3Augmentation", "random_scene_motion"]


def random_scene_motion(
    batch: int,
    *,
    max_translation: float,
    max_yaw_deg: float,
    centre: Float[Tensor, "3"],
    generator: torch.Generator,
) -> Float[Tensor, "B 4 4"]:
    """Homogeneous motions ``T = Trans(c + t) @ Rz(yaw) @ Trans(-c)`` with uniform ``t`` and ``yaw``."""
    t = (torch.rand(batch, 3, generator=generator) * 2 - 1) * max_translation  # (B, 3)
    yaw = (torch.rand(batch, generator=generator) * 2 - 1) * math.radians(max_yaw_deg)  # (B,)
    c, s = yaw.cos(), yaw.sin()
    rot = torch.zeros(batch, 3, 3)
    rot[:, 0, 0], rot[:, 0, 1], rot[:, 1, 0], rot[:, 1, 1], rot[:, 2, 2] = c, -s, s, c, 1.0
    motion = torch.eye(4).repeat(batch, 1, 1)  # (B, 4, 4)
    motion[:, :3, :3] = rot
    motion[:, :3, 3] = centre + t - torch.einsum("bij,j->bi", rot, centre)
    return motion


@dataclass(frozen=True)
class SE3Augmentation:
    """Random scene motions that keep the target inside the workspace bounds.

    Args:
        max_translation: largest absolute translation per axis, metres (paper: 0.125).
        max_yaw_deg: largest absolute yaw, degrees (paper: 45).
        bounds: workspace ``(min xyz, max xyz)``; the yaw turns about its centre, and a motion that
            would move the target outside is redrawn (up to ``tries`` times, else identity; the
            caller is told which samples fell back, and the trainer reports the fraction).
    """

    max_translation: float
    max_yaw_deg: float
    bounds: tuple[tuple[float, float, float], tuple[float, float, float]]
    tries: int = 10
    tcp: tuple[slice, slice] | None = None
    """``(xyz, quat)`` slices of the TCP pose in ``Observation.proprio``; None leaves proprio alone."""

    @property
    def enabled(self) -> bool:
        return self.max_translation > 0 or self.max_yaw_deg > 0

    def __call__(
        self,
        obs: Observation,
        target_xyz: Float[Tensor, "B 3"],
        target_quat: Float[Tensor, "B 4"],
        generator: torch.Generator,
    ) -> tuple[Observation, Float[Tensor, "B 3"], Float[Tensor, "B 4"], Bool[Tensor, "B"]]:
        """Apply one motion per sample to cameras and targets.

        Returns:
            ``(obs, xyz, quat, fell_back)``: ``fell_back`` marks the samples left unmoved because
            every drawn motion took the target outside the bounds (all False when disabled).
        """
        b = target_xyz.shape[0]
        if not self.enabled:
            return obs, target_xyz, target_quat, torch.zeros(b, dtype=torch.bool)
        lo, hi = torch.tensor(self.bounds[0]), torch.tensor(self.bounds[1])
        centre = (lo + hi) / 2
        motion = torch.eye(4).repeat(b, 1, 1)  # (B, 4, 4)
        pending = torch.ones(b, dtype=torch.bool)
        xyz_cpu = target_xyz.detach().cpu().float()
        for _ in range(self.tries):
            if not pending.any():
                break
            draw = random_scene_motion(
                b, max_translation=self.max_translation, max_yaw_deg=self.max_yaw_deg, centre=centre, generator=generator
            )
            moved = torch.einsum("bij,bj->bi", draw[:, :3, :3], xyz_cpu) + draw[:, :3, 3]  # (B, 3)
            ok = pending & ((moved >= lo) & (moved <= hi)).all(dim=-1)
            motion[ok] = draw[ok]
            pending &= ~ok
        motion = motion.to(target_xyz)
        rot, trans = motion[:, :3, :3], motion[:, :3, 3]
        new_xyz = torch.einsum("bij,bj->bi", rot, target_xyz) + trans  # (B, 3)
        new_quat = matrix_to_quat(rot @ quat_to_matrix(target_quat))  # (B, 4)
        cams = torch.einsum("bij,bvjk->bvik", motion, obs.cam_to_world)  # (B, V, 4, 4)
        points = obs.points
        if points is not None:  # a cloud carried explicitly (e.g. noisy) moves with the cameras
            points = torch.einsum("bij,bvjhw->bvihw", rot, points) + trans[:, None, :, None, None]
        proprio = obs.proprio
        if self.tcp is not None:
            proprio = proprio.clone()
            xyz_at, quat_at = self.tcp
            proprio[:, xyz_at] = torch.einsum("bij,bj->bi", rot, proprio[:, xyz_at]) + trans
            proprio[:, quat_at] = matrix_to_quat(rot @ quat_to_matrix(proprio[:, quat_at]))
        return replace(obs, cam_to_world=cams, points=points, proprio=proprio), new_xyz, new_quat, pending
