"""Config of the DINOv2 semantic encoder (pydantic only; no torch here)."""

from __future__ import annotations

from typing import Literal, NamedTuple

from pydantic import Field, PositiveInt, model_validator
from spatialactor_clip.config import CLIP_CONTEXT_LENGTH, ClipArch
from spatialactor_core.config.base import SemanticEncoderConfig, WeightsRef

__all__ = ["DINO_VARIANTS", "DinoConfig", "DinoSize"]


class DinoSize(NamedTuple):
    """Shape of a DINOv2 ViT and the blocks tapped by default."""

    hidden: int
    blocks: int
    heads: int
    patch: int
    default_layers: tuple[int, ...]


DINO_VARIANTS: dict[str, DinoSize] = {
    "tiny": DinoSize(32, 2, 2, 14, (0, 1)),
    "vits14": DinoSize(384, 12, 6, 14, (3, 5, 7, 9, 11)),
    "vitb14": DinoSize(768, 12, 12, 14, (3, 5, 7, 9, 11)),
}


class DinoConfig(SemanticEncoderConfig):
    """DINOv2 image features (the paper's backbone ablation) with a CLIP text tower.

    DINOv2 has no language tower, so the text tokens come from spatialactor-clip's CLIP text tower
    (arch ``text_arch``, weights ``text_weights``). Maps come from the tapped blocks after DINOv2's
    final layer norm, at stride ~14 (images are resized to a multiple of 14: 128 -> 126, a 9x9 grid).
    ``weights``: a ``Dinov2Model`` directory saved with ``save_pretrained``.
    """

    kind: Literal["dino"] = "dino"
    variant: Literal["tiny", "vits14", "vitb14"] = Field("vitb14", description="DINOv2 size; tiny for tests.")
    layer_ids: tuple[int, ...] | None = Field(
        None, description="Blocks tapped (0-based); None: the variant default (vits14/vitb14 (3,5,7,9,11), tiny (0,1))."
    )
    input_size: PositiveInt | None = Field(
        None,
        description="Square size images are resized to (a multiple of 14); None: each side rounded to the "
        "nearest multiple of 14.",
    )
    freeze_vision: bool = Field(False, description="Keep DINOv2 frozen (eval mode, no gradient).")
    text_arch: ClipArch | None = Field(
        None,
        description="CLIP text tower (the same transformer for RN50/RN101/ViT-B/16); None: 'tiny' for the tiny "
        "variant, else 'RN101' (the reference's CLIP, so that the ablation swaps only the image backbone).",
    )
    text_weights: WeightsRef | None = Field(
        None, description="CLIP (or CLIP-text) checkpoint directory of the text tower; None: random init."
    )
    freeze_text: bool = Field(True, description="Keep the text tower frozen, as in RVT-2.")
    max_length: PositiveInt | None = Field(
        None, le=CLIP_CONTEXT_LENGTH, description="Text tokens kept; None: model.text_max_length."
    )

    @property
    def size(self) -> DinoSize:
        """The backbone shape of ``variant``."""
        return DINO_VARIANTS[self.variant]

    @property
    def resolved_layer_ids(self) -> tuple[int, ...]:
        """``layer_ids``, or the variant default when None."""
        return self.layer_ids if self.layer_ids is not None else self.size.default_layers

    @property
    def resolved_text_arch(self) -> ClipArch:
        """``text_arch``, or the variant's default when None."""
        if self.text_arch is not None:
            return self.text_arch
        return "tiny" if self.variant == "tiny" else "RN101"

    @model_validator(mode="after")
    def _check(self) -> DinoConfig:
        size, ids = self.size, self.layer_ids
        if ids is not None:
            bad = [i for i in ids if not 0 <= i < size.blocks]
            if not ids or bad or len(set(ids)) != len(ids):
                raise ValueError(
                    f"layer_ids={ids}: need distinct ids in 0..{size.blocks - 1} "
                    f"(variant {self.variant!r} has {size.blocks} blocks)"
                )
        if self.input_size is not None and self.input_size % size.patch:
            raise ValueError(f"input_size={self.input_size} is not a multiple of the patch size {size.patch}")
        return self
