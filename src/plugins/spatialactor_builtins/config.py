"""Configs of the built-in kinds (pydantic only; no torch import).

Each config's defaults are the paper-size model; ``tiny()`` on each class gives the small random
variant that tests and the CPU preset use.
"""

from __future__ import annotations

from typing import Literal

from pydantic import Field, PositiveFloat, PositiveInt, model_validator

from spatialactor_core.config.base import (
    ActionHeadConfig,
    FusionConfig,
    GeometryEncoderConfig,
    PositionEncodingConfig,
)

__all__ = [
    "ConcatFusionConfig",
    "DepthResNetConfig",
    "EntangledEncoderConfig",
    "HeatmapSE3Config",
    "Learned2DConfig",
    "NoPositionEncodingConfig",
    "RawOnlyFusionConfig",
    "ResNetGeometryFields",
    "Rotary3DConfig",
    "SGMGateConfig",
]

NormKind = Literal["batch", "group", "frozen_batch"]
TINY_RESNET = (10, (16, 32, 64, 128), 8)  # depth, stage channels, stem width of variant="tiny"


class ResNetGeometryFields(GeometryEncoderConfig):
    """Fields shared by the timm-ResNet geometry encoders (not a kind by itself)."""

    variant: Literal["standard", "tiny"] = Field(
        "standard",
        description="standard: timm resnet{depth} with the given channels/stem_width; tiny: the CPU-scale "
        "backbone (resnet10t layout, one block per stage, channels 16-32-64-128, 8-channel stem), which "
        "ignores depth, channels and stem_width.",
    )
    depth: Literal[10, 14, 18, 26, 34, 50, 101] = Field(
        50, description="ResNet depth: 10/14 are timm's resnet10t/resnet14t, others resnet{depth}."
    )
    channels: tuple[PositiveInt, PositiveInt, PositiveInt, PositiveInt] | None = Field(
        None, description="Stage widths before block expansion; None keeps timm's (64, 128, 256, 512)."
    )
    stem_width: PositiveInt | None = Field(None, description="Stem channels; None keeps timm's default.")
    out_indices: tuple[int, ...] = Field(
        (0, 1, 2, 3, 4), description="timm feature levels kept (0 = stem, stride 2; 4 = last stage, stride 32)."
    )
    norm: NormKind = Field(
        "batch", description="batch: BatchNorm; group: GroupNorm (small batches); frozen_batch: FrozenBatchNorm2d."
    )
    groups: PositiveInt = Field(8, description="GroupNorm groups (norm='group' only); must divide every width.")
    max_depth: PositiveFloat = Field(2.0, description="Depth (m) mapped to 1.0; depth is divided by it.")

    def backbone(self) -> tuple[int, tuple[int, int, int, int] | None, int | None]:
        """The effective ``(depth, channels, stem_width)`` after applying ``variant``."""
        if self.variant == "tiny":
            return TINY_RESNET
        return self.depth, self.channels, self.stem_width

    @model_validator(mode="after")
    def _check_indices(self) -> ResNetGeometryFields:
        idx = self.out_indices
        if not idx or any(i < 0 or i > 4 for i in idx) or list(idx) != sorted(set(idx)):
            raise ValueError(f"out_indices={idx}: need increasing, distinct levels in 0..4")
        return self


class DepthResNetConfig(ResNetGeometryFields):
    """A timm ResNet on raw depth only (the paper's decoupled geometry encoder, ResNet-50)."""

    kind: Literal["depth_resnet"] = "depth_resnet"

    @classmethod
    def tiny(cls) -> DepthResNetConfig:
        """The tiny variant at strides 4 and 8 (two levels, like the tiny depth experts)."""
        return cls(variant="tiny", out_indices=(1, 2))


class EntangledEncoderConfig(ResNetGeometryFields):
    """RVT-2-style shared encoder of RGB + depth + xyz (the ``decouple``-off baseline).

    Input channels: RGB (3, in [0, 1] mapped to [-1, 1]), depth / max_depth (1), and the world
    points normalised to [-1, 1] by ``model.workspace_bounds`` (3; 0 where depth is invalid).
    """

    kind: Literal["entangled"] = "entangled"

    @classmethod
    def tiny(cls) -> EntangledEncoderConfig:
        """The tiny variant at strides 4 and 8."""
        return cls(variant="tiny", out_indices=(1, 2))


