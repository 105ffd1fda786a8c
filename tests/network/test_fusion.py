"""The SGM gate is exactly G * F_raw + (1 - G) * F_expert; fusions are built from specs only."""

from __future__ import annotations

import pytest
import torch
from torch.testing import assert_close

from spatialactor_builtins.config import ConcatFusionConfig, RawOnlyFusionConfig, SGMGateConfig
from spatialactor_builtins.fusion import build_concat, build_raw_only, build_sgm_gate
from spatialactor_core.build import BuildContext
from spatialactor_core.interfaces import FeatureSpec, check_pyramid
from spatialactor_core.testing import tiny_model_config

GEO = {"s4": FeatureSpec(6, 4), "s8": FeatureSpec(10, 8)}
EXPERT = {"layer0": FeatureSpec(5, 8), "layer1": FeatureSpec(5, 8)}


def _ctx(expert: dict[str, FeatureSpec] | None = EXPERT) -> BuildContext:
    specs = {"geometry": GEO} | ({"depth_expert": expert} if expert is not None else {})
    return BuildContext(model=tiny_model_config(), specs=specs)


def _inputs() -> tuple[dict[str, torch.Tensor], dict[str, torch.Tensor]]:
    g = torch.Generator().manual_seed(0)
    geo = {"s4": torch.randn(2, 6, 8, 8, generator=g), "s8": torch.randn(2, 10, 4, 4, generator=g)}
    expert = {n: torch.randn(2, 5, 4, 4, generator=g) for n in EXPERT}
    return geo, expert


@pytest.mark.parametrize("gate", ["pixel", "channel"])
def test_gate_forced_to_one_gives_raw_and_to_zero_gives_projected_expert(gate: str) -> None:
    fusion = build_sgm_gate(SGMGateConfig(gate=gate, mid_channels=8), _ctx()).eval()
    geo, expert = _inputs()
    gates = fusion.gates(geo, expert)
    assert gates["s4"][0].shape == ((2, 1, 8, 8) if gate == "pixel" else (2, 6, 8, 8))
    out = fusion(geo, expert)
    check_pyramid(out, fusion.feature_specs, (32, 32), owner="sgm_gate")
    g, guide = gates["s8"]
    assert_close(out["s8"], g * geo["s8"] + (1 - g) * guide)  # the paper's equation
    for value, expected in ((1.0, lambda n: geo[n]), (0.0, lambda n: gates[n][1])):
        with torch.no_grad():
            for mlp in fusion.mlp.values():
                mlp[-1].weight.zero_()
                mlp[-1].bias.fill_(50.0 if value else -50.0)
        forced = fusion(geo, expert)
        for name in GEO:
            assert_close(forced[name], expected(name), atol=1e-6, rtol=0)
    # The expert branch is the 1x1 projection of the paired level, resized to the geometry map.
    proj = fusion.project.proj["s4"](expert["layer0"])
    assert_close(gates["s4"][1], torch.nn.functional.interpolate(proj, size=(8, 8), mode="bilinear"))


def test_gate_mlp_is_conv_norm_relu_conv() -> None:
    fusion = build_sgm_gate(SGMGateConfig(mid_channels=8, norm="group", groups=4), _ctx())
    kinds = [type(m).__name__ for m in fusion.mlp["s4"]]
    assert kinds == ["Conv2d", "GroupNorm", "ReLU", "Conv2d"]
    assert fusion.mlp["s4"][0].in_channels == 12 and fusion.mlp["s4"][-1].out_channels == 1


def test_level_count_mismatch_names_both_pyramids() -> None:
    with pytest.raises(ValueError, match=r"declares 1 levels .*layer0.* declares 2 scales .*s4"):
        build_sgm_gate(SGMGateConfig(), _ctx({"layer0": FeatureSpec(5, 8)}))
    with pytest.raises(ValueError, match="depth_expert"):
        build_concat(ConcatFusionConfig(), _ctx(None))


def test_concat_and_raw_only() -> None:
    geo, expert = _inputs()
    concat = build_concat(ConcatFusionConfig(), _ctx())
    out = concat(geo, expert)
    check_pyramid(out, concat.feature_specs, (32, 32), owner="concat")
    raw = build_raw_only(RawOnlyFusionConfig(), _ctx(None))
    assert all(raw(geo, None)[n] is geo[n] for n in GEO)
    assert RawOnlyFusionConfig.requires == frozenset() and SGMGateConfig.requires == {"depth_expert"}
