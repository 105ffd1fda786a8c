"""Hostile observations: the policy's one entry check masks non-finite depth and refuses the rest
with a message naming the field and what was expected."""

from __future__ import annotations

import math
from dataclasses import replace

import pytest
import torch

from spatialactor_core.errors import ObservationError
from spatialactor_core.pipeline import build_policy
from spatialactor_core.policy_io import LearnedPolicy
from spatialactor_core.testing import tiny_observation, tiny_pipeline_config, tiny_registry


@pytest.fixture(scope="module")
def policy():
    torch.manual_seed(0)
    return build_policy(tiny_pipeline_config(), tiny_registry()).eval()


def _set(tensor: torch.Tensor, index: tuple, value: float) -> torch.Tensor:
    out = tensor.clone()
    out[index] = value
    return out


def test_non_finite_and_negative_depth_is_masked_to_zero(policy):
    obs = tiny_observation()
    depth = _set(_set(obs.depth, (0, 1, 0, 3, 4), math.nan), (1, 0, 0, 5, 6), -math.inf)
    depth = _set(depth, (1, 2, 0, 7, 8), -0.5)
    clean = replace(obs, depth=depth).validated()
    assert torch.isfinite(clean.depth).all() and (clean.depth >= 0).all()
    assert clean.depth[0, 1, 0, 3, 4] == 0 and clean.depth[1, 0, 0, 5, 6] == 0 and clean.depth[1, 2, 0, 7, 8] == 0
    valid = obs.depth > 0
    valid[0, 1, 0, 3, 4] = valid[1, 0, 0, 5, 6] = valid[1, 2, 0, 7, 8] = False
    assert torch.equal(clean.depth[valid], obs.depth[valid])
    action = policy.predict(replace(obs, depth=depth))
    lo, hi = (torch.tensor(b) for b in policy.config.model.workspace_bounds)
    assert torch.isfinite(action.xyz).all() and ((action.xyz >= lo - 1e-4) & (action.xyz <= hi + 1e-4)).all()


@pytest.mark.parametrize(
    ("field", "make", "needle"),
    [
        ("rgb", lambda o: _set(o.rgb, (0, 0, 1, 2, 2), math.nan), "Observation.rgb has 1 non-finite values, expected float in [0, 1]"),
        ("rgb", lambda o: _set(o.rgb, (1, 2, 0, 0, 0), math.inf), "Observation.rgb has 1 non-finite values"),
        ("rgb", lambda o: o.rgb * 255, "Observation.rgb has values in [0, 2"),
        ("rgb", lambda o: o.rgb - 0.5, "expected float in [0, 1]"),
        ("depth", lambda o: torch.zeros_like(o.depth), "Observation.depth has no valid pixel (finite and > 0) in any view for batch element(s) [0, 1]"),
        ("depth", lambda o: _set(o.depth, (1,), math.nan), "in any view for batch element(s) [1]"),
        ("depth", lambda o: o.depth[..., :16, :16], "Observation.depth has shape (2, 3, 1, 16, 16), expected (2, 3, 1, 32, 32)"),
        ("intrinsics", lambda o: _set(o.intrinsics, (0, 1, 0, 0), math.nan), "Observation.intrinsics has non-finite entries"),
        ("intrinsics", lambda o: _set(o.intrinsics, (1, 2, 1, 1), 0.0), "Observation.intrinsics[1, 2] is singular"),
        ("intrinsics", lambda o: o.intrinsics[..., :2, :], "Observation.intrinsics has shape (2, 3, 2, 3), expected (2, 3, 3, 3)"),
        ("cam_to_world", lambda o: _set(o.cam_to_world, (0, 0, 0, 3), math.inf), "Observation.cam_to_world has non-finite entries"),
        ("rgb", lambda o: (o.rgb * 255).to(torch.uint8), "Observation.rgb has dtype torch.uint8, expected a float dtype"),
        ("rgb", lambda o: o.rgb[:, :, :1], "Observation.rgb has shape (2, 3, 1, 32, 32), expected (B, V, 3, H, W)"),
        ("proprio", lambda o: o.proprio[:, None], "Observation.proprio has shape (2, 1, 17), expected (B, P)"),
    ],
)
@pytest.mark.hostile
def test_malformed_observations_name_the_field(policy, field, make, needle):
    obs = tiny_observation()
    bad = replace(obs, **{field: make(obs)})
    with pytest.raises(ObservationError) as exc:
        bad.validated()
    assert needle in str(exc.value)
    with pytest.raises(ObservationError, match=f"Observation.{field}"):
        policy.predict(bad)
    with pytest.raises(ObservationError, match=f"Observation.{field}"):
        LearnedPolicy(policy).act(bad)


def test_uint8_range_hint(policy):
    obs = tiny_observation()
    with pytest.raises(ObservationError, match=r"uint8 images must be divided by 255"):
        replace(obs, rgb=obs.rgb * 255).validated()


@pytest.mark.parametrize(
    ("make", "needle"),
    [
        (lambda: tiny_observation(H=64), "Observation.rgb is 64x64, expected model.image_size 32x32"),
        (lambda: tiny_observation(H=32, W=48), "Observation.rgb is 32x48, expected model.image_size 32x32"),
        (lambda: tiny_observation(V=2), "Observation has 2 views, model.views has 3: ['front', 'left', 'right']"),
        (lambda: replace(tiny_observation(), proprio=torch.zeros(2, 9)), "Observation.proprio has size 9, expected model.proprio_dim 17"),
    ],
)
def test_observations_that_do_not_fit_the_model_are_refused(policy, make, needle):
    obs = make()
    obs.validated()  # structurally fine: the model's config is what it does not fit
    with pytest.raises(ObservationError) as exc:
        policy.predict(obs)
    assert needle in str(exc.value)
    with pytest.raises(ObservationError, match="model."):
        LearnedPolicy(policy).act(obs)


def test_loss_checks_its_observation_too(policy):
    from spatialactor_core.testing import tiny_batch

    obs, target = tiny_batch()
    with pytest.raises(ObservationError, match="Observation.rgb has values"):
        policy.loss(replace(obs, rgb=obs.rgb * 255), target)
    depth = _set(obs.depth, (0, 0, 0, 0, 0), math.nan)
    assert torch.isfinite(policy.loss(replace(obs, depth=depth), target)["total"])
