"""The heatmap head: convex upsampling, the 3D lift, the losses and decoding."""

from __future__ import annotations

import pytest
import torch
from torch.testing import assert_close

from spatialactor_builtins.config import HeatmapSE3Config
from spatialactor_builtins.head import ConvexUp, build_heatmap_se3
from spatialactor_core.build import BuildContext
from spatialactor_core.config.base import VirtualViewsConfig
from spatialactor_core.errors import ConfigError, ObservationError
from spatialactor_core.geometry import project_points
from spatialactor_core.interfaces import ActionTarget, HeadOutput
from spatialactor_core.rotation import bins_to_euler, euler_to_quat
from spatialactor_core.testing import tiny_batch, tiny_model_config


def test_convex_up_is_a_convex_combination_of_neighbours() -> None:
    torch.manual_seed(0)
    up = ConvexUp(8, 16, 1, factor=4, mask_scale=0.1)
    x = torch.randn(2, 8, 5, 6)
    out = up(x)
    assert out.shape == (2, 1, 20, 24)
    low = up.value(x)
    padded = torch.nn.functional.pad(low, (1, 1, 1, 1))
    win = padded.unfold(2, 3, 1).unfold(3, 3, 1)  # (2, 1, 5, 6, 3, 3)
    lo, hi = win.amin((-2, -1)), win.amax((-2, -1))
    cell = lambda t: t.repeat_interleave(4, 2).repeat_interleave(4, 3)  # noqa: E731
    assert (out >= cell(lo) - 1e-5).all() and (out <= cell(hi) + 1e-5).all()


def _head():
    return build_heatmap_se3(HeatmapSE3Config.tiny(), BuildContext(model=tiny_model_config()))


def test_lift_recovers_the_point_whose_projections_peak_the_heatmaps() -> None:
    obs, target = tiny_batch(B=2, V=3, H=32, seed=3)
    head = _head()
    uv, _, _ = project_points(target.xyz[:, None, None].expand(2, 3, 1, 3), obs.intrinsics, obs.cam_to_world)
    ys, xs = torch.meshgrid(torch.arange(32) + 0.5, torch.arange(32) + 0.5, indexing="ij")
    d2 = (xs - uv[..., 0, 0, None, None]) ** 2 + (ys - uv[..., 0, 1, None, None]) ** 2  # (B, V, H, W)
    xyz = head.lift(-d2, obs)
    lo, hi = tiny_model_config().workspace_bounds
    cell = (torch.tensor(hi) - torch.tensor(lo)) / 16
    assert ((xyz - target.xyz).abs() < cell).all()


def test_one_view_is_refused_at_build_and_at_lift_since_it_places_no_depth() -> None:
    """One view's heatmap is the same at every depth along a ray: the lift must not pick one."""
    one = tiny_model_config(views=("front",))
    with pytest.raises(ConfigError, match=r"model.views=\['front'\] and no model.virtual_views"):
        build_heatmap_se3(HeatmapSE3Config.tiny(), BuildContext(model=one))
    with pytest.raises(ConfigError, match=r"model.virtual_views.views=\['top'\]"):
        build_heatmap_se3(HeatmapSE3Config.tiny(), BuildContext(model=tiny_model_config(
            virtual_views=VirtualViewsConfig(views=("top",)))))  # fmt: skip
    build_heatmap_se3(HeatmapSE3Config.tiny(), BuildContext(model=tiny_model_config(
        views=("front",), virtual_views=VirtualViewsConfig())))  # one camera's cloud in three views  # fmt: skip
    obs, _ = tiny_batch(B=1, V=1, H=32, seed=0)
    with pytest.raises(ObservationError, match="1 view"):
        _head().lift(torch.zeros(1, 1, 32, 32), obs)


def test_losses_skip_unseen_views_and_decode_uses_bin_centres() -> None:
    obs, target = tiny_batch(B=2, V=3, H=32, seed=0)
    head = _head()
    tokens = torch.randn(2, 3, 48, 8, 8, requires_grad=True)
    out = head(tokens, obs, target.xyz)
    assert out.heatmap_logits.shape == (2, 3, 32, 32) and out.rot_logits.shape == (2, 3, 72)
    losses = head.loss(out, target, obs)
    assert set(losses) == {"trans", "rot", "gripper", "collision", "total"}
    assert_close(losses["total"], losses["trans"] + losses["rot"] + losses["gripper"] + losses["collision"])
    losses["total"].backward()
    assert tokens.grad is not None and all(p.grad is not None for p in head.parameters())
    far = ActionTarget(torch.full((2, 3), 50.0), target.rot_bins, target.gripper_open, target.ignore_collision)
    assert head.loss(out, far, obs)["trans"].item() == 0.0  # out of every frame: skipped
    bins = torch.tensor([[0, 36, 71], [10, 20, 30]])
    logits = torch.nn.functional.one_hot(bins, 72).float()
    fake = HeadOutput(out.heatmap_logits, out.xyz, logits, torch.tensor([[0.0, 1.0], [1.0, 0.0]]), torch.zeros(2, 2))
    action = head.decode(fake)
    assert_close(action.quat, euler_to_quat(bins_to_euler(bins, 72)))
    assert action.gripper_open.tolist() == [True, False]
