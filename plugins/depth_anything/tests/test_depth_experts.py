"""Depth experts: tiny variants, specs, upstream-equivalent features, weights round trip, freezing."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
from pydantic import ValidationError

from spatialactor_core.build import BuildContext
from spatialactor_core.config.base import ModelConfig, WeightsRef
from spatialactor_core.errors import WeightsError
from spatialactor_core.interfaces.depth import DepthExpert
from spatialactor_core.interfaces.specs import check_pyramid
from spatialactor_core.registry import ComponentRegistry

from spatialactor_depth_anything import plugin
from spatialactor_depth_anything.config import DepthAnythingV1Config, DepthAnythingV2Config, ZoeDepthConfig

KINDS = {
    "depth_anything_v2": (DepthAnythingV2Config, plugin.build_depth_anything_v2),
    "depth_anything_v1": (DepthAnythingV1Config, plugin.build_depth_anything_v1),
    "zoedepth": (ZoeDepthConfig, plugin.build_zoedepth),
}
DA_MEAN, DA_STD = (0.485, 0.456, 0.406), (0.229, 0.224, 0.225)


def make_ctx(image_size: int = 128) -> BuildContext:
    model = ModelConfig(width=96, heads=8, image_size=image_size)
    return BuildContext(model=model, resolve_weights=lambda ref: ref.path)


def upstream(kind: str, **overrides):
    """A tiny random full upstream model (depth head included), as a pretraining run would save it."""
    from transformers import DepthAnythingForDepthEstimation, ZoeDepthForDepthEstimation

    from spatialactor_depth_anything.model import depth_anything_config, zoedepth_config

    torch.manual_seed(0)
    if kind == "zoedepth":
        cfg = zoedepth_config("tiny")
        cfg.backbone_config.update(overrides)
        return ZoeDepthForDepthEstimation(cfg).eval()
    cfg = depth_anything_config(kind.rsplit("_", 1)[-1], "tiny")
    cfg.backbone_config.update(overrides)
    return DepthAnythingForDepthEstimation(cfg).eval()


def reference_maps(model, rgb: torch.Tensor, stages: list[int], *, size: int, patch: int, mean, std) -> list:
    """Tapped maps through the upstream backbone's own ``out_indices`` / ``feature_maps`` path."""
    x = torch.nn.functional.interpolate(rgb, size=(size, size), mode="bilinear", align_corners=False)
    x = (x - torch.tensor(mean).view(1, 3, 1, 1)) / torch.tensor(std).view(1, 3, 1, 1)
    backbone = model.backbone
    backbone.out_indices = stages
    maps = backbone(pixel_values=x).feature_maps  # (N, 1 + h*w, C) each: reshape_hidden_states is off
    g = size // patch
    return [m[:, 1:].transpose(1, 2).reshape(m.shape[0], -1, g, g) for m in maps]


def test_registered_kinds() -> None:
    registry = ComponentRegistry()
    plugin.spatialactor_register_components(registry.scoped("depth_anything"))
    assert registry.kinds("depth_expert") == ["depth_anything_v1", "depth_anything_v2", "zoedepth"]
    cfg = registry.parse("depth_expert", {"kind": "depth_anything_v2"})
    assert cfg.variant == "vitb" and cfg.resolved_layer_ids == (3, 5, 7, 9, 11) and cfg.freeze


@pytest.mark.parametrize("kind", list(KINDS))
def test_tiny_builds_small_and_matches_specs(kind: str) -> None:
    entry_cls, build = KINDS[kind]
    registry = ComponentRegistry()
    plugin.spatialactor_register_components(registry.scoped("depth_anything"))
    tiny = registry.entry("depth_expert", kind).tiny()
    expert = build(tiny, make_ctx())
    assert sum(p.numel() for p in expert.parameters()) < 1_000_000  # under a million, not the ~25 M of Depth-Anything-V2-Small
    assert isinstance(expert, DepthExpert) and expert.frozen
    feats = expert(torch.rand(2, 3, 128, 128))
    check_pyramid(feats, expert.feature_specs, (128, 128), owner=kind)
    assert list(feats) == ["layer1", "layer3"]
    assert expert.feature_specs["layer1"].stride == (16 if kind == "zoedepth" else 14)
    assert all(torch.isfinite(f).all() and not f.requires_grad for f in feats.values())


def test_input_size_sets_grid_and_honest_stride() -> None:
    expert = plugin.build_depth_anything_v2(DepthAnythingV2Config(variant="tiny", input_size=140), make_ctx())
    feats = expert(torch.rand(1, 3, 128, 128))
    assert feats["layer3"].shape[-2:] == (10, 10) and expert.feature_specs["layer3"].stride == 13
    check_pyramid(feats, expert.feature_specs, (128, 128), owner="da tiny @140")


