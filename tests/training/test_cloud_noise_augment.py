"""The paper's noise lives on the cloud, and a carried cloud moves with the SE(3) augmentation."""

from __future__ import annotations

from dataclasses import replace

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


def test_the_augmentation_moves_the_proprio_tcp_pose_only_when_asked() -> None:
    from spatialactor_core.rotation import quat_to_matrix
    from spatialactor_core.sensors import PROPRIO_DIM, PROPRIO_LAYOUT

    obs, target = tiny_batch(B=2, V=3, H=24)
    proprio = torch.randn(2, PROPRIO_DIM)
    proprio[:, PROPRIO_LAYOUT["tcp_quat"]] = torch.nn.functional.normalize(torch.randn(2, 4), dim=-1)
    obs = replace(obs, proprio=proprio)
    quat = torch.tensor([[1.0, 0.0, 0.0, 0.0]]).expand(2, 4)
    tcp = (PROPRIO_LAYOUT["tcp_xyz"], PROPRIO_LAYOUT["tcp_quat"])
    kept, *_ = SE3Augmentation(0.1, 30.0, DEFAULT_WORKSPACE_BOUNDS)(obs, target.xyz, quat, torch.Generator().manual_seed(1))
    assert torch.equal(kept.proprio, proprio)
    moved, *_ = SE3Augmentation(0.1, 30.0, DEFAULT_WORKSPACE_BOUNDS, tcp=tcp)(obs, target.xyz, quat, torch.Generator().manual_seed(1))
    motion = moved.cam_to_world[:, 0] @ torch.linalg.inv(obs.cam_to_world[:, 0])  # (B, 4, 4)
    assert not torch.allclose(motion, torch.eye(4).expand(2, 4, 4), atol=1e-3)
    xyz_at, quat_at = tcp
    assert_close(moved.proprio[:, xyz_at], torch.einsum("bij,bj->bi", motion[:, :3, :3], proprio[:, xyz_at]) + motion[:, :3, 3])
    assert_close(quat_to_matrix(moved.proprio[:, quat_at]), motion[:, :3, :3] @ quat_to_matrix(proprio[:, quat_at]), atol=1e-5, rtol=0)
    untouched = torch.ones(PROPRIO_DIM, dtype=torch.bool)
    untouched[xyz_at], untouched[quat_at] = False, False
    assert torch.equal(moved.proprio[:, untouched], proprio[:, untouched])
