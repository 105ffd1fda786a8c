"""Configs of the CLIP semantic encoder (pydantic only; no torch here)."""

from __future__ import annotations

from typing import Literal

from pydantic import Field, PositiveInt, model_validator
from spatialactor_core.config.base import SemanticEncoderConfig

__all__ = [
    "CLIP_CONTEXT_LENGTH",
    "DEFAULT_LAYER_IDS",
    "NUM_LEVELS",
    "TEXT_WIDTH",
    "ClipArch",
    "ClipConfig",
    "check_layer_ids",
]

ClipArch = Literal["ViT-B/16", "RN50", "RN101", "tiny", "RN-tiny"]

CLIP_CONTEXT_LENGTH = 77
"""Positions of CLIP's text tower (every OpenAI CLIP model)."""

NUM_LEVELS: dict[str, int] = {"ViT-B/16": 12, "tiny": 2, "RN50": 5, "RN101": 5, "RN-tiny": 5}
"""Tappable levels per arch: transformer blocks for ViTs, timm feature levels (strides 2-32) for ResNets."""

DEFAULT_LAYER_IDS: dict[str, tuple[int, ...]] = {
    "ViT-B/16": (3, 5, 7, 9, 11),
    "tiny": (0, 1),
    "RN50": (0, 1, 2, 3, 4),
    "RN101": (0, 1, 2, 3, 4),
    "RN-tiny": (1, 2),
}

TEXT_WIDTH: dict[str, int] = {"ViT-B/16": 512, "RN50": 512, "RN101": 512, "tiny": 32, "RN-tiny": 32}
"""Width of the text tokens (the text transformer's hidden size, before CLIP's projection)."""


def check_layer_ids(layer_ids: tuple[int, ...], arch: str, *, field: str = "layer_ids") -> None:
    """Raise ``ValueError`` (echoing the values) unless ``layer_ids`` are distinct levels of ``arch``."""
    n = NUM_LEVELS[arch]
    if not layer_ids:
        raise ValueError(f"{field}=(): tap at least one level of arch {arch!r}")
    if len(set(layer_ids)) != len(layer_ids):
        raise ValueError(f"{field}={layer_ids}: repeated entries")
    bad = [i for i in layer_ids if not 0 <= i < n]
    if bad:
        raise ValueError(f"{field}={layer_ids}, but arch {arch!r} has {n} levels (valid ids 0..{n - 1}); bad: {bad}")


class ClipConfig(SemanticEncoderConfig):
    """CLIP image features (multi-level maps) and text tokens.

    ViT archs (transformers ``CLIPVisionModel``) give maps of stride = patch size from the tapped
    blocks; ResNet archs (timm ``resnet50_clip`` / ``resnet101_clip``) give their feature levels at
    strides 2, 4, 8, 16, 32. The text tower is transformers ``CLIPTextModel``.

    ``weights`` names a local directory: for ViT archs a ``CLIPModel`` (or a ``CLIPVisionModel`` /
    ``CLIPTextModel``) saved with ``save_pretrained``; for ResNet archs a directory holding
    ``vision.safetensors`` (a timm or OpenAI-CLIP state dict of the image tower) and ``text/`` (a
    transformers CLIP text checkpoint).
    """

    kind: Literal["clip"] = "clip"
    arch: ClipArch = Field(
        "RN101",
        description="CLIP model: RN101 (reference code), RN50, ViT-B/16; for CPU training and tests tiny (a "
        "2-block ViT, patch 16) or RN-tiny (the CLIP ResNet with one narrow block per stage, taps at strides 4, 8).",
    )
    layer_ids: tuple[int, ...] | None = Field(
        None,
        description="Levels tapped as feature maps: ViT blocks (0-based) or ResNet feature levels 0..4; "
        "None: the arch default (ViT-B/16 (3,5,7,9,11), RN (0,1,2,3,4), tiny (0,1), RN-tiny (1,2)).",
    )
    max_length: PositiveInt | None = Field(
        None, le=CLIP_CONTEXT_LENGTH, description="Text tokens kept (padded/truncated); None: model.text_max_length."
    )
    freeze_text: bool = Field(True, description="Keep the text tower frozen (eval mode, no gradient), as in RVT-2.")
    freeze_vision: bool = Field(False, description="Keep the image tower frozen (eval mode, no gradient).")

    @property
    def resolved_layer_ids(self) -> tuple[int, ...]:
        """``layer_ids``, or the arch default when None."""
        return self.layer_ids if self.layer_ids is not None else DEFAULT_LAYER_IDS[self.arch]

    @model_validator(mode="after")
    def _layers_exist(self) -> ClipConfig:
        if self.layer_ids is not None:
            check_layer_ids(self.layer_ids, self.arch)
        return self
