"""The expert-views benchmark's re-projection: camera depth predictions rendered into the virtual views."""

from __future__ import annotations

from types import ModuleType

import pytest
import torch

from spatialactor_core.config.base import VirtualViewsConfig
from spatialactor_core.render import VirtualViews
from spatialactor_core.testing import tiny_batch
from spatialactor_core.workspace import DEFAULT_WORKSPACE_BOUNDS

@pytest.fixture
def bench(load_benchmark) -> ModuleType:
    """``benchmarks/expert_views.py`` (which imports ``depth_expert`` beside it)."""
    return load_benchmark("expert_views")


def _scene() -> tuple:
    obs, _ = tiny_batch(B=2, V=3, H=32)
    views = VirtualViews(DEFAULT_WORKSPACE_BOUNDS, VirtualViewsConfig(), 32)
    return obs, views, views(obs)


def _expert(obs, factor: float) -> torch.Tensor:
    """An expert that predicts ``factor`` times the true depth, and 3 m where the sensor has none."""
    return torch.where(obs.depth > 0, factor * obs.depth, torch.full_like(obs.depth, 3.0))  # (B, V, 1, H, W)


def _abs_rel(pred: torch.Tensor, gt: torch.Tensor) -> float:
    valid = gt > 0
    return float(((pred - gt).abs() / gt)[valid].mean())


def test_a_perfect_expert_re_projects_to_the_clean_virtual_views(bench: ModuleType) -> None:
    obs, views, clean = _scene()
    assert (clean.depth > 0).float().mean() > 0.1
    out = bench.reproject(views, obs, _expert(obs, 1.0))
    assert torch.equal(out.depth, clean.depth)  # the same cloud, so the same z-buffer: bit for bit
    assert torch.equal(out.rgb, clean.rgb) and torch.equal(out.points, clean.points)


def test_per_camera_median_scaling_corrects_a_scaled_expert(bench: ModuleType) -> None:
    obs, views, clean = _scene()
    pred = _expert(obs, 1.1)
    off = bench.reproject(views, obs, pred).depth
    assert _abs_rel(off, clean.depth) > 0.05  # the cloud moved along the camera rays: the views change
    flat, gt = pred.flatten(0, 2), obs.depth.flatten(0, 2)  # (B*V, H, W)
    scaled = bench.median_scaled(flat, gt, gt > 0).view_as(pred)
    fixed = bench.reproject(views, obs, scaled).depth
    assert _abs_rel(fixed, clean.depth) < 1e-4
    assert ((fixed > 0) == (clean.depth > 0)).float().mean() > 0.999  # rounding may move a point across a pixel edge
