"""Policies on virtual views, one and two stages: training signal, decoding, checkpoints."""

from __future__ import annotations

import pytest
import torch
from torch.testing import assert_close

from spatialactor_builtins.config import EntangledEncoderConfig, RawOnlyFusionConfig
from spatialactor_core.checkpoints import load_policy, save_policy
from spatialactor_core.config.base import VirtualViewsConfig
from spatialactor_core.pipeline import build_policy
from spatialactor_core.testing import tiny_batch, tiny_model_config, tiny_pipeline_config, tiny_registry

REGISTRY = tiny_registry()


def _config(stages: int, **slots):
    return tiny_pipeline_config(model=tiny_model_config(virtual_views=VirtualViewsConfig(stages=stages)), **slots)


@pytest.mark.parametrize("stages", [1, 2])
def test_a_virtual_view_policy_trains_and_decodes_in_the_robot_frame(stages: int) -> None:
    torch.manual_seed(0)
    policy = build_policy(_config(stages), REGISTRY)
    assert (policy.fine is not None) == (stages == 2)
    obs, target = tiny_batch(B=2, V=3, H=24)  # cameras of another size than the 32 px views
    losses = policy.loss(obs, target)
    assert torch.isfinite(losses["total"])
    if stages == 2:
        assert set(losses) >= {"coarse_trans", "trans", "rot"}
    losses["total"].backward()
    grads = [p.grad for p in policy.trainable_parameters()]
    assert all(g is not None for g in grads) and sum(g.abs().sum() for g in grads) > 0
    action = policy.predict(obs)
    lo, hi = torch.tensor(policy.config.model.workspace_bounds)
    assert ((action.xyz >= lo - 1e-4) & (action.xyz <= hi + 1e-4)).all()


def test_the_second_stage_fits_a_batch_closer_than_the_first() -> None:
    """The zoom is what makes the second stage precise: trained on one batch (centred on the target
    plus jitter, so that it must find the target rather than the image centre), its point lies
    nearer the target than the coarse stage's (four times finer pixels)."""
    torch.manual_seed(0)
    cfg = tiny_pipeline_config(
        model=tiny_model_config(virtual_views=VirtualViewsConfig(stages=2, jitter=0.03), image_size=32)
    )
    policy = build_policy(cfg, REGISTRY)
    obs, target = tiny_batch(B=2, V=3, H=32)
    opt = torch.optim.AdamW(policy.trainable_parameters(), lr=3e-3)
    for _ in range(120):
        opt.zero_grad()
        policy.loss(obs, target)["total"].backward()
        opt.step()
    policy.eval()
    with torch.no_grad():
        coarse, _ = policy.stage(obs)
        final = policy(obs)
    coarse_err = (coarse.xyz - target.xyz).norm(dim=-1)
    final_err = (final.xyz - target.xyz).norm(dim=-1)
    assert final_err.max() < 0.015, final_err  # 0.68 and 0.31 cm measured; coarse 0.70 and 1.92 cm
    assert final_err.mean() < coarse_err.mean(), (final_err, coarse_err)


def test_a_two_stage_checkpoint_round_trips(tmp_path) -> None:
    torch.manual_seed(0)
    policy = build_policy(_config(2), REGISTRY).eval()
    obs, _ = tiny_batch(B=2, V=3, H=32)
    save_policy(policy, tmp_path / "ckpt")
    loaded = load_policy(tmp_path / "ckpt", REGISTRY).eval()
    assert loaded.fine is not None
    with torch.no_grad():
        a, b = policy(obs), loaded(obs)
    assert_close(b.xyz, a.xyz, rtol=0, atol=0)
    assert_close(b.rot_logits, a.rot_logits, rtol=0, atol=0)


def test_the_entangled_baseline_runs_on_virtual_views() -> None:
    torch.manual_seed(0)
    cfg = _config(2, geometry=EntangledEncoderConfig.tiny(), depth_expert=None, fusion=RawOnlyFusionConfig.tiny())
    policy = build_policy(cfg, REGISTRY)
    obs, target = tiny_batch(B=2, V=3, H=32)
    assert torch.isfinite(policy.loss(obs, target)["total"])


@pytest.mark.parametrize("stages", [1, 2])
def test_the_expert_can_read_the_cameras_and_its_features_follow_into_the_views(stages: int) -> None:
    torch.manual_seed(0)
    views = VirtualViewsConfig(stages=stages, expert_input="cameras")
    policy = build_policy(tiny_pipeline_config(model=tiny_model_config(virtual_views=views)), REGISTRY)
    obs, target = tiny_batch(B=2, V=3, H=24)
    seen: list[tuple[int, ...]] = []
    experts = [policy.depth_expert] + ([policy.fine.depth_expert] if stages == 2 else [])
    for expert in experts:
        expert.register_forward_pre_hook(lambda _m, args: seen.append(tuple(args[0].shape)))
    losses = policy.loss(obs, target)
    assert torch.isfinite(losses["total"])
    assert seen == [(2 * 3, 3, 24, 24)] * stages  # every stage's expert read the 24 px camera images
    losses["total"].backward()
    assert all(p.grad is not None for p in policy.trainable_parameters())
    carried = policy.carried_expert(obs)
    name = next(iter(carried))
    assert carried[name].shape[-1] == policy.config.model.image_size // policy.depth_expert.feature_specs[name].stride
    on_virtual = policy.expert_features(policy.observe(obs).rgb.flatten(0, 1))
    assert not torch.allclose(carried[name], on_virtual[name])  # not what the expert makes of the virtual RGB
    action = policy.predict(obs)
    assert torch.isfinite(action.xyz).all()
