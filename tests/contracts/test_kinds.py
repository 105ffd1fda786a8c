"""Contract tests over every registered kind: they grow automatically as plugins add kinds.

For each kind: its tiny variant builds on the CPU in under a second, its forward matches its
declared feature specs, produces no NaN, sends gradients to every trainable parameter, its state
dict round-trips through safetensors, and a seeded build + forward is deterministic.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import pytest
import torch
from safetensors.torch import load_file, save_file

from spatialactor_core import Catalog
from spatialactor_core.build import BuildContext
from spatialactor_core.config.base import ModelConfig
from spatialactor_core.geometry import unproject_depth
from spatialactor_core.interfaces import HeadOutput, check_pyramid
from spatialactor_core.registry import KindEntry
from spatialactor_core.testing import tiny_observation

MODEL = ModelConfig(image_size=32, width=48, heads=4, view_layers=1, scene_layers=1, neck_width=16, token_stride=8)
B, V, H = 2, 2, 32


def all_kinds() -> list[KindEntry]:
    return list(Catalog.discover().components.all_kinds())


@pytest.fixture(scope="module")
def cat() -> Catalog:
    return Catalog.discover()


def _default(cat: Catalog, slot: str, preferred: str) -> Any:
    kinds = cat.components.kinds(slot)
    kind = preferred if preferred in kinds else kinds[0]
    entry = cat.components.entry(slot, kind)
    return entry.build(entry.tiny(), BuildContext(MODEL))


def _run(entry: KindEntry, module: torch.nn.Module, upstream: dict[str, Any]) -> list[torch.Tensor]:
    """Forward the module on tiny inputs; return every output tensor."""
    obs = tiny_observation(B=B, V=V, H=H, W=H, seed=0)
    rgb, depth = obs.rgb.flatten(0, 1), obs.depth.flatten(0, 1)  # (B*V, C, H, W)
    xyz = unproject_depth(depth, obs.intrinsics.flatten(0, 1), obs.cam_to_world.flatten(0, 1))  # (B*V, 3, H, W)
    if entry.slot == "semantic":
        feats = module(rgb)
        check_pyramid(feats, module.feature_specs, (H, H), owner=entry.kind)
        tokens, mask = module.encode_text(obs.instruction, rgb.device)
        assert tokens.shape[0] == B and tokens.shape[-1] == module.text_dim and mask.shape == tokens.shape[:2]
        return [*feats.values(), tokens]
    if entry.slot == "geometry":
        feats = module(depth, xyz, rgb)
        check_pyramid(feats, module.feature_specs, (H, H), owner=entry.kind)
        return list(feats.values())
    if entry.slot == "depth_expert":
        feats = module(rgb)
        check_pyramid(feats, module.feature_specs, (H, H), owner=entry.kind)
        return list(feats.values())
    if entry.slot == "fusion":
        geo = upstream["geometry"](depth, xyz, rgb)
        expert = upstream["expert"](rgb) if upstream["expert"] is not None else None
        feats = module(geo, expert)
        check_pyramid(feats, module.feature_specs, (H, H), owner=entry.kind)
        return list(feats.values())
    if entry.slot == "posenc":
        n, grid = B * V, (H // MODEL.token_stride, H // MODEL.token_stride)
        tokens = torch.randn(n, grid[0] * grid[1], MODEL.width, generator=torch.Generator().manual_seed(1))
        pts = torch.randn(n, grid[0] * grid[1], 3, generator=torch.Generator().manual_seed(2))
        out = module(tokens, pts, grid)
        assert out.shape == tokens.shape
        return [out]
    if entry.slot == "head":
        h = H // MODEL.token_stride
        tokens = torch.randn(B, V, MODEL.width, h, h, generator=torch.Generator().manual_seed(3))
        out = module(tokens, obs, target_xyz=obs.cam_to_world[:, 0, :3, 3] * 0.0)
        assert isinstance(out, HeadOutput) and out.heatmap_logits.shape[:2] == (B, V)
        return [out.heatmap_logits, out.rot_logits, out.gripper_logits, out.collision_logits]
    raise AssertionError(f"no contract for slot {entry.slot}")


def _build(cat: Catalog, entry: KindEntry) -> tuple[torch.nn.Module, dict[str, Any]]:
    """The kind's tiny module and, for a fusion gate, the tiny upstream modules that feed it."""
    specs: dict[str, Any] = {}
    upstream: dict[str, Callable[..., Any] | None] = {}
    if entry.slot == "fusion":
        geo = _default(cat, "geometry", "depth_resnet")
        specs["geometry"] = geo.feature_specs
        upstream["geometry"] = geo
        expert = None
        if "depth_expert" in entry.config_cls.requires or cat.components.kinds("depth_expert"):
            expert = _default(cat, "depth_expert", "depth_anything_v2")
            specs["depth_expert"] = expert.feature_specs
        upstream["expert"] = expert
    return entry.build(entry.tiny(), BuildContext(MODEL, specs)), upstream


@pytest.mark.parametrize("entry", all_kinds(), ids=lambda e: f"{e.slot}-{e.kind}")
def test_kind_contract(cat: Catalog, entry: KindEntry, tmp_path) -> None:
    _build(cat, entry)  # warm imports of the upstream library
    torch.manual_seed(0)
    start = time.perf_counter()
    module, upstream = _build(cat, entry)
    build_s = time.perf_counter() - start
    assert build_s < 1.0, f"{entry.kind}: tiny() took {build_s:.2f} s to build"

    outputs = _run(entry, module, upstream)
    for out in outputs:
        assert torch.isfinite(out).all(), f"{entry.kind}: non-finite output"

    trainable = [(n, p) for n, p in module.named_parameters() if p.requires_grad]
    if trainable:
        sum(o.float().square().mean() for o in outputs if o.requires_grad).backward()
        missing = [n for n, p in trainable if p.grad is None]
        assert not missing, f"{entry.kind}: no gradient reaches {missing[:5]}"

    # the state dict saves to safetensors (no aliased tensors) and loads back strictly
    path = tmp_path / "kind.safetensors"
    save_file({k: v.detach().contiguous() for k, v in module.state_dict().items()}, str(path))
    module.load_state_dict(load_file(str(path)), strict=True)

    torch.manual_seed(0)
    again = _run(entry, *_build(cat, entry))
    for a, b in zip(outputs, again, strict=True):
        torch.testing.assert_close(a.detach(), b.detach(), rtol=0, atol=0)
