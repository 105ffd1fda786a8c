"""Frame invariants on real ManiSkill demonstrations of every task of the suite.

The workspace box, the cameras, the targets, the heatmap lift, the augmentation and the entangled
baseline's normalisation must agree on real data, not only on synthetic fixtures: a box in the
wrong frame once made every success rate 0 % while the training loss fell.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

pytestmark = pytest.mark.sim

pytest.importorskip("mani_skill")


@pytest.fixture(scope="module")
def demos(tmp_path_factory):
    """One demo (variation 0) of every task of the core suite."""
    from spatialactor_core.sim.demos import generate_demos

    root = tmp_path_factory.mktemp("frames") / "core"
    # worker processes: PhysX keeps hidden state across episodes in one process, and later tests
    # compare this process's episodes with fresh processes'
    summary = generate_demos("core", 1, root, workers=2, variations=[0], progress=False)
    assert summary["units_given_up"] == 0
    return root


@pytest.fixture(scope="module")
def dataset(demos):
    from spatialactor_core.data.dataset import KeyframeDataset

    return KeyframeDataset(demos)


@pytest.fixture(scope="module")
def batches(dataset):
    from spatialactor_core.data.dataset import collate

    return [collate([dataset[i] for i in range(s, min(s + 8, len(dataset)))]) for s in range(0, len(dataset), 8)]


def test_every_task_contributes_keyframes(dataset):
    from spatialactor_core.suites import suite_task_ids

    tasks = {t for t, _ in dataset.target_positions()}
    assert tasks == set(suite_task_ids("core"))


def test_targets_and_recorded_workspace_agree_with_the_default_bounds(dataset):
    from spatialactor_core.config.base import ModelConfig
    from spatialactor_core.workspace import DEFAULT_WORKSPACE_BOUNDS, check_targets_inside

    assert ModelConfig().workspace_bounds == DEFAULT_WORKSPACE_BOUNDS
    recorded = dataset.recorded_workspaces()
    assert set(recorded) == {t for t, _ in dataset.target_positions()}
    for box in recorded.values():
        np.testing.assert_allclose(np.asarray(box), np.asarray(DEFAULT_WORKSPACE_BOUNDS), atol=1e-5)
    check_targets_inside(dataset.target_positions(), DEFAULT_WORKSPACE_BOUNDS, recorded=recorded)


def test_every_target_projects_into_at_least_two_views(batches):
    from spatialactor_core.geometry import project_points

    for obs, tgt in batches:
        b, v = obs.batch_size, obs.num_views
        uv, _, in_front = project_points(tgt["xyz"][:, None, None].expand(b, v, 1, 3), obs.intrinsics, obs.cam_to_world)
        h, w = obs.image_size
        seen = in_front[..., 0] & (uv[..., 0, 0] >= 0) & (uv[..., 0, 0] < w) & (uv[..., 0, 1] >= 0) & (uv[..., 0, 1] < h)
        counts = seen.sum(dim=1)  # (B,)
        assert (counts >= 2).all(), list(zip(tgt["episode_id"], tgt["keyframe_index"].tolist(), counts.tolist()))


def test_a_perfect_heatmap_lifts_to_within_1cm_on_every_task(catalog, batches):
    from spatialactor_core.testing import perfect_heatmap

    policy = catalog.build(catalog.config("spatialactor", preset="tiny").pipeline)
    worst: dict[str, float] = {}
    for obs, tgt in batches:
        xyz = policy.head.lift(perfect_heatmap(obs, tgt["xyz"]), obs)
        err = (xyz - tgt["xyz"]).norm(dim=-1)  # (B,)
        for task, e in zip(tgt["task"], err.tolist(), strict=True):
            worst[task] = max(worst.get(task, 0.0), e)
    assert len(worst) == 8
    assert max(worst.values()) < 0.01, {t: round(100 * e, 2) for t, e in worst.items()}


@pytest.mark.parametrize("zoom", [1.0, 4.0])
def test_a_perfect_heatmap_on_the_virtual_views_lifts_to_within_1cm_on_every_task(catalog, batches, zoom):
    """The cameras' cloud rendered into orthographic views (zoomed x4 around a point 3 cm off the
    target for the second stage): a Gaussian at the target's projection lifts back onto it."""
    from spatialactor_core.config.base import VirtualViewsConfig
    from spatialactor_core.render import VirtualViews
    from spatialactor_core.testing import perfect_heatmap
    from spatialactor_core.workspace import DEFAULT_WORKSPACE_BOUNDS

    policy = catalog.build(catalog.config("spatialactor", preset="tiny").pipeline)
    views = VirtualViews(DEFAULT_WORKSPACE_BOUNDS, VirtualViewsConfig(), 128, zoom=zoom)
    worst: dict[str, float] = {}
    for obs, tgt in batches:
        centre = None if zoom == 1.0 else tgt["xyz"] + torch.tensor([0.03, -0.02, 0.01])
        seen = views(obs, centre)
        xyz = tgt["xyz"] if centre is None else views.zoom_points(tgt["xyz"], centre)
        lifted = policy.head.lift(perfect_heatmap(seen, xyz), seen)
        if centre is not None:
            lifted = views.unzoom(lifted, centre)
        for task, e in zip(tgt["task"], (lifted - tgt["xyz"]).norm(dim=-1).tolist(), strict=True):
            worst[task] = max(worst.get(task, 0.0), e)
    assert len(worst) == 8
    assert max(worst.values()) < 0.01, {t: round(100 * e, 2) for t, e in worst.items()}


