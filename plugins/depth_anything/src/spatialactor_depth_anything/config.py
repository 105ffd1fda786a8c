"""Configs of the depth experts, and of their pre-training (pydantic only; no torch here).

Each kind taps intermediate blocks of its ViT backbone and returns them as feature maps; the depth
head is never run. Sizes of every variant are plain numbers here; ``model.py`` turns them into
transformers configs. :class:`SceneConfig` says what ``scenes.py`` renders for pre-training, and
:class:`TrainConfig` how ``pretrain.py`` trains on it.
"""

from __future__ import annotations

from typing import ClassVar, Literal, NamedTuple

from pydantic import Field, NonNegativeFloat, NonNegativeInt, PositiveFloat, PositiveInt, model_validator
from spatialactor_core.config.base import DepthExpertConfig, FrozenModel
from spatialactor_core.sensors import CAMERA_NAMES

__all__ = [
    "DA_VARIANTS",
    "ZOE_VARIANTS",
    "BackboneSize",
    "DepthAnythingV1Config",
    "DepthAnythingV2Config",
    "SceneConfig",
    "TrainConfig",
    "ViTExpertConfig",
    "ZoeDepthConfig",
]


class BackboneSize(NamedTuple):
    """Shape of a ViT backbone and the blocks tapped by default."""

    hidden: int
    blocks: int
    heads: int
    patch: int
    default_layers: tuple[int, ...]


DA_VARIANTS: dict[str, BackboneSize] = {
    "tiny": BackboneSize(32, 5, 2, 14, (0, 1, 2, 3, 4)),
    "vits": BackboneSize(384, 12, 6, 14, (3, 5, 7, 9, 11)),
    "vitb": BackboneSize(768, 12, 12, 14, (3, 5, 7, 9, 11)),  # the reference code's taps
    "vitl": BackboneSize(1024, 24, 16, 14, (7, 11, 15, 19, 23)),  # same relative depths as vitb
}
"""DINOv2 encoders of Depth Anything (v1 and v2 use the same ones)."""

ZOE_VARIANTS: dict[str, BackboneSize] = {
    "tiny": BackboneSize(32, 5, 2, 16, (0, 1, 2, 3, 4)),
    "nk": BackboneSize(1024, 24, 16, 16, (7, 11, 15, 19, 23)),  # as vitl: five levels, like the reference
}
"""BEiT encoders of ZoeDepth.

Every variant taps five blocks by default, so that the expert pairs with a five-level geometry
pyramid (the reference's ResNet-50 scales) whichever variant is chosen; ``tiny()`` taps two.
"""


class ViTExpertConfig(DepthExpertConfig):
    """Fields shared by the ViT-backbone experts; concrete kinds add ``kind`` and ``variant``."""

    sizes: ClassVar[dict[str, BackboneSize]] = DA_VARIANTS
    variant: str
    layer_ids: tuple[int, ...] | None = Field(
        None, description="Backbone blocks tapped (0-based), one feature map each; None: the variant default."
    )
    input_size: PositiveInt | None = Field(
        None,
        description="Square size images are resized to before the backbone (a multiple of the patch); "
        "None: each side rounded to the nearest multiple of the patch (128 -> 126 for patch 14).",
    )

    @property
    def size(self) -> BackboneSize:
        """The backbone shape of ``variant``."""
        return self.sizes[self.variant]

    @property
    def resolved_layer_ids(self) -> tuple[int, ...]:
        """``layer_ids``, or the variant default when None."""
        return self.layer_ids if self.layer_ids is not None else self.size.default_layers

    @model_validator(mode="after")
    def _layers_exist(self) -> ViTExpertConfig:
        size, ids = self.size, self.layer_ids
        if ids is not None:
            if not ids:
                raise ValueError(f"layer_ids=(): tap at least one block of variant {self.variant!r}")
            if len(set(ids)) != len(ids):
                raise ValueError(f"layer_ids={ids}: repeated entries")
            bad = [i for i in ids if not 0 <= i < size.blocks]
            if bad:
                raise ValueError(
                    f"layer_ids={ids}, but variant {self.variant!r} has {size.blocks} blocks "
                    f"(valid ids 0..{size.blocks - 1}); bad: {bad}"
                )
        if self.input_size is not None and self.input_size % size.patch:
            raise ValueError(
                f"input_size={self.input_size} is not a multiple of the patch size {size.patch} of {self.variant!r}"
            )
        return self


class DepthAnythingV2Config(ViTExpertConfig):
    """Depth Anything V2: only its DINOv2 encoder (no DPT head), frozen; maps of stride ~14.

    Default taps: vits/vitb (3, 5, 7, 9, 11), vitl (7, 11, 15, 19, 23), tiny (0, 1, 2, 3, 4). ``weights``: a
    ``DepthAnythingForDepthEstimation`` directory saved with ``save_pretrained``.
    """

    kind: Literal["depth_anything_v2"] = "depth_anything_v2"
    variant: Literal["tiny", "vits", "vitb", "vitl"] = Field("vitb", description="DINOv2 size (reference: vitb).")


