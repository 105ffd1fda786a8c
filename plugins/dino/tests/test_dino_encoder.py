"""The ``dino`` semantic encoder: tiny variant, honest strides, CLIP text, weights round trip, freezing."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
from pydantic import ValidationError

from spatialactor_core.build import BuildContext
from spatialactor_core.config.base import ModelConfig, WeightsRef
from spatialactor_core.errors import WeightsError
from spatialactor_core.interfaces.semantic import SemanticEncoder
from spatialactor_core.interfaces.specs import check_pyramid
from spatialactor_core.registry import ComponentRegistry

from spatialactor_dino import plugin
from spatialactor_dino.config import DinoConfig

CPU = torch.device("cpu")
MEAN, STD = torch.tensor((0.485, 0.456, 0.406)).view(1, 3, 1, 1), torch.tensor((0.229, 0.224, 0.225)).view(1, 3, 1, 1)


def make_ctx(image_size: int = 128, text_max_length: int = 16) -> BuildContext:
    return BuildContext(
        model=ModelConfig(width=96, heads=8, image_size=image_size, text_max_length=text_max_length),
        resolve_weights=lambda ref: ref.path,
    )


def tiny_dinov2(**overrides):
    from transformers import Dinov2Model

    from spatialactor_dino.model import dinov2_config

    torch.manual_seed(0)
    cfg = dinov2_config("tiny")
    cfg.update(overrides)
    return Dinov2Model(cfg).eval()


def test_registered_kind() -> None:
    registry = ComponentRegistry()
    plugin.spatialactor_register_components(registry.scoped("dino"))
    cfg = registry.parse("semantic", {"kind": "dino"})
    assert cfg.variant == "vitb14" and cfg.resolved_text_arch == "RN101" and cfg.resolved_layer_ids == (3, 5, 7, 9, 11)
    assert plugin.tiny().resolved_text_arch == "tiny"


def test_tiny_builds_small_and_matches_specs() -> None:
    enc = plugin.build(plugin.tiny(), make_ctx())
    assert sum(p.numel() for p in enc.parameters()) < 5_000_000  # a few million, not DINOv2's ~86 M
    assert isinstance(enc, SemanticEncoder)
    feats = enc(torch.rand(2, 3, 128, 128))
    check_pyramid(feats, enc.feature_specs, (128, 128), owner="dino tiny")
    assert feats["layer1"].shape == (2, 32, 9, 9) and enc.feature_specs["layer1"].stride == 14
    assert all(torch.isfinite(f).all() for f in feats.values())
    tokens, mask = enc.encode_text(["pick up the red cube"], CPU)
    assert tokens.shape == (1, 16, enc.text_dim) and mask.sum().item() == 7


def test_text_only() -> None:
    enc = plugin.build(DinoConfig(variant="tiny", text_arch="tiny", image_features=False), make_ctx())
    assert enc.feature_specs == {} and enc(torch.rand(1, 3, 128, 128)) == {}


def test_weights_round_trip(tmp_path: Path) -> None:
    from spatialactor_clip.model import text_config
    from transformers import CLIPTextModel

    ref = tiny_dinov2()
    ref.save_pretrained(tmp_path / "dino")
    text = CLIPTextModel(text_config("tiny")).eval()
    text.save_pretrained(tmp_path / "text")
    cfg = DinoConfig(
        variant="tiny", text_arch="tiny", weights=WeightsRef(name="dino", path=tmp_path / "dino"),
        text_weights=WeightsRef(name="text", path=tmp_path / "text"),
    )  # fmt: skip
    enc = plugin.build(cfg, make_ctx())
    rgb = torch.rand(2, 3, 128, 128)
    with torch.no_grad():
        x = (torch.nn.functional.interpolate(rgb, size=(126, 126), mode="bilinear", align_corners=False) - MEAN) / STD
        want = ref.layernorm(ref(pixel_values=x, output_hidden_states=True).hidden_states[2])[:, 1:]
        torch.testing.assert_close(enc(rgb)["layer1"], want.transpose(1, 2).reshape(2, 32, 9, 9), rtol=0, atol=0)
        tokens, _ = enc.encode_text(["pick up the red cube"], CPU)
        from spatialactor_clip.tokenizer import clip_tokenizer

        ids = clip_tokenizer()(["pick up the red cube"], padding="max_length", max_length=16, return_tensors="pt")
        torch.testing.assert_close(tokens, text(**ids).last_hidden_state, rtol=0, atol=0)


def test_wrong_architecture_is_refused(tmp_path: Path) -> None:
    from spatialactor_clip.model import text_config
    from transformers import CLIPTextModel

    tiny_dinov2(hidden_size=48).save_pretrained(tmp_path / "wide")
    CLIPTextModel(text_config("tiny")).save_pretrained(tmp_path / "clip")
    ctx = make_ctx()

    def weights(name: str) -> WeightsRef:
        return WeightsRef(name=name, path=tmp_path / name)

    with pytest.raises(WeightsError, match=r"wide holds another architecture than DINOv2 tiny: hidden_size=48"):
        plugin.build(DinoConfig(variant="tiny", weights=weights("wide")), ctx)
    with pytest.raises(WeightsError, match=r"clip holds a 'clip_text_model' checkpoint, expected 'dinov2'"):
        plugin.build(DinoConfig(variant="tiny", weights=weights("clip")), ctx)
    with pytest.raises(WeightsError, match=r"holds a 'dinov2' checkpoint"):
        plugin.build(
            DinoConfig(variant="tiny", text_arch="tiny", text_weights=WeightsRef(name="x", path=tmp_path / "wide")), ctx
        )


def test_freezing_and_gradients() -> None:
    enc = plugin.build(plugin.tiny(), make_ctx()).train()
    assert enc.image.training and not enc.text.training
    sum(f.mean() for f in enc(torch.rand(1, 3, 128, 128)).values()).backward()
    assert [n for n, p in enc.image.named_parameters() if p.grad is None] == []
    frozen = plugin.build(DinoConfig(variant="tiny", text_arch="tiny", freeze_vision=True), make_ctx()).train()
    assert not frozen.image.training and not frozen(torch.rand(1, 3, 128, 128))["layer0"].requires_grad


def test_config_errors_echo_values() -> None:
    with pytest.raises(ValidationError, match=r"layer_ids=\(0, 2\).*variant 'tiny' has 2 blocks"):
        DinoConfig(variant="tiny", layer_ids=(0, 2))
    with pytest.raises(ValidationError, match=r"input_size=128 is not a multiple of the patch size 14"):
        DinoConfig(input_size=128)
