"""The paper's noise lives on the cloud, and a carried cloud moves with the SE(3) augmentation."""

from __future__ import annotations

import torch
from torch.testing import assert_close

from spatialactor_core.data.noise import apply_depth_noise
from spatialactor_core.geometry import unproject_depth
from spatialactor_core.testing import tiny_batch
from spatialactor_core.training.augment import SE3Augmentation
from spatialactor_core.workspace import DEFAULT_WORKSPACE_BOUNDS


def test_point_noise_moves_points_off_their_camera_rays() -> None:
    obs, _ = tiny_batch(B=2, V=3, H=24)
    noisy = apply_depth_noise(obs, "heavy", torch.Generator().manual_seed(0))
    assert noisy.points is not None
    keep = noisy.depth > 0  # (B, V, 1, H, W)
    along_ray = unproject_depth(noisy.depth, noisy.intrinsics, noisy.cam_to_world)
    off_ray = (noisy.points - along_ray).norm(dim=2, keepdim=True)[keep]
    moved = (noisy.points - obs.world_points()).norm(dim=2, keepdim=True)[keep]
    assert (moved > 1e-4).float().mean() > 0.5  # heavy: 80 % of the points are noised
    assert (off_ray > 1e-3).float().mean() > 0.5  # ... in 3D, not only along the ray
    assert (noisy.points.abs().sum(dim=2, keepdim=True)[~keep] == 0).all()
    assert apply_depth_noise(obs, "holes", torch.Generator().manual_seed(0)).points is None


def test_the_augmentation_moves_a_carried_cloud_with_the_cameras_and_target() -> None:
    obs, target = tiny_batch(B=2, V=3, H=24)
    noisy = apply_depth_noise(obs, "light", torch.Generator().manual_seed(0))
    quat = torch.tensor([[1.0, 0.0, 0.0, 0.0]]).expand(2, 4)
    aug = SE3Augmentation(0.1, 30.0, DEFAULT_WORKSPACE_BOUNDS)
    moved, xyz, _, fell_back = aug(noisy, target.xyz, quat, torch.Generator().manual_seed(1))
    assert not fell_back.any()
    motion = moved.cam_to_world[:, 0] @ torch.linalg.inv(noisy.cam_to_world[:, 0])  # (B, 4, 4)
    expected = torch.einsum("bij,bvjhw->bvihw", motion[:, :3, :3], noisy.points) + motion[:, None, :3, 3, None, None]
    assert_close(moved.points, expected, atol=1e-5, rtol=0)
    assert_close(xyz, torch.einsum("bij,bj->bi", motion[:, :3, :3], target.xyz) + motion[:, :3, 3], atol=1e-5, rtol=0)
    assert not torch.allclose(moved.points, noisy.points)
