"""Hook implementations of spatialactor-clip: registers the semantic kind ``clip``."""

from __future__ import annotations

from spatialactor_core.build import BuildContext
from spatialactor_core.hookspecs import hookimpl
from spatialactor_core.interfaces.semantic import SemanticEncoder
from spatialactor_core.registry import ComponentRegistrar

from .config import ClipConfig

__all__ = ["build", "spatialactor_register_components", "tiny"]


def build(cfg: ClipConfig, ctx: BuildContext) -> SemanticEncoder:
    """Build the CLIP encoder; weights come from ``ctx`` (a local directory) or random init."""
    from .model import make_clip_encoder  # torch, transformers and timm are imported only here

    owner = f"semantic (clip {cfg.arch})"
    return make_clip_encoder(
        cfg.arch,
        layer_ids=cfg.resolved_layer_ids,
        image_features=cfg.image_features,
        weights=ctx.weights_path(cfg.weights, owner=owner),
        max_length=cfg.max_length or ctx.model.text_max_length,
        freeze_text=cfg.freeze_text,
        freeze_vision=cfg.freeze_vision,
        owner=owner,
    )


def tiny() -> ClipConfig:
    """A 2-block ViT (width 32, patch 16) and a 2-layer text tower over the real CLIP vocabulary."""
    return ClipConfig(arch="tiny")


@hookimpl
def spatialactor_register_components(registry: ComponentRegistrar) -> None:
    """Register the ``clip`` semantic encoder."""
    registry.add(ClipConfig, build=build, tiny=tiny)
