"""timm-ResNet geometry encoders: specs from timm's feature_info, norms, inputs, local weights."""

from __future__ import annotations

import pytest
import timm
import torch
from safetensors.torch import save_file
from torchvision.ops.misc import FrozenBatchNorm2d
from torch.testing import assert_close

from spatialactor_builtins.config import DepthResNetConfig, EntangledEncoderConfig
from spatialactor_builtins.geometry import build_depth_resnet, build_entangled
from spatialactor_core.build import BuildContext
from spatialactor_core.config.base import WeightsRef
from spatialactor_core.errors import WeightsError
from spatialactor_core.interfaces import FeatureSpec, check_pyramid
from spatialactor_core.testing import tiny_model_config, tiny_observation

CTX = BuildContext(model=tiny_model_config())


def _inputs():
    obs = tiny_observation(B=1, V=2)
    depth, rgb = obs.depth.flatten(0, 1), obs.rgb.flatten(0, 1)
    return depth, torch.zeros_like(rgb), rgb


def test_specs_come_from_timm_feature_info_and_match_the_maps() -> None:
    enc = build_depth_resnet(DepthResNetConfig(variant="tiny"), CTX)
    assert dict(enc.feature_specs) == {
        "s2": FeatureSpec(16, 2), "s4": FeatureSpec(16, 4), "s8": FeatureSpec(32, 8),
        "s16": FeatureSpec(64, 16), "s32": FeatureSpec(128, 32),
    }  # fmt: skip
    check_pyramid(enc(*_inputs()), enc.feature_specs, (32, 32), owner="depth_resnet")
    r18_cfg = DepthResNetConfig(depth=18, channels=(8, 8, 16, 16), stem_width=8, out_indices=(3, 4))
    r18 = build_depth_resnet(r18_cfg, CTX)
    assert [s.channels for s in r18.feature_specs.values()] == [16, 16]


def test_depth_only_input_is_normalised_depth() -> None:
    enc = build_depth_resnet(DepthResNetConfig(variant="tiny", max_depth=4.0), CTX).eval()
    depth, xyz, rgb = _inputs()
    out = enc(depth, xyz, rgb)
    assert_close(out["s8"], enc(depth, torch.randn_like(xyz), torch.rand_like(rgb))["s8"])  # ignores xyz, rgb
    assert_close(out["s8"], dict(zip(enc.feature_specs, enc.backbone(depth / 4.0)))["s8"])


@pytest.mark.parametrize(("norm", "cls"), [("group", torch.nn.GroupNorm), ("frozen_batch", FrozenBatchNorm2d)])
def test_norm_options(norm: str, cls: type) -> None:
    enc = build_depth_resnet(DepthResNetConfig(variant="tiny", norm=norm, groups=2), CTX)
    kinds = {type(m) for m in enc.modules()}
    assert any(issubclass(k, cls) for k in kinds) and torch.nn.BatchNorm2d not in kinds
    check_pyramid(enc(*_inputs()), enc.feature_specs, (32, 32), owner=norm)
    with pytest.raises(ValueError, match="norm='group'"):
        build_depth_resnet(DepthResNetConfig(variant="tiny", norm="group", groups=5), CTX)


def test_entangled_reads_rgb_depth_and_bounded_xyz() -> None:
    enc = build_entangled(EntangledEncoderConfig.tiny(), CTX).eval()
    assert enc.backbone.conv1[0].in_channels == 7
    depth, _, rgb = _inputs()
    xyz = torch.rand(depth.shape[0], 3, 32, 32)
    out = enc(depth, xyz, rgb)["s8"]
    assert not torch.allclose(enc(depth, xyz + 0.1, rgb)["s8"], out)
    assert not torch.allclose(enc(depth, xyz, rgb * 0.5)["s8"], out)
    lo, hi = torch.tensor(CTX.model.workspace_bounds[0]), torch.tensor(CTX.model.workspace_bounds[1])
    assert_close(enc.lo.flatten(), lo) and assert_close(enc.hi.flatten(), hi)


def test_local_imagenet_style_weights_are_loaded_and_adapted_to_one_channel(tmp_path) -> None:
    src = timm.create_model("resnet10t", pretrained=False, channels=(16, 32, 64, 128), stem_width=8)
    save_file({k: v.contiguous() for k, v in src.state_dict().items()}, str(tmp_path / "model.safetensors"))
    cfg = DepthResNetConfig(variant="tiny", weights=WeightsRef(name="test/resnet10t", path=tmp_path))
    ctx = BuildContext(model=tiny_model_config(), resolve_weights=lambda ref: ref.path)
    sd = build_depth_resnet(cfg, ctx).backbone.state_dict()
    assert_close(sd["conv1.0.weight"], src.state_dict()["conv1.0.weight"].sum(1, keepdim=True))  # RGB summed
    assert torch.equal(sd["layer3.0.conv1.weight"], src.state_dict()["layer3.0.conv1.weight"])
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(WeightsError, match="holds none of model.safetensors"):
        build_depth_resnet(cfg.model_copy(update={"weights": WeightsRef(name="x", path=empty)}), ctx)
