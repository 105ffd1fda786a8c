"""The tiny SpatialActor policy: every built-in kind builds and runs, gradients go where they
should, and the model can fit a small batch."""

from __future__ import annotations

from dataclasses import replace

import pytest
import torch

from spatialactor_builtins.config import (
    ConcatFusionConfig,
    EntangledEncoderConfig,
    Learned2DConfig,
    NoPositionEncodingConfig,
    RawOnlyFusionConfig,
    Rotary3DConfig,
    SGMGateConfig,
)
from spatialactor_core.build import BuildContext
from spatialactor_core.config.base import PipelineConfig
from spatialactor_core.interfaces import check_pyramid
from spatialactor_core.pipeline import build_policy
from spatialactor_core.testing import (
    ConvSemanticConfig,
    tiny_batch,
    tiny_model_config,
    tiny_observation,
    tiny_pipeline_config,
    tiny_registry,
)

REGISTRY = tiny_registry()


def test_every_kind_tiny_builds_and_matches_its_specs() -> None:
    obs = tiny_observation()
    ctx = BuildContext(model=tiny_model_config())
    for entry in REGISTRY.all_kinds():
        cfg = entry.tiny()
        assert type(cfg) is entry.config_cls
        if entry.slot in ("semantic", "geometry", "depth_expert"):
            module = entry.build(cfg, ctx)
            rgb = obs.rgb.flatten(0, 1)
            feats = module(rgb) if entry.slot != "geometry" else module(obs.depth.flatten(0, 1), rgb, rgb)
            check_pyramid(feats, module.feature_specs, obs.image_size, owner=entry.kind)


VARIANTS = {
    "spatialactor": {},
    "channel_gate": {"fusion": SGMGateConfig(gate="channel", mid_channels=8, norm="group", groups=4)},
    "concat": {"fusion": ConcatFusionConfig()},
    "no_sgm": {"fusion": RawOnlyFusionConfig(), "depth_expert": None},
    "qk_rotary": {"posenc": Rotary3DConfig(mode="qk")},
    "learned2d": {"posenc": Learned2DConfig()},
    "no_posenc": {"posenc": NoPositionEncodingConfig()},
    "text_add": {"model": tiny_model_config(text_condition="add")},
    "entangled": {
        "geometry": EntangledEncoderConfig.tiny(),
        "semantic": ConvSemanticConfig(image_features=False),
        "fusion": RawOnlyFusionConfig(),
        "depth_expert": None,
    },
}


@pytest.mark.parametrize("name", list(VARIANTS))
def test_pipeline_variant_trains_every_trainable_parameter(name: str) -> None:
    torch.manual_seed(0)
    policy = build_policy(tiny_pipeline_config(**VARIANTS[name]), REGISTRY)
    obs, target = tiny_batch()
    losses = policy.loss(obs, target)
    assert torch.isfinite(losses["total"])
    losses["total"].backward()
    missing = [n for n, p in policy.named_parameters() if p.requires_grad and p.grad is None]
    assert not missing
    if policy.depth_expert is not None:
        assert all(p.grad is None and not p.requires_grad for p in policy.depth_expert.parameters())
        trainable = {id(p) for p in policy.trainable_parameters()}
        assert not trainable & {id(p) for p in policy.depth_expert.parameters()}
    action = policy.predict(obs)
    assert action.xyz.shape == (2, 3) and action.quat.shape == (2, 4)
    assert policy.training  # predict restores the mode


@pytest.mark.parametrize(("condition", "reaches"), [("attention", False), ("add", True)])
def test_the_instruction_reaches_the_visual_tokens_before_attention_only_when_added(condition, reaches) -> None:
    """With no transformer block, the visual tokens see the instruction only through
    ``model.text_condition="add"``; with the paper's "attention" it joins the scene-level attention alone."""
    torch.manual_seed(0)
    model = tiny_model_config(view_layers=0, scene_layers=0, text_condition=condition)
    policy = build_policy(tiny_pipeline_config(model=model), REGISTRY).eval()
    obs = replace(tiny_observation(B=2), instruction=["pick up the red cube"] * 2)
    other = replace(obs, instruction=["pick up the blue cube"] * 2)
    with torch.no_grad():
        a, b = policy.encode(policy.check_observation(obs)), policy.encode(policy.check_observation(other))
    assert (a - b).abs().amax().item() > 1e-4 if reaches else torch.equal(a, b)


def test_frozen_expert_stays_in_eval_mode_and_sees_no_autograd() -> None:
    policy = build_policy(tiny_pipeline_config(), REGISTRY).train()
    assert policy.training and not policy.depth_expert.training
    seen = []
    policy.depth_expert.register_forward_hook(lambda m, i, o: seen.append(torch.is_grad_enabled()))
    policy(tiny_observation())
    assert seen == [False]


def test_trainable_expert_gets_gradients() -> None:
    from spatialactor_core.testing import FrozenConvExpertConfig

    policy = build_policy(tiny_pipeline_config(depth_expert=FrozenConvExpertConfig(freeze=False)), REGISTRY)
    obs, target = tiny_batch()
    policy.loss(obs, target)["total"].backward()
    assert all(p.grad is not None for p in policy.depth_expert.parameters())


def test_policy_records_its_config_and_rejects_misfitting_specs() -> None:
    cfg = tiny_pipeline_config()
    assert build_policy(cfg, REGISTRY).config is cfg
    from spatialactor_core.testing import FrozenConvExpertConfig

    bad = tiny_pipeline_config(depth_expert=FrozenConvExpertConfig(levels=3))
    with pytest.raises(ValueError, match="paired in order"):
        build_policy(bad, REGISTRY)
    assert isinstance(bad, PipelineConfig)


def test_tiny_policy_overfits_one_batch() -> None:
    torch.manual_seed(0)
    policy = build_policy(tiny_pipeline_config(), REGISTRY).train()
    obs, target = tiny_batch(B=2, V=3, H=32, seed=0)
    opt = torch.optim.AdamW(policy.trainable_parameters(), lr=3e-3)
    history = []
    for _ in range(60):
        losses = policy.loss(obs, target)
        opt.zero_grad()
        losses["total"].backward()
        opt.step()
        history.append({k: v.item() for k, v in losses.items()})
    first, last = history[0], history[-1]
    assert last["total"] < 0.25 * first["total"], (first, last)
    assert last["rot"] < 0.1 * first["rot"]
    # A sigma = 1.5 px Gaussian target has entropy log(2 pi e sigma^2) ~ 3.65 nats: the floor of the CE.
    assert last["trans"] < 3.8 < first["trans"] - 2
    action = policy.predict(obs)
    assert (action.gripper_open.long() == target.gripper_open).all()
    assert (action.xyz - target.xyz).norm(dim=-1).max() < 0.05
    assert (policy.eval()(obs).rot_logits.argmax(-1) == target.rot_bins).float().mean() == 1.0
