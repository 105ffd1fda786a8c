"""Hook implementations of spatialactor-depth-anything: the depth-expert kinds
``depth_anything_v2``, ``depth_anything_v1`` and ``zoedepth``, and the ``pretrain-expert`` command."""

from __future__ import annotations

import argparse

from spatialactor_core.build import BuildContext
from spatialactor_core.hookspecs import hookimpl
from spatialactor_core.interfaces.depth import DepthExpert
from spatialactor_core.registry import ComponentRegistrar

from .config import DepthAnythingV1Config, DepthAnythingV2Config, ViTExpertConfig, ZoeDepthConfig

__all__ = [
    "build_depth_anything_v1",
    "build_depth_anything_v2",
    "build_zoedepth",
    "spatialactor_add_commands",
    "spatialactor_register_components",
    "tiny_depth_anything_v1",
    "tiny_depth_anything_v2",
    "tiny_zoedepth",
]


def _build(expert_cls: type, cfg: ViTExpertConfig, ctx: BuildContext) -> DepthExpert:
    owner = f"depth_expert ({cfg.kind} {cfg.variant})"
    return expert_cls.create(
        cfg.variant,
        layer_ids=cfg.resolved_layer_ids,
        image_size=ctx.model.image_size,
        input_size=cfg.input_size,
        weights=ctx.weights_path(cfg.weights, owner=owner),
        freeze=cfg.freeze,
        owner=owner,
    )


def build_depth_anything_v2(cfg: DepthAnythingV2Config, ctx: BuildContext) -> DepthExpert:
    """Depth Anything V2's DINOv2 encoder; transformers is imported only here."""
    from .model import DepthAnythingV2Expert

    return _build(DepthAnythingV2Expert, cfg, ctx)


def build_depth_anything_v1(cfg: DepthAnythingV1Config, ctx: BuildContext) -> DepthExpert:
    """Depth Anything (v1)'s DINOv2 encoder."""
    from .model import DepthAnythingV1Expert

    return _build(DepthAnythingV1Expert, cfg, ctx)


def build_zoedepth(cfg: ZoeDepthConfig, ctx: BuildContext) -> DepthExpert:
    """ZoeDepth's BEiT encoder."""
    from .model import ZoeDepthExpert

    return _build(ZoeDepthExpert, cfg, ctx)


def tiny_depth_anything_v2() -> DepthAnythingV2Config:
    """A 5-block, width-32 DINOv2 (random init), two levels (blocks 1 and 3)."""
    return DepthAnythingV2Config(variant="tiny", layer_ids=(1, 3))


def tiny_depth_anything_v1() -> DepthAnythingV1Config:
    """A 5-block, width-32 DINOv2 (random init), two levels (blocks 1 and 3)."""
    return DepthAnythingV1Config(variant="tiny", layer_ids=(1, 3))


def tiny_zoedepth() -> ZoeDepthConfig:
    """A 5-block, width-32 BEiT (random init), two levels (blocks 1 and 3)."""
    return ZoeDepthConfig(variant="tiny", layer_ids=(1, 3))


@hookimpl
def spatialactor_register_components(registry: ComponentRegistrar) -> None:
    """Register the three depth experts."""
    registry.add(DepthAnythingV2Config, build=build_depth_anything_v2, tiny=tiny_depth_anything_v2)
    registry.add(DepthAnythingV1Config, build=build_depth_anything_v1, tiny=tiny_depth_anything_v1)
    registry.add(ZoeDepthConfig, build=build_zoedepth, tiny=tiny_zoedepth)


@hookimpl
def spatialactor_add_commands(subparsers: argparse._SubParsersAction) -> None:
    """Add ``spatialactor pretrain-expert`` (handler and heavy imports in :mod:`.commands`)."""
    from .commands import add_pretrain_command

    add_pretrain_command(subparsers)
