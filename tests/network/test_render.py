"""The orthographic virtual views: exact pixels and depths, round trips, the zoom, empty clouds."""

from __future__ import annotations

import pytest
import torch
from torch.testing import assert_close

from spatialactor_core.config.base import VirtualViewsConfig
from spatialactor_core.geometry import project_points, unproject_depth
from spatialactor_core.render import NEAR, EmptyCloudError, VirtualViews, ortho_cameras, render_points
from spatialactor_core.testing import perfect_heatmap, tiny_batch
from spatialactor_core.workspace import DEFAULT_WORKSPACE_BOUNDS

BOX = ((0.0, -0.5, 0.0), (1.0, 0.5, 1.0))  # a 1 m cube: 0.1 m per pixel at 10 px


def _cameras(size: int = 10) -> tuple[torch.Tensor, torch.Tensor]:
    return ortho_cameras(("top", "front", "side"), torch.tensor([0.5, 0.0, 0.5]), 1.0, size)


def test_points_land_on_the_exact_pixels_and_depths() -> None:
    k, pose = _cameras()
    # x 0.75 (away from the robot), y 0.15 (to the robot's left), z 0.35.
    point = torch.tensor([[[0.75, 0.15, 0.35]]])
    colour = torch.tensor([[[0.2, 0.4, 0.6]]])
    rgb, depth, xyz = render_points(point, colour, torch.ones(1, 1, dtype=torch.bool), k, pose, 10)
    # top: right = -y, down = -x, looking -z from above the cube; the plane sits NEAR above z = 1.
    # front: right = +y, down = -z, looking -x from beyond x = 1.  side: right = +x, down = -z, looking +y.
    expected = {0: ((3, 2), 0.65), 1: ((6, 6), 0.25), 2: ((7, 6), 0.65)}  # view: ((u, v), depth - NEAR)
    for view, ((u, v), d) in expected.items():
        hits = (depth[0, view, 0] > 0).nonzero().tolist()
        assert hits == [[v, u]], (view, hits)
        assert depth[0, view, 0, v, u].item() == pytest.approx(d + NEAR, abs=1e-6)
        assert_close(rgb[0, view, :, v, u], colour[0, 0])
        assert_close(xyz[0, view, :, v, u], point[0, 0])
    assert (rgb.flatten(3).amax(-1) == colour[0, 0]).all()  # only that pixel is coloured