@pytest.mark.parametrize("kind", list(KINDS))
def test_weights_round_trip_matches_upstream(kind: str, tmp_path: Path) -> None:
    entry_cls, build = KINDS[kind]
    model = upstream(kind)
    model.save_pretrained(tmp_path)
    expert = build(entry_cls(variant="tiny", weights=WeightsRef(name="local/tiny", path=tmp_path)), make_ctx())
    rgb = torch.rand(2, 3, 128, 128)
    zoe = kind == "zoedepth"
    with torch.no_grad():
        feats = expert(rgb)
        want = reference_maps(
            model, rgb, [2, 4], size=128 if zoe else 126, patch=16 if zoe else 14,
            mean=(0.5,) * 3 if zoe else DA_MEAN, std=(0.5,) * 3 if zoe else DA_STD,
        )  # fmt: skip
    torch.testing.assert_close(feats["layer1"], want[0], rtol=0, atol=0)
    torch.testing.assert_close(feats["layer3"], want[1], rtol=0, atol=0)


def test_load_expert_checkpoint_returns_the_saved_depth_model(tmp_path: Path) -> None:
    from spatialactor_depth_anything import load_expert_checkpoint

    model = upstream("depth_anything_v2")
    model.save_pretrained(tmp_path)
    loaded = load_expert_checkpoint(tmp_path, model_type="depth_anything")
    x = torch.rand(1, 3, 56, 56)
    with torch.no_grad():
        torch.testing.assert_close(loaded(pixel_values=x).predicted_depth, model(pixel_values=x).predicted_depth)


def test_wrong_architecture_is_refused(tmp_path: Path) -> None:
    upstream("zoedepth").save_pretrained(tmp_path / "zoe")
    upstream("depth_anything_v2", hidden_size=48).save_pretrained(tmp_path / "wide")
    (tmp_path / "empty").mkdir()
    ctx = make_ctx()

    def build(path: Path, cls=DepthAnythingV2Config, fn=plugin.build_depth_anything_v2) -> None:
        fn(cls(variant="tiny", weights=WeightsRef(name="x", path=path)), ctx)

    with pytest.raises(WeightsError, match=r"zoe holds a 'zoedepth' checkpoint, expected depth_anything"):
        build(tmp_path / "zoe")
    with pytest.raises(WeightsError, match=r"wide holds another backbone.*hidden_size=48 \(expected 32\)"):
        build(tmp_path / "wide")
    with pytest.raises(WeightsError, match=r"empty has no config.json"):
        build(tmp_path / "empty")
    with pytest.raises(WeightsError, match=r"does not exist"):
        build(tmp_path / "missing")
    with pytest.raises(WeightsError, match=r"wide holds a 'depth_anything' checkpoint, expected zoedepth"):
        build(tmp_path / "wide", ZoeDepthConfig, plugin.build_zoedepth)


def test_frozen_expert_gets_no_gradient_and_stays_in_eval() -> None:
    expert = plugin.build_depth_anything_v2(plugin.tiny_depth_anything_v2(), make_ctx())
    assert expert.train() is expert and not expert.training
    assert not any(m.training for m in expert.modules())
    assert not any(p.requires_grad for p in expert.parameters())
    rgb = torch.rand(1, 3, 128, 128, requires_grad=True)
    feats = expert(rgb)
    assert not any(f.requires_grad for f in feats.values())


@pytest.mark.parametrize("kind", ["depth_anything_v2", "zoedepth"])
def test_unfrozen_expert_trains_every_parameter(kind: str) -> None:
    cfg_cls, build = KINDS[kind]
    expert = build(cfg_cls(variant="tiny", freeze=False, layer_ids=(2,)), make_ctx())
    assert not expert.frozen and expert.train().training
    sum(f.mean() for f in expert(torch.rand(1, 3, 64, 64)).values()).backward()
    assert [n for n, p in expert.named_parameters() if p.grad is None] == []


def test_config_errors_echo_values() -> None:
    with pytest.raises(ValidationError, match=r"layer_ids=\(3, 5, 12\), but variant 'vitb' has 12 blocks"):
        DepthAnythingV2Config(layer_ids=(3, 5, 12))
    with pytest.raises(ValidationError, match=r"input_size=128 is not a multiple of the patch size 14"):
        DepthAnythingV1Config(input_size=128)
    with pytest.raises(ValidationError, match=r"variant"):
        ZoeDepthConfig(variant="vitb")
    assert DepthAnythingV2Config(variant="vitl").resolved_layer_ids == (7, 11, 15, 19, 23)
    assert ZoeDepthConfig().resolved_layer_ids == (7, 11, 15, 19, 23)
    assert all(len(cls(variant="tiny").resolved_layer_ids) == 5 for cls, _ in KINDS.values())
