"""The ``clip`` semantic encoder: tiny variant, specs, text tokens, weights round trip, freezing."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
from pydantic import ValidationError

from spatialactor_core.build import BuildContext
from spatialactor_core.config.base import ModelConfig, WeightsRef
from spatialactor_core.errors import ConfigError, WeightsError
from spatialactor_core.interfaces.semantic import SemanticEncoder
from spatialactor_core.interfaces.specs import check_pyramid
from spatialactor_core.registry import ComponentRegistry

from spatialactor_clip import plugin
from spatialactor_clip.config import ClipConfig

CPU = torch.device("cpu")
INSTRUCTIONS = ["pick up the red cube", "stack the blue cube on top of the green cube"]


def make_ctx(text_max_length: int = 16) -> BuildContext:
    return BuildContext(
        model=ModelConfig(width=96, heads=8, image_size=64, token_stride=8, text_max_length=text_max_length),
        resolve_weights=lambda ref: ref.path,
    )


def tiny_clip_model(hidden: int = 32):
    from transformers import CLIPConfig, CLIPModel

    from spatialactor_clip.model import text_config, vision_config

    torch.manual_seed(0)
    vc, tc = vision_config("tiny").to_dict(), text_config("tiny").to_dict()
    vc.update(hidden_size=hidden)
    return CLIPModel(CLIPConfig(vision_config=vc, text_config=tc)).eval()


def test_registered_kind() -> None:
    registry = ComponentRegistry()
    plugin.spatialactor_register_components(registry.scoped("clip"))
    entry = registry.entry("semantic", "clip")
    assert entry.config_cls is ClipConfig and entry.tiny().arch == "tiny"
    assert registry.parse("semantic", {"kind": "clip", "arch": "ViT-B/16"}).resolved_layer_ids == (3, 5, 7, 9, 11)


def test_tiny_builds_small_and_matches_specs() -> None:
    enc = plugin.build(plugin.tiny(), make_ctx())
    assert sum(p.numel() for p in enc.parameters()) < 5_000_000  # a few million, not CLIP's ~100 M
    assert isinstance(enc, SemanticEncoder)
    rgb = torch.rand(3, 3, 64, 64)
    feats = enc(rgb)
    check_pyramid(feats, enc.feature_specs, (64, 64), owner="clip tiny")
    assert list(feats) == ["layer0", "layer1"] and enc.feature_specs["layer0"].stride == 16
    assert all(torch.isfinite(f).all() for f in feats.values())


def test_text_tokens_and_mask() -> None:
    enc = plugin.build(plugin.tiny(), make_ctx(text_max_length=12))
    tokens, mask = enc.encode_text(INSTRUCTIONS, CPU)
    assert tokens.shape == (2, 12, enc.text_dim) and enc.text_dim == 32
    assert mask.dtype == torch.bool and mask.sum(1).tolist() == [7, 12]  # the second one is truncated
    assert torch.isfinite(tokens).all()
    own = plugin.build(ClipConfig(arch="tiny", max_length=9), make_ctx(text_max_length=12))
    assert own.encode_text(INSTRUCTIONS[:1], CPU)[0].shape == (1, 9, 32)


def test_text_only_encoder_has_no_image_tower() -> None:
    enc = plugin.build(ClipConfig(arch="tiny", image_features=False), make_ctx())
    assert enc.feature_specs == {} and enc(torch.rand(1, 3, 64, 64)) == {}
    assert not any("image" in name for name, _ in enc.named_parameters())


def test_weights_round_trip(tmp_path: Path) -> None:
    ref_model = tiny_clip_model()
    ref_model.save_pretrained(tmp_path)
    cfg = ClipConfig(arch="tiny", weights=WeightsRef(name="local/tiny-clip", path=tmp_path))
    enc = plugin.build(cfg, make_ctx()).eval()
    rgb = torch.rand(2, 3, 64, 64)
    with torch.no_grad():
        feats = enc(rgb)
        x = (rgb - torch.tensor([0.48145466, 0.4578275, 0.40821073]).view(1, 3, 1, 1)) / torch.tensor(
            [0.26862954, 0.26130258, 0.27577711]
        ).view(1, 3, 1, 1)
        hidden = ref_model.vision_model(pixel_values=x, output_hidden_states=True, interpolate_pos_encoding=True)
        want = hidden.hidden_states[2][:, 1:].transpose(1, 2).reshape(2, 32, 4, 4)
        torch.testing.assert_close(feats["layer1"], want, rtol=0, atol=0)
        tokens, mask = enc.encode_text(INSTRUCTIONS, CPU)
        from spatialactor_clip.tokenizer import clip_tokenizer

        ids = clip_tokenizer()(INSTRUCTIONS, padding="max_length", max_length=16, truncation=True, return_tensors="pt")
        want_tokens = ref_model.text_model(**ids).last_hidden_state
        torch.testing.assert_close(tokens, want_tokens, rtol=0, atol=0)


def test_wrong_architecture_is_refused(tmp_path: Path) -> None:
    from transformers import Dinov2Config, Dinov2Model

    dino = Dinov2Config(hidden_size=32, num_hidden_layers=1, num_attention_heads=2, intermediate_size=64)
    Dinov2Model(dino).save_pretrained(tmp_path / "dino")
    tiny_clip_model(hidden=48).save_pretrained(tmp_path / "wide")
    ctx = make_ctx()
    with pytest.raises(WeightsError, match=r"dino.*'dinov2'.*CLIP tiny"):
        plugin.build(ClipConfig(arch="tiny", weights=WeightsRef(name="x", path=tmp_path / "dino")), ctx)
    with pytest.raises(WeightsError, match=r"wide.*hidden_size=48 \(expected 32\)"):
        plugin.build(ClipConfig(arch="tiny", weights=WeightsRef(name="x", path=tmp_path / "wide")), ctx)
    with pytest.raises(WeightsError, match="does not exist"):
        plugin.build(ClipConfig(arch="tiny", weights=WeightsRef(name="x", path=tmp_path / "nope")), ctx)
    with pytest.raises(WeightsError, match=r"text/"):
        plugin.build(ClipConfig(arch="RN50", weights=WeightsRef(name="x", path=tmp_path / "wide")), ctx)


def test_freezing() -> None:
    enc = plugin.build(ClipConfig(arch="tiny", freeze_text=True, freeze_vision=False), make_ctx())
    enc.train()
    assert not enc.text.training and enc.image.training
    assert not any(p.requires_grad for p in enc.text.parameters())
    loss = sum(f.sum() for f in enc(torch.rand(2, 3, 64, 64)).values()) + enc.encode_text(INSTRUCTIONS, CPU)[0].sum()
    loss.backward()
    assert all(p.grad is not None for p in enc.image.parameters() if p.requires_grad)
    assert all(p.grad is None for p in enc.text.parameters())

    partial = plugin.build(ClipConfig(arch="tiny", layer_ids=(0,)), make_ctx())
    sum(f.sum() for f in partial(torch.rand(1, 3, 64, 64)).values()).backward()
    assert len(partial.image.model.encoder.layers) == 1
    assert all(p.grad is not None for p in partial.image.parameters())

    frozen = plugin.build(ClipConfig(arch="tiny", freeze_vision=True), make_ctx()).train()
    assert not frozen.image.training
    assert not frozen(torch.rand(1, 3, 64, 64))["layer1"].requires_grad


def test_config_errors_echo_values() -> None:
    with pytest.raises(ValidationError, match=r"layer_ids=\(3, 12\).*'ViT-B/16' has 12 levels"):
        ClipConfig(arch="ViT-B/16", layer_ids=(3, 12))
    with pytest.raises(ValidationError, match="max_length"):
        ClipConfig(arch="tiny", max_length=78)
    with pytest.raises(ConfigError, match="max_length=100 exceeds"):
        plugin.build(ClipConfig(arch="tiny"), make_ctx(text_max_length=100))


def test_resnet_tower_loads_weights_and_taps_strided_levels(tmp_path: Path) -> None:
    import timm
    from safetensors.torch import save_file

    from spatialactor_clip.model import ClipResNetTower, timm_image_model

    torch.manual_seed(0)
    full = timm.create_model("resnet50_clip", pretrained=False).eval()
    save_file({k: v.contiguous() for k, v in full.state_dict().items()}, tmp_path / "vision.safetensors")
    loaded = timm_image_model("RN50", tmp_path / "vision.safetensors")
    rgb = torch.rand(2, 3, 64, 64)
    with torch.no_grad():
        torch.testing.assert_close(loaded(rgb), full(rgb), rtol=0, atol=0)

    tower = ClipResNetTower(loaded, (1, 2), freeze=False).train()
    assert {k: (s.channels, s.stride) for k, s in tower.specs.items()} == {"stride4": (256, 4), "stride8": (512, 8)}
    feats = tower(rgb)
    check_pyramid(feats, tower.specs, (64, 64), owner="clip RN50")
    sum(f.mean() for f in feats.values()).backward()
    assert [n for n, p in tower.named_parameters() if p.grad is None] == []  # later stages and head pruned

    torch.save({"not": torch.zeros(1)}, tmp_path / "bad.pt")
    with pytest.raises(WeightsError, match=r"bad.pt as timm resnet50_clip"):
        timm_image_model("RN50", tmp_path / "bad.pt")


def test_rn_tiny_is_the_clip_resnet_shrunk_at_strides_4_and_8(tmp_path: Path) -> None:
    from safetensors.torch import save_file

    from spatialactor_clip.model import timm_image_model

    enc = plugin.build(ClipConfig(arch="RN-tiny"), make_ctx()).train()
    assert {k: (s.channels, s.stride) for k, s in enc.feature_specs.items()} == {"stride4": (32, 4), "stride8": (64, 8)}
    assert sum(p.numel() for p in enc.image.parameters()) < 100_000
    assert enc.text_dim == 32  # the tiny text tower
    rgb = torch.rand(2, 3, 64, 64)
    feats = enc(rgb)
    check_pyramid(feats, enc.feature_specs, (64, 64), owner="clip RN-tiny")
    sum(f.mean() for f in feats.values()).backward()
    assert [n for n, p in enc.image.named_parameters() if p.grad is None] == []

    torch.manual_seed(1)
    full = timm_image_model("RN-tiny").eval()
    save_file({k: v.contiguous() for k, v in full.state_dict().items()}, tmp_path / "vision.safetensors")
    with torch.no_grad():
        torch.testing.assert_close(timm_image_model("RN-tiny", tmp_path / "vision.safetensors")(rgb), full(rgb))
    save_file({"stem.conv1.conv.weight": torch.zeros(1)}, tmp_path / "bad.safetensors")
    with pytest.raises(WeightsError, match=r"bad.safetensors as timm resnet50_clip shrunk to RN-tiny"):
        timm_image_model("RN-tiny", tmp_path / "bad.safetensors")