class SGMGateConfig(FusionConfig):
    """The paper's SGM: ``G = sigmoid(MLP([F_expert, F_raw]))``, ``F = G*F_raw + (1-G)*F_expert``.

    Expert levels are paired with geometry scales in declaration order; each is projected by a 1x1
    conv to the geometry channels and resized (bilinear) to the geometry map. The MLP is
    ``1x1 conv -> norm -> ReLU -> 1x1 conv``.
    """

    requires = frozenset({"depth_expert"})
    kind: Literal["sgm_gate"] = "sgm_gate"
    gate: Literal["pixel", "channel"] = Field(
        "pixel", description="pixel: one gate value per pixel (the reference); channel: one per channel and pixel."
    )
    mid_channels: PositiveInt = Field(128, description="Hidden channels of the gate MLP.")
    norm: Literal["batch", "group"] = Field("batch", description="Norm inside the gate MLP (reference: batch).")
    groups: PositiveInt = Field(8, description="GroupNorm groups when norm='group'.")

    @classmethod
    def tiny(cls) -> SGMGateConfig:
        return cls(mid_channels=16)


class ConcatFusionConfig(FusionConfig):
    """Concatenate the projected expert features with the raw ones; 1x1 conv back per scale."""

    requires = frozenset({"depth_expert"})
    kind: Literal["concat"] = "concat"

    @classmethod
    def tiny(cls) -> ConcatFusionConfig:
        return cls()


class RawOnlyFusionConfig(FusionConfig):
    """Raw-depth features only (the ``sgm``-off ablation); ignores any depth expert."""

    kind: Literal["raw_only"] = "raw_only"

    @classmethod
    def tiny(cls) -> RawOnlyFusionConfig:
        return cls()


class Rotary3DConfig(PositionEncodingConfig):
    """The paper's 3D rotary encoding: ``D/3`` dims per axis, ``omega_k = base^(-2k/d)``.

    ``T = H * cos_pos + rot(H) * sin_pos`` with cos/sin concatenated over x, y, z.
    """

    kind: Literal["rotary3d"] = "rotary3d"
    base: PositiveFloat = Field(10000.0, description="lambda, the frequency base.")
    mode: Literal["features", "qk"] = Field(
        "features",
        description="features: rotate the token features once before attention (the reference); "
        "qk: rotate queries and keys inside every attention (head_dim/3 dims per axis).",
    )
    scale: PositiveFloat = Field(
        1.0,
        description="Multiplies xyz (metres) before encoding. Workspace coordinates span ~1 m, far less than "
        "the 2*pi/omega_k wavelengths of most frequencies, so >1 spreads them; 1.0 is faithful.",
    )

    @classmethod
    def tiny(cls) -> Rotary3DConfig:
        return cls()


class Learned2DConfig(PositionEncodingConfig):
    """A learned embedding per token-grid position (the ``spt``-off ablation)."""

    kind: Literal["learned2d"] = "learned2d"
    init_std: PositiveFloat = Field(0.02, description="Std of the truncated-normal initialisation.")

    @classmethod
    def tiny(cls) -> Learned2DConfig:
        return cls()


class NoPositionEncodingConfig(PositionEncodingConfig):
    """No position information at all."""

    kind: Literal["none"] = "none"

    @classmethod
    def tiny(cls) -> NoPositionEncodingConfig:
        return cls()


class HeatmapSE3Config(ActionHeadConfig):
    """ConvexUp per-view heatmaps lifted to 3D; Euler bins, gripper and collision from an MLP.

    Translation: a ``grid_size^3`` grid over ``model.workspace_bounds`` is scored by summing each
    view's heatmap log-probability at the point's projection (the view's minimum where the point
    falls outside it); ``refine_steps`` times, a finer grid spanning two cells around the best point
    is scored again.
    """

    kind: Literal["heatmap_se3"] = "heatmap_se3"
    up_hidden: PositiveInt = Field(128, description="Hidden channels of the ConvexUp decoder.")
    mask_scale: PositiveFloat = Field(0.1, description="Scale of the ConvexUp mask logits (RAFT / RVT-2).")
    grid_size: PositiveInt = Field(64, description="Candidate points per axis of the 3D translation grid.")
    refine_steps: int = Field(1, ge=0, description="Coarse-to-fine refinements of the translation grid.")
    rot_bins: PositiveInt = Field(72, description="Bins per Euler axis over [-180, 180).")
    mlp_hidden: PositiveInt = Field(256, description="Hidden width of the rotation / gripper / collision MLP.")
    sigma: PositiveFloat = Field(1.5, description="Std (pixels) of the Gaussian heatmap target.")
    trans_weight: float = Field(1.0, ge=0, description="Weight of the heatmap loss.")
    rot_weight: float = Field(1.0, ge=0, description="Weight of the Euler-bin loss (summed over axes).")
    gripper_weight: float = Field(1.0, ge=0, description="Weight of the gripper loss.")
    collision_weight: float = Field(1.0, ge=0, description="Weight of the ignore-collision loss.")

    @classmethod
    def tiny(cls) -> HeatmapSE3Config:
        return cls(up_hidden=16, grid_size=16, refine_steps=1, mlp_hidden=32)
