"""Camera geometry and rotation conventions of the network."""

from __future__ import annotations

import math

import pytest
import torch
from torch.testing import assert_close

from spatialactor_core.geometry import project_points, unproject_depth
from spatialactor_core.pipeline import token_points
from spatialactor_core.rotation import (
    bins_to_euler,
    euler_to_bins,
    euler_to_matrix,
    euler_to_quat,
    matrix_to_quat,
    quat_to_euler,
    quat_to_matrix,
)
from spatialactor_core.testing import look_at, tiny_batch


def test_unprojection_lands_on_known_points() -> None:
    # A camera at (0, 0, 2) looking straight down (-z); f = 10, principal point (2, 2), 4x4 image.
    pose = look_at(torch.tensor([0.0, 0.0, 2.0]), torch.tensor([0.0, 1e-4, 0.0]))
    k = torch.tensor([[10.0, 0.0, 2.0], [0.0, 10.0, 2.0], [0.0, 0.0, 1.0]])
    depth = torch.full((1, 4, 4), 2.0)
    xyz = unproject_depth(depth, k, pose)  # (3, 4, 4)
    # Pixel (u=1, v=2) has centre (1.5, 2.5): camera ray (-0.05, 0.05, 1) * 2 = (-0.1, 0.1, 2).
    cam = torch.tensor([-0.1, 0.1, 2.0])
    expected = pose[:3, :3] @ cam + pose[:3, 3]
    assert_close(xyz[:, 2, 1], expected, atol=1e-5, rtol=0)
    assert_close(xyz[2], torch.zeros(4, 4), atol=1e-3, rtol=0)  # every point is on the ground plane z = 0
    uv, z, in_front = project_points(xyz[:, 2, 1][None], k, pose)
    assert_close(uv[0], torch.tensor([1.5, 2.5]), atol=1e-4, rtol=0)
    assert in_front.all() and z.item() == pytest.approx(2.0, abs=1e-5)


def test_tiny_scene_is_geometrically_consistent() -> None:
    obs, target = tiny_batch(B=2, V=3, H=32, seed=1)
    xyz = unproject_depth(obs.depth, obs.intrinsics, obs.cam_to_world)  # (B, V, 3, H, W)
    valid = obs.depth[:, :, 0] > 0
    assert valid.float().mean() > 0.25
    pts = xyz.permute(0, 1, 3, 4, 2)  # (B, V, H, W, 3)
    ball_centre = target.xyz - torch.stack([torch.zeros(2), torch.zeros(2), target.xyz[:, 2] / 2], -1)
    radius = target.xyz[:, 2] / 2
    on_table = pts[..., 2].abs() < 1e-4
    on_ball = ((pts - ball_centre[:, None, None, None]).norm(dim=-1) - radius[:, None, None, None]).abs() < 1e-4
    assert (on_table | on_ball)[valid].all()
    assert on_ball[valid].any()
    uv, _, in_front = project_points(target.xyz[:, None, None].expand(2, 3, 1, 3), obs.intrinsics, obs.cam_to_world)
    assert in_front.all() and ((uv >= 0) & (uv < 32)).all()  # the target is visible in every view


def test_token_points_average_valid_pixels_only() -> None:
    xyz = torch.arange(2 * 3 * 4 * 4, dtype=torch.float32).view(2, 3, 4, 4)
    valid = torch.ones(2, 1, 4, 4, dtype=torch.bool)
    valid[0, 0, :2, :2] = False  # token (0, 0) of sample 0 has no valid pixel
    valid[1, 0, 0, 2] = False  # token (0, 1) of sample 1 has three
    pts = token_points(xyz, valid, (2, 2))  # (2, 4, 3)
    assert_close(pts[0, 0], torch.zeros(3))
    expected = xyz[1, :, [0, 1, 1], [3, 2, 3]].mean(-1)
    assert_close(pts[1, 1], expected)
    assert_close(pts[0, 3], xyz[0, :, 2:, 2:].mean((-2, -1)))


def test_euler_matches_scipy_extrinsic_xyz() -> None:
    rotation = pytest.importorskip("scipy.spatial.transform").Rotation
    g = torch.Generator().manual_seed(0)
    euler = (torch.rand(64, 3, generator=g) - 0.5) * torch.tensor([360.0, 170.0, 360.0])
    ref = rotation.from_euler("xyz", euler.double().numpy(), degrees=True)
    assert_close(euler_to_matrix(euler.double()), torch.from_numpy(ref.as_matrix()), atol=1e-9, rtol=0)
    quat = euler_to_quat(euler.double())
    ref_q = torch.from_numpy(ref.as_quat()[:, [3, 0, 1, 2]])
    ref_q = torch.where(ref_q[:, :1] < 0, -ref_q, ref_q)
    assert_close(quat, ref_q, atol=1e-9, rtol=0)
    assert_close(quat_to_euler(quat), euler.double(), atol=1e-6, rtol=0)
    assert_close(quat_to_matrix(quat), euler_to_matrix(euler.double()), atol=1e-9, rtol=0)
    assert_close(matrix_to_quat(quat_to_matrix(-quat)), quat, atol=1e-9, rtol=0)


def test_bins_round_to_nearest_centre_and_wrap() -> None:
    angles = torch.tensor([[-180.0, 0.0, 179.9], [2.4, 2.6, 180.0]])
    bins = euler_to_bins(angles, 72)
    assert bins.tolist() == [[0, 36, 0], [36, 37, 0]]
    assert_close(bins_to_euler(torch.tensor([0, 36, 71]), 72), torch.tensor([-180.0, 0.0, 175.0]))
    centres = bins_to_euler(torch.arange(72), 72)
    assert (euler_to_bins(centres, 72) == torch.arange(72)).all()
    assert math.isclose(float(centres.max()), 175.0)