def test_the_z_buffer_keeps_the_nearest_point() -> None:
    k, pose = _cameras()
    high, low = [0.55, 0.05, 0.8], [0.55, 0.05, 0.2]  # one above the other: the top view sees the high one
    points = torch.tensor([[low, high]])
    colours = torch.tensor([[[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]])
    rgb, depth, _ = render_points(points, colours, torch.ones(1, 2, dtype=torch.bool), k, pose, 10)
    top = depth[0, 0, 0]
    v, u = (top > 0).nonzero()[0].tolist()
    assert top[v, u].item() == pytest.approx(NEAR + 0.2, abs=1e-6)
    assert_close(rgb[0, 0, :, v, u], torch.tensor([0.0, 1.0, 0.0]))


def test_a_rendered_pixel_and_its_depth_unproject_to_its_point() -> None:
    obs, _ = tiny_batch(B=2, V=3, H=32)
    views = VirtualViews(DEFAULT_WORKSPACE_BOUNDS, VirtualViewsConfig(), 32)
    out = views(obs)
    assert out.orthographic.all() and out.image_size == (32, 32)
    valid = out.depth > 0  # (B, V, 1, H, W)
    assert valid.float().mean() > 0.1
    back = unproject_depth(out.depth, out.intrinsics, out.cam_to_world, out.orthographic)  # (B, V, 3, H, W)
    err = (back - out.points).norm(dim=2)[valid[:, :, 0]]
    # A point lies somewhere in its pixel, the unprojection at the pixel centre: within half a diagonal.
    pixel = views.side / 32
    assert err.max() <= pixel * 0.5 * 2**0.5 + 1e-5
    uv, _, in_front = project_points(
        out.points.flatten(3).transpose(-1, -2), out.intrinsics, out.cam_to_world, out.orthographic
    )  # (B, V, H*W, 2)
    pix = torch.stack(torch.meshgrid(torch.arange(32), torch.arange(32), indexing="ij"), -1).flatten(0, 1)  # (H*W, 2) v, u
    mask = valid.flatten(2)[:, :, 0]  # (B, V, H*W)
    assert (uv.floor().long()[..., [1, 0]] == pix)[mask].all()
    assert in_front[mask].all()


def test_the_zoom_and_its_inverse_agree_and_magnify() -> None:
    views = VirtualViews(DEFAULT_WORKSPACE_BOUNDS, VirtualViewsConfig(), 32, zoom=4.0)
    centre = torch.tensor([[0.6, 0.1, 0.05], [0.5, -0.2, 0.1]])
    pts = torch.tensor([[0.61, 0.12, 0.03], [0.45, -0.21, 0.2]])
    zoomed = views.zoom_points(pts, centre)
    assert_close(views.unzoom(zoomed, centre), pts)
    assert_close(zoomed - views.centre, 4.0 * (pts - centre))
    assert_close(views.zoom_points(centre, centre), views.centre.expand(2, 3))


def test_a_zoomed_view_shows_only_the_cube_around_the_centre() -> None:
    obs, target = tiny_batch(B=2, V=3, H=32)
    views = VirtualViews(DEFAULT_WORKSPACE_BOUNDS, VirtualViewsConfig(), 32, zoom=4.0)
    out = views(obs, target.xyz)
    valid = out.depth[:, :, 0] > 0  # (B, V, H, W)
    world = views.unzoom(out.points.permute(0, 1, 3, 4, 2)[valid].view(-1, 3), target.xyz[valid.nonzero()[:, 0]])
    near = (world - target.xyz[valid.nonzero()[:, 0]]).abs().amax(-1)
    assert near.max() <= views.side / 8 + 1e-5  # half the cube's side over the zoom


def test_a_perfect_heatmap_on_virtual_views_lifts_to_the_target() -> None:
    from spatialactor_builtins.config import HeatmapSE3Config
    from spatialactor_builtins.head import HeatmapSE3Head

    obs, target = tiny_batch(B=2, V=3, H=32)
    out = VirtualViews(DEFAULT_WORKSPACE_BOUNDS, VirtualViewsConfig(), 64)(obs)
    head = HeatmapSE3Head(16, 8, DEFAULT_WORKSPACE_BOUNDS, HeatmapSE3Config())
    xyz = head.lift(perfect_heatmap(out, target.xyz), out)
    assert (xyz - target.xyz).norm(dim=-1).max() < 0.01


def test_an_empty_cloud_is_a_clear_error() -> None:
    obs, _ = tiny_batch(B=2, V=3, H=16)
    from dataclasses import replace

    empty = replace(obs, depth=obs.depth.clone())
    empty.depth[1] = 0.0
    with pytest.raises(EmptyCloudError, match=r"sample\(s\) \[1\].*no valid depth point inside the workspace box"):
        VirtualViews(DEFAULT_WORKSPACE_BOUNDS, VirtualViewsConfig(), 16)(empty)
    # A zoomed view around a point far from everything (a first stage gone wrong) is empty, not an error.
    far = torch.tensor([[5.0, 5.0, 5.0], [5.0, 5.0, 5.0]])
    zoomed = VirtualViews(DEFAULT_WORKSPACE_BOUNDS, VirtualViewsConfig(), 16, zoom=4.0)(obs, far)
    assert (zoomed.depth == 0).all() and (zoomed.rgb == 0).all()


def test_splatting_fills_the_neighbours_and_keeps_the_nearest() -> None:
    k, pose = _cameras()
    point = torch.tensor([[[0.55, 0.05, 0.55]]])
    _, depth, _ = render_points(point, torch.ones(1, 1, 3), torch.ones(1, 1, dtype=torch.bool), k, pose, 10, splat=1)
    assert ((depth[0, :, 0] > 0).sum(dim=(-1, -2)) == 9).all()


def test_camera_features_travel_with_their_pixels_into_the_views() -> None:
    """A feature map that holds each camera pixel's own world point, carried into the views, is the
    cell-wise mean of the rendered points; a cell the cloud leaves empty is 0."""
    obs, _ = tiny_batch(B=2, V=3, H=24)
    views = VirtualViews(DEFAULT_WORKSPACE_BOUNDS, VirtualViewsConfig(), 32)
    features = obs.world_points()  # (B, Vc, 3, H, W): full resolution, a feature per pixel
    grid, supersample = 8, 4
    carried = views.splat_features(obs, {"xyz": features}, {"xyz": grid}, supersample=supersample)["xyz"]
    assert carried.shape == (2, 3, 3, grid, grid)
    k, pose = ortho_cameras(views.cfg.views, views.centre, views.side, grid * supersample)
    xyz, valid = views.cloud(obs)
    _, depth, points = render_points(xyz, xyz, valid, k, pose, grid * supersample)
    hit = (depth > 0).float().flatten(0, 1)  # (B*V, 1, 32, 32)
    total = torch.nn.functional.avg_pool2d(points.flatten(0, 1) * hit, supersample)
    count = torch.nn.functional.avg_pool2d(hit, supersample)
    expected = torch.where(count > 0, total / count.clamp_min(1e-12), torch.zeros(()))
    assert_close(carried.flatten(0, 1), expected)
    assert (count == 0).any() and (count > 0).mean(dtype=torch.float) > 0.1

    # coarser camera maps (stride 4): each pixel reads its own cell, so a map constant per camera
    # image gives that constant wherever the image's points win
    marks = torch.arange(6, dtype=torch.float).view(2, 3, 1, 1, 1).expand(2, 3, 1, 6, 6)
    fine = marks.repeat_interleave(4, -1).repeat_interleave(4, -2)  # the same marks at full resolution
    both = views.splat_features(obs, {"coarse": marks, "fine": fine}, {"coarse": grid, "fine": grid}, supersample=1)
    by_camera, owner = both["coarse"], both["fine"]  # (B, V, 1, 8, 8) each
    assert_close(by_camera, owner)
    assert set(by_camera[0].unique().tolist()) <= {0.0, 1.0, 2.0}  # sample 0 reads its own cameras only
    assert set(by_camera[1].unique().tolist()) <= {0.0, 3.0, 4.0, 5.0}


def test_zoomed_features_come_from_the_zoomed_cube_only() -> None:
    obs, _ = tiny_batch(B=1, V=3, H=24)
    views = VirtualViews(DEFAULT_WORKSPACE_BOUNDS, VirtualViewsConfig(), 32, zoom=4.0)
    centre = obs.world_points()[0, 0, :, 12, 12][None]  # a point the first camera sees
    carried = views.splat_features(obs, {"xyz": obs.world_points()}, {"xyz": 8}, centre)["xyz"]  # winners' mean points
    cells = carried.norm(dim=2) > 0  # (B, V, 8, 8)
    assert cells.any() and not cells.all()
    inside = ((carried - centre.view(1, 1, 3, 1, 1)).abs() <= views.side / 2 / views.zoom + 1e-6).all(dim=2)
    assert inside[cells].all()  # each is a mean of points within the zoomed cube around the centre