def test_the_unprojected_depth_at_the_target_pixel_lies_near_the_object(batches):
    """Depth units, intrinsics and extrinsics agree: the first keyframe's target (a grasp or
    push pose at the object) has observed points within a few centimetres."""
    from spatialactor_core.geometry import unproject_depth

    for obs, tgt in batches:
        first = tgt["keyframe_index"] == 0
        if not first.any():
            continue
        xyz = unproject_depth(obs.depth, obs.intrinsics, obs.cam_to_world)  # (B, V, 3, H, W)
        pts = xyz.permute(0, 1, 3, 4, 2).reshape(obs.batch_size, -1, 3)  # (B, V*H*W, 3)
        valid = (obs.depth > 0).reshape(obs.batch_size, -1)
        d = (pts - tgt["xyz"][:, None]).norm(dim=-1).masked_fill(~valid, float("inf")).amin(dim=1)  # (B,)
        assert (d[first] < 0.06).all(), d[first]


def test_augmented_cloud_and_target_move_together_and_stay_inside(catalog, batches):
    from spatialactor_core.geometry import unproject_depth
    from spatialactor_core.rotation import quat_to_matrix
    from spatialactor_core.training.augment import SE3Augmentation
    from spatialactor_core.workspace import DEFAULT_WORKSPACE_BOUNDS

    train = catalog.config("spatialactor", preset="tiny").train
    aug = SE3Augmentation(train.aug_translation, train.aug_yaw_deg, DEFAULT_WORKSPACE_BOUNDS)
    lo, hi = torch.tensor(DEFAULT_WORKSPACE_BOUNDS[0]), torch.tensor(DEFAULT_WORKSPACE_BOUNDS[1])
    gen = torch.Generator().manual_seed(0)
    fallbacks = total = 0
    for obs, tgt in batches:
        moved_obs, xyz, quat, fell_back = aug(obs, tgt["xyz"], tgt["quat"], gen)
        fallbacks, total = fallbacks + int(fell_back.sum()), total + len(fell_back)
        assert ((xyz >= lo) & (xyz <= hi)).all()
        before = unproject_depth(obs.depth, obs.intrinsics, obs.cam_to_world)  # (B, V, 3, H, W)
        after = unproject_depth(moved_obs.depth, moved_obs.intrinsics, moved_obs.cam_to_world)
        valid = obs.depth > 0  # (B, V, 1, H, W)
        # a rigid motion: every point keeps its distance to the target
        d0 = (before - tgt["xyz"][:, None, :, None, None]).norm(dim=2, keepdim=True)
        d1 = (after - xyz[:, None, :, None, None]).norm(dim=2, keepdim=True)
        assert (d0 - d1).abs()[valid].max() < 1e-4
        moved = ~fell_back
        if moved.any():  # the cloud really moved with the target
            shift = (after - before).norm(dim=2, keepdim=True)[moved][valid[moved]]
            assert shift.mean() > 1e-3
        assert (torch.linalg.det(quat_to_matrix(quat)) > 0.999).all()
    assert fallbacks / total <= 0.05


