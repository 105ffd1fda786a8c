"""Depth-noise protocol statistics on synthetic data (no simulator)."""

from __future__ import annotations

import math

import pytest
import torch

from spatialactor_core.data.noise import NOISE_PRESETS, NoiseSpec, add_point_noise, apply_depth_noise, apply_noise_to_depth
from spatialactor_core.geometry import unproject_depth
from spatialactor_core.interfaces.types import Observation


def _scene(b: int = 2, v: int = 2, h: int = 48, w: int = 48) -> Observation:
    g = torch.Generator().manual_seed(0)
    depth = 0.5 + 0.5 * torch.rand(b, v, 1, h, w, generator=g)
    depth[:, :, :, :4] = 0.0  # invalid rows
    k = torch.tensor([[40.0, 0, w / 2], [0, 40.0, h / 2], [0, 0, 1]]).expand(b, v, 3, 3).clone()
    c2w = torch.eye(4).expand(b, v, 4, 4).clone()
    c2w[:, 1, 0, 3] = 0.3  # second camera shifted
    return Observation(
        rgb=torch.zeros(b, v, 3, h, w), depth=depth, intrinsics=k, cam_to_world=c2w,
        proprio=torch.zeros(b, 17), instruction=["x"] * b,
    )


@pytest.mark.parametrize("name,fraction,sigma", [("light", 0.2, 0.05), ("middle", 0.5, 0.1), ("heavy", 0.8, 0.1)])
def test_presets_match_paper(name, fraction, sigma):
    spec = NOISE_PRESETS[name]
    assert (spec.model, spec.fraction, spec.sigma) == ("points", fraction, sigma)


@pytest.mark.parametrize("name", ["light", "middle", "heavy"])
def test_fraction_and_sigma_relative_to_extent(name):
    spec = NoiseSpec.named(name)
    obs = _scene()
    xyz = unproject_depth(obs.depth, obs.intrinsics, obs.cam_to_world)
    valid = obs.depth > 0
    noisy, mask = add_point_noise(xyz, valid, spec.fraction, spec.sigma, torch.Generator().manual_seed(1))
    for i in range(obs.batch_size):
        n_valid = int(valid[i].sum())
        assert int(mask[i].sum()) == round(spec.fraction * n_valid)
        assert not (mask[i] & ~valid[i]).any()
        pts = xyz[i].movedim(1, -1)[valid[i, :, 0]]  # (N, 3)
        extent = pts.amax(0) - pts.amin(0)
        delta = (noisy[i] - xyz[i]).movedim(1, -1)  # (V, H, W, 3)
        moved = delta[mask[i, :, 0]]
        untouched = delta[~mask[i, :, 0]]
        assert torch.all(untouched == 0)
        rel_std = moved.std(0) / extent
        torch.testing.assert_close(rel_std, torch.full((3,), spec.sigma), rtol=0.08, atol=0.0)


def test_depth_round_trip_is_consistent():
    obs = _scene()
    out = apply_depth_noise(obs, "heavy", torch.Generator().manual_seed(2))
    assert out.depth.shape == obs.depth.shape
    assert torch.all(out.depth[obs.depth == 0] == 0)
    assert torch.all(out.depth >= 0)
    changed = (out.depth != obs.depth) & (obs.depth > 0)
    frac = changed.sum() / (obs.depth > 0).sum()
    assert 0.7 < float(frac) <= 0.8  # heavy: 80 % noised (a few pushed behind the camera become 0)


def test_seeded_and_zero_fraction_identity():
    obs = _scene()
    a = apply_depth_noise(obs, "middle", torch.Generator().manual_seed(3)).depth
    b = apply_depth_noise(obs, "middle", torch.Generator().manual_seed(3)).depth
    assert torch.equal(a, b)
    same = apply_noise_to_depth(obs.depth, obs.intrinsics, obs.cam_to_world, NoiseSpec("points", 0.0, 0.1))
    torch.testing.assert_close(same, obs.depth)


def test_sensor_models():
    obs = _scene()
    g = torch.Generator().manual_seed(4)
    holes = apply_depth_noise(obs, "holes", g).depth
    n_valid = int((obs.depth > 0).sum())
    assert int(((holes == 0) & (obs.depth > 0)).sum()) == round(0.1 * n_valid)
    gauss = apply_depth_noise(obs, "depth_gaussian", g).depth
    rel = ((gauss - obs.depth) / obs.depth**2)[obs.depth > 0]
    assert math.isclose(float(rel.std()), 0.003, rel_tol=0.1)
    step = torch.full_like(obs.depth, 0.7)
    step[..., 24:] += 0.5  # one vertical depth edge between columns 23 and 24
    fly = apply_noise_to_depth(step, obs.intrinsics, obs.cam_to_world, NoiseSpec.named("flying_pixels"), g)
    diff = fly != step
    assert diff.any() and not diff[..., :, :22].any() and not diff[..., :, 26:].any()


def test_bad_spec_errors():
    with pytest.raises(ValueError, match="fraction"):
        NoiseSpec("points", 1.5)
    with pytest.raises(ValueError, match="unknown noise"):
        NoiseSpec.named("extreme")