class DepthAnythingV1Config(ViTExpertConfig):
    """Depth Anything (v1): the same DINOv2 encoders and taps as v2, with v1 checkpoints."""

    kind: Literal["depth_anything_v1"] = "depth_anything_v1"
    variant: Literal["tiny", "vits", "vitb", "vitl"] = Field("vitb", description="DINOv2 size.")


class ZoeDepthConfig(ViTExpertConfig):
    """ZoeDepth: only its BEiT encoder (no metric-bins head), frozen; maps of stride 16.

    Default taps: nk (7, 11, 15, 19, 23), tiny (0, 1, 2, 3, 4). (ZoeDepth's own neck reads blocks
    5, 11, 17, 23: set ``layer_ids`` to those and pair with a four-level geometry pyramid if wanted.)
    ``weights``: a ``ZoeDepthForDepthEstimation`` directory saved with ``save_pretrained``.
    """

    sizes: ClassVar[dict[str, BackboneSize]] = ZOE_VARIANTS
    kind: Literal["zoedepth"] = "zoedepth"
    variant: Literal["tiny", "nk"] = Field("nk", description="nk: ZoeDepth-NK (BEiT-L/16 at 384); tiny: tests.")


class SceneConfig(FrozenModel):
    """What is rendered for each task of ``suite`` (``scenes.py``)."""

    suite: str = Field(description="Suite name of spatialactor_core.suites.SUITES, or a task id.")
    scenes: PositiveInt = Field(description="Scenes per task.")
    arm_poses: PositiveInt = Field(2, description="Captures per scene: the reset pose plus arm_poses - 1 random arm configurations.")
    views: tuple[str, ...] = Field(CAMERA_NAMES, min_length=1, description="Camera names of the rig.")
    size: PositiveInt = Field(128, description="Image side in pixels.")
    pose_jitter: NonNegativeFloat = Field(0.04, description="Std (metres) of the static cameras' eye/target offsets.")
    light_jitter: bool = Field(True, description="Scale ambient and directional light by random factors.")
    arm_noise: NonNegativeFloat = Field(0.35, description="Std (radians) of the random offsets of the 7 arm joints.")
    heldout: bool = Field(False, description="Evaluation seeds and the evaluation setting (no jitter); benchmarks only.")


class TrainConfig(FrozenModel):
    """Hyper-parameters of depth pre-training (``pretrain.train_expert``; all recorded in the card
    and the checkpoint)."""

    kind: Literal["depth_anything_v2", "zoedepth"] = Field(
        "depth_anything_v2", description="Expert kind whose architecture is trained (its checkpoint class)."
    )
    variant: Literal["tiny", "vits", "vitb", "vitl", "nk"] = Field(
        "tiny", description="Backbone size: DA_VARIANTS for depth_anything_v2, ZOE_VARIANTS for zoedepth."
    )
    steps: PositiveInt = 3000
    batch_size: PositiveInt = 8
    lr: PositiveFloat = 5e-4
    weight_decay: NonNegativeFloat = 0.01
    warmup: NonNegativeInt = Field(100, description="Linear warm-up steps, then cosine decay.")
    grad_weight: NonNegativeFloat = Field(0.5, description="Weight of the gradient-matching loss.")
    variance_focus: float = Field(0.85, ge=0.0, le=1.0, description="lambda of the scale-invariant log loss.")
    max_depth: PositiveInt = Field(
        10, description="Metres: the deepest the metric head predicts (Depth Anything: sigmoid * max_depth; "
        "ZoeDepth: the end of its bins)."
    )
    input_size: PositiveInt = Field(
        126, description="Square crop size fed to the model, a multiple of the patch (default: 126 for patch 14, "
        "128 for ZoeDepth's patch 16)."
    )
    min_crop: float = Field(0.8, ge=0.1, le=1.0, description="Smallest random crop, as a fraction of the side.")
    seed: int = 0
    checkpoint_seconds: PositiveFloat = Field(120.0, description="Seconds between training-state saves.")

    @property
    def sizes(self) -> dict[str, BackboneSize]:
        """The backbone sizes of ``kind``."""
        return ZOE_VARIANTS if self.kind == "zoedepth" else DA_VARIANTS

    @model_validator(mode="before")
    @classmethod
    def _default_input_size(cls, data: object) -> object:
        if isinstance(data, dict) and data.get("kind") == "zoedepth" and "input_size" not in data:
            return {**data, "input_size": 128}
        return data

    @model_validator(mode="after")
    def _input_fits_patch(self) -> TrainConfig:
        if self.variant not in self.sizes:
            raise ValueError(f"variant={self.variant!r} is not a {self.kind} variant; known: {', '.join(self.sizes)}")
        patch = self.sizes[self.variant].patch
        if self.input_size % patch:
            raise ValueError(f"input_size={self.input_size} is not a multiple of the patch size {patch}")
        return self