def test_augmented_proprio_tcp_keeps_its_pose_to_the_wrist_camera_and_target(batches):
    """On real demos: with ``tcp`` set, the proprio TCP moves as the scene does, so its pose relative
    to the wrist camera (mounted on the hand) and its offset to the moved target are unchanged."""
    from spatialactor_core.rotation import quat_to_matrix
    from spatialactor_core.sensors import CAMERA_NAMES, PROPRIO_LAYOUT
    from spatialactor_core.training.augment import SE3Augmentation
    from spatialactor_core.workspace import DEFAULT_WORKSPACE_BOUNDS

    xyz_at, quat_at = PROPRIO_LAYOUT["tcp_xyz"], PROPRIO_LAYOUT["tcp_quat"]
    aug = SE3Augmentation(0.125, 45.0, DEFAULT_WORKSPACE_BOUNDS, tcp=(xyz_at, quat_at))
    wrist = CAMERA_NAMES.index("wrist")
    gen = torch.Generator().manual_seed(0)

    def tcp_pose(proprio):
        pose = torch.eye(4).repeat(proprio.shape[0], 1, 1)  # (B, 4, 4)
        pose[:, :3, :3], pose[:, :3, 3] = quat_to_matrix(proprio[:, quat_at]), proprio[:, xyz_at]
        return pose

    for obs, tgt in batches:
        moved, xyz, _, fell_back = aug(obs, tgt["xyz"], tgt["quat"], gen)
        before = torch.linalg.inv(tcp_pose(obs.proprio)) @ obs.cam_to_world[:, wrist]  # (B, 4, 4)
        after = torch.linalg.inv(tcp_pose(moved.proprio)) @ moved.cam_to_world[:, wrist]
        assert (before - after).abs().max() < 1e-4
        assert before[:, :3, 3].norm(dim=-1).max() < 0.2  # the wrist camera is on the hand
        d0 = (obs.proprio[:, xyz_at] - tgt["xyz"]).norm(dim=-1)
        d1 = (moved.proprio[:, xyz_at] - xyz).norm(dim=-1)
        assert (d0 - d1).abs().max() < 1e-4
        if (~fell_back).any():
            assert (moved.proprio[~fell_back][:, xyz_at] - obs.proprio[~fell_back][:, xyz_at]).norm(dim=-1).mean() > 1e-3


def test_entangled_xyz_normalisation_is_inside_unit_cube_for_points_in_the_box(catalog, batches):
    from spatialactor_core.geometry import unproject_depth
    from spatialactor_core.workspace import DEFAULT_WORKSPACE_BOUNDS

    policy = catalog.build(catalog.config("rvt2-baseline", preset="tiny").pipeline)
    lo, hi = (torch.tensor(c).view(1, 3, 1, 1) for c in DEFAULT_WORKSPACE_BOUNDS)
    inside_share = []
    for obs, _ in batches:
        depth = obs.depth.flatten(0, 1)  # (B*V, 1, H, W)
        xyz = unproject_depth(depth, obs.intrinsics.flatten(0, 1), obs.cam_to_world.flatten(0, 1))
        norm = policy.geometry.normalised_points(xyz, depth)  # (B*V, 3, H, W)
        inside = ((xyz >= lo) & (xyz <= hi)).all(dim=1, keepdim=True) & (depth > 0)  # (B*V, 1, H, W)
        assert norm.permute(0, 2, 3, 1)[inside[:, 0]].abs().max() <= 1.0 + 1e-5
        inside_share.append(inside.float().sum() / (depth > 0).float().sum())
    # the box holds most of what the cameras see (table, objects, robot), not a sliver of it
    assert float(torch.stack(inside_share).mean()) > 0.5
