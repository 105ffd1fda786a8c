"""Hook implementations of spatialactor-dino: registers the semantic kind ``dino``."""

from __future__ import annotations

from spatialactor_core.build import BuildContext
from spatialactor_core.hookspecs import hookimpl
from spatialactor_core.interfaces.semantic import SemanticEncoder
from spatialactor_core.registry import ComponentRegistrar

from .config import DinoConfig

__all__ = ["build", "spatialactor_register_components", "tiny"]


def build(cfg: DinoConfig, ctx: BuildContext) -> SemanticEncoder:
    """Build DINOv2 + CLIP text; weights come from ``ctx`` (local directories) or random init."""
    from spatialactor_clip.model import make_text_tower  # torch and transformers are imported only here

    from transformers import Dinov2Model

    from .model import DinoEncoder, DinoImageTower, dinov2_config, load_dinov2

    owner = f"semantic (dino {cfg.variant})"
    image = None
    if cfg.image_features:
        path = ctx.weights_path(cfg.weights, owner=owner)
        model = Dinov2Model(dinov2_config(cfg.variant)) if path is None else load_dinov2(path, cfg.variant, owner=owner)
        image = DinoImageTower(
            model.eval(), cfg.resolved_layer_ids, image_size=ctx.model.image_size, input_size=cfg.input_size,
            freeze=cfg.freeze_vision,
        )  # fmt: skip
    text_arch = cfg.resolved_text_arch
    text_owner = f"semantic (dino, CLIP {text_arch} text)"
    text = make_text_tower(
        text_arch,
        ctx.weights_path(cfg.text_weights, owner=text_owner),
        max_length=cfg.max_length or ctx.model.text_max_length,
        freeze=cfg.freeze_text,
        owner=text_owner,
    )
    return DinoEncoder(image, text)


def tiny() -> DinoConfig:
    """A 2-block, width-32 DINOv2 and the tiny CLIP text tower."""
    return DinoConfig(variant="tiny")


@hookimpl
def spatialactor_register_components(registry: ComponentRegistrar) -> None:
    """Register the ``dino`` semantic encoder."""
    registry.add(DinoConfig, build=build, tiny=tiny)
