"""Spatial Transformer masking and the neck's level selection."""

from __future__ import annotations

import torch
from torch.testing import assert_close
from torchvision.ops import FeaturePyramidNetwork

from spatialactor_core.interfaces import FeatureSpec
from spatialactor_core.neck import FeatureNeck
from spatialactor_core.transformer import SpatialTransformer


def test_padded_text_tokens_are_ignored_and_views_interact_only_at_scene_level() -> None:
    torch.manual_seed(0)
    net = SpatialTransformer(24, heads=2, view_layers=1, scene_layers=1, ffn_mult=2, dropout=0.1).eval()
    tokens, text = torch.randn(2, 3, 4, 24), torch.randn(2, 5, 24)
    mask = torch.tensor([[True, True, False, False, False], [True] * 5])
    out = net(tokens, text, mask)
    assert out.shape == (2, 3, 4, 24)
    noisy = text.clone()
    noisy[0, 2:] = 100.0
    assert_close(net(tokens, noisy, mask), out)
    changed = text.clone()
    changed[0, 0] += 1.0
    assert not torch.allclose(net(tokens, changed, mask)[0], out[0])
    only_view = SpatialTransformer(24, heads=2, view_layers=1, scene_layers=0, ffn_mult=2, dropout=0.0).eval()
    other = tokens.clone()
    other[:, 1] += 1.0
    assert_close(only_view(other, text, mask)[:, 0], only_view(tokens, text, mask)[:, 0])


def test_neck_keeps_token_stride_level_and_matches_full_fpn() -> None:
    torch.manual_seed(0)
    geo = {"s2": FeatureSpec(4, 2), "s4": FeatureSpec(6, 4), "s8": FeatureSpec(8, 8), "s16": FeatureSpec(10, 16)}
    sem = {"a": FeatureSpec(5, 4), "b": FeatureSpec(7, 16)}
    neck = FeatureNeck(sem, geo, neck_width=12, width=18, token_stride=4, image_size=32)
    assert neck.levels == ["s4", "s8", "s16"] and neck.kept == "s4" and neck.unused == ["s2"]
    assert neck.semantic_of == {"s4": "a", "s8": "a", "s16": "b"}
    g = {n: torch.randn(2, s.channels, 32 // s.stride, 32 // s.stride) for n, s in geo.items()}
    s = {n: torch.randn(2, sp.channels, 32 // sp.stride, 32 // sp.stride) for n, sp in sem.items()}
    out = neck(s, g)
    assert out.shape == (2, 18, 8, 8)
    # The kept level equals that of a full torchvision FPN sharing the used weights.
    full = FeaturePyramidNetwork([4 + 5, 6 + 5, 8 + 5, 10 + 7], 12)
    for i in range(3):
        full.inner_blocks[i + 1].load_state_dict(neck.fpn.inner_blocks[i].state_dict())
    full.layer_blocks[1].load_state_dict(neck.fpn.layer_blocks[0].state_dict())
    up = lambda t, n: torch.nn.functional.interpolate(t, size=g[n].shape[-2:], mode="bilinear")  # noqa: E731
    merged = {n: torch.cat([g[n], up(s["a" if n != "s16" else "b"], n)], 1) for n in geo}
    assert_close(neck.out(full(merged)["s4"]), out, atol=1e-5, rtol=1e-5)
    out.sum().backward()
    assert all(p.grad is not None for p in neck.parameters())


def test_neck_resizes_when_no_level_has_the_token_stride_and_works_without_semantics() -> None:
    geo = {"s4": FeatureSpec(6, 4), "s16": FeatureSpec(8, 16)}
    neck = FeatureNeck({}, geo, neck_width=8, width=12, token_stride=8, image_size=32)
    assert neck.kept == "s4"  # |log(4/8)| == |log(16/8)|: ties go to the finer level
    out = neck({}, {"s4": torch.randn(1, 6, 8, 8), "s16": torch.randn(1, 8, 2, 2)})
    assert out.shape == (1, 12, 4, 4)
    vit = {"layer3": FeatureSpec(5, 16), "layer7": FeatureSpec(5, 16), "layer11": FeatureSpec(5, 16)}
    assert FeatureNeck(vit, geo, neck_width=8, width=12, token_stride=8, image_size=32).semantic_of == {
        "s4": "layer11", "s16": "layer11"
    }  # several ViT taps at one stride: the deepest
