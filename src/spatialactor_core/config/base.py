"""Base configs: one pydantic base per slot, the model-level settings, and the pipeline config.

Slot configs carry a ``kind`` discriminator. Concrete kinds are defined by plugins and join at run
time through :class:`~spatialactor_core.registry.ComponentRegistry`, which is the only place that
maps a ``kind`` string to a class.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Annotated, Any, ClassVar, Literal, get_args, no_type_check

from pydantic import (
    BaseModel,
    BeforeValidator,
    ConfigDict,
    Field,
    NonNegativeFloat,
    PositiveInt,
    SerializeAsAny,
    ValidationInfo,
    model_validator,
)

from ..sensors import CAMERA_NAMES, PROPRIO_DIM
from ..workspace import DEFAULT_WORKSPACE_BOUNDS

__all__ = [
    "SLOTS",
    "ActionHeadConfig",
    "ComponentConfig",
    "DepthExpertConfig",
    "FiniteFloat",
    "FrozenModel",
    "FusionConfig",
    "GeometryEncoderConfig",
    "ModelConfig",
    "PipelineConfig",
    "PositionEncodingConfig",
    "SemanticEncoderConfig",
    "Slot",
    "VirtualViewsConfig",
    "WeightsRef",
    "config_hash",
    "json_hash",
]

Slot = Literal["semantic", "geometry", "depth_expert", "fusion", "posenc", "head"]
SLOTS: tuple[Slot, ...] = get_args(Slot)


def _refuse_bool(value: Any) -> Any:
    if isinstance(value, bool):  # pydantic would read YAML's true/false as 1.0/0.0
        raise ValueError("expected a number, got a boolean")
    return value


FiniteFloat = Annotated[float, BeforeValidator(_refuse_bool), Field(allow_inf_nan=False)]
"""A float that is finite and not a boolean. Strings still parse: YAML 1.1 reads ``1e-3`` as one.
Integer fields use ``Field(strict=True)`` instead, which refuses booleans, strings and floats."""


class FrozenModel(BaseModel):
    """Frozen data with no unknown fields."""

    model_config = ConfigDict(extra="forbid", frozen=True)


class WeightsRef(FrozenModel):
    """A reference to pretrained weights: an upstream name and, optionally, a local directory.

    Weights are resolved to a local directory by the ``spatialactor_resolve_weights`` hook; nothing
    is ever downloaded.
    """

    name: str = Field(description="Upstream checkpoint name, e.g. a model-hub id; used for lookup only.")
    path: Path | None = Field(None, description="Local directory holding the checkpoint, if known.")


class ComponentConfig(FrozenModel):
    """Base for every slot config. Subclasses narrow ``kind`` to one Literal."""

    slot: ClassVar[Slot]
    requires: ClassVar[frozenset[Slot]] = frozenset()
    kind: str = Field(description="Which registered component builds this slot.")


class SemanticEncoderConfig(ComponentConfig):
    """RGB -> multi-scale semantic feature maps; instruction -> text tokens."""

    slot: ClassVar[Slot] = "semantic"
    weights: WeightsRef | None = Field(None, description="None: random init.")
    image_features: bool = Field(
        True, description="Produce image features; False keeps only the text tower (entangled baseline)."
    )


class GeometryEncoderConfig(ComponentConfig):
    """Raw depth (and optionally RGB and xyz) -> multi-scale geometric feature maps."""

    slot: ClassVar[Slot] = "geometry"
    weights: WeightsRef | None = Field(None, description="None: random init.")


class DepthExpertConfig(ComponentConfig):
    """Monocular depth prior: RGB -> multi-scale features (not a depth map)."""

    slot: ClassVar[Slot] = "depth_expert"
    weights: WeightsRef | None = Field(None, description="None: random init (tests, tiny).")
    freeze: bool = Field(True, description="Keep the prior frozen while training the policy.")


class FusionConfig(ComponentConfig):
    """Fuses the raw-depth pyramid with the depth expert's pyramid into one."""

    slot: ClassVar[Slot] = "fusion"


class PositionEncodingConfig(ComponentConfig):
    """Adds position information to tokens from their 3D points or grid positions."""

    slot: ClassVar[Slot] = "posenc"


class ActionHeadConfig(ComponentConfig):
    """Tokens -> per-view heatmaps, rotation bins, gripper and collision logits, and losses."""

    slot: ClassVar[Slot] = "head"


SLOT_BASES: dict[Slot, type[ComponentConfig]] = {
    "semantic": SemanticEncoderConfig,
    "geometry": GeometryEncoderConfig,
    "depth_expert": DepthExpertConfig,
    "fusion": FusionConfig,
    "posenc": PositionEncodingConfig,
    "head": ActionHeadConfig,
}


class VirtualViewsConfig(FrozenModel):
    """RVT-2's re-rendering: the cropped point cloud of all cameras splatted into orthographic views.

    The views look at a cube around the workspace box (side = its largest extent) and are
    ``model.image_size`` pixels square. With two stages, a second network sees the cloud re-rendered
    around the first stage's point, magnified ``zoom`` times, and predicts the final action.
    """

    views: tuple[Literal["top", "front", "side"], ...] = Field(
        ("top", "front", "side"), min_length=1, description="Orthographic views, in order."
    )
    stages: Literal[1, 2] = Field(1, description="1: one network over the workspace; 2: plus a zoomed second stage.")
    zoom: float = Field(4.0, gt=1.0, description="Magnification of the second stage around the first stage's point.")
    jitter: NonNegativeFloat = Field(
        0.05,
        description="Training: the second stage is centred on the target plus uniform noise of this size per axis, "
        "metres (RVT-2: st_wpt_loc_aug 0.05, doubled, in its [-1, 1] cube of a 1 m scene: 5 cm).",
    )
    splat: int = Field(0, ge=0, le=3, description="Each point also fills this many pixels around its own (z-buffered).")
    expert_input: Literal["virtual", "cameras"] = Field(
        "virtual",
        description="What the depth expert reads: the virtual views' RGB, or the cameras' RGB with its feature maps "
        "carried into the views by the renderer (benchmarks/results/expert_views.md).",
    )


class ModelConfig(FrozenModel):
    """Model-level settings shared by every slot."""

    image_size: PositiveInt = Field(128, strict=True, description="Square input resolution of every view.")
    views: tuple[str, ...] = Field(
        CAMERA_NAMES,
        min_length=1,
        description="Camera names, in order: training selects these cameras of the dataset by name and "
        "evaluation renders them.",
    )
    width: PositiveInt = Field(512, strict=True, description="Token width D of the Spatial Transformer.")
    heads: PositiveInt = Field(8, strict=True, description="Attention heads.")
    view_layers: int = Field(4, ge=0, strict=True, description="View-level self-attention + FFN blocks.")
    scene_layers: int = Field(4, ge=0, strict=True, description="Scene-level self-attention + FFN blocks.")
    ffn_mult: PositiveInt = Field(4, strict=True, description="FFN hidden width as a multiple of width.")
    dropout: FiniteFloat = Field(0.1, ge=0.0, le=1.0, description="Dropout in attention and FFN blocks.")
    token_stride: PositiveInt = Field(8, strict=True, description="Stride (w.r.t. the image) of the token grid.")
    neck_width: PositiveInt = Field(256, strict=True, description="Channels of the FPN that merges the pyramids.")
    proprio_dim: PositiveInt = Field(PROPRIO_DIM, strict=True, description="Size P of the proprioceptive vector.")
    text_max_length: PositiveInt = Field(77, strict=True, description="Instruction tokens kept.")
    text_condition: Literal["attention", "add"] = Field(
        "attention",
        description="How the instruction reaches the visual tokens: 'attention', only through the scene-level "
        "self-attention its tokens join (the paper); 'add', also its mean token through an MLP added to every "
        "visual token before the transformer, as the proprioception is.",
    )
    workspace_bounds: tuple[tuple[FiniteFloat, FiniteFloat, FiniteFloat], tuple[FiniteFloat, FiniteFloat, FiniteFloat]] = Field(
        DEFAULT_WORKSPACE_BOUNDS,
        description="Axis-aligned (min xyz, max xyz) of the workspace in the robot-base frame (the frame of "
        "observations and targets), metres. Default: the table scenes' workspace seen from the robot base "
        "(spatialactor_core.workspace); training refuses targets outside it.",
    )
    virtual_views: VirtualViewsConfig | None = Field(
        None, description="Re-render the cameras' point cloud into orthographic views (RVT-2); None: use the cameras."
    )

    @model_validator(mode="after")
    def _check(self) -> ModelConfig:
        if len(set(self.views)) != len(self.views):
            raise ValueError(f"views={list(self.views)} names a camera twice")
        if self.width % self.heads:
            raise ValueError(f"width={self.width} is not divisible by heads={self.heads}")
        lo, hi = self.workspace_bounds
        if any(a >= b for a, b in zip(lo, hi, strict=True)):
            raise ValueError(f"workspace_bounds={self.workspace_bounds}: each min must be below its max")
        if self.image_size % self.token_stride:
            raise ValueError(f"image_size={self.image_size} is not divisible by token_stride={self.token_stride}")
        return self


class PipelineConfig(FrozenModel):
    """The six slots plus model-level settings. ``depth_expert`` may be absent (no SGM)."""

    semantic: SerializeAsAny[SemanticEncoderConfig]
    geometry: SerializeAsAny[GeometryEncoderConfig]
    depth_expert: SerializeAsAny[DepthExpertConfig] | None = None
    fusion: SerializeAsAny[FusionConfig]
    posenc: SerializeAsAny[PositionEncodingConfig]
    head: SerializeAsAny[ActionHeadConfig]
    model: ModelConfig = ModelConfig()

    @model_validator(mode="before")
    @classmethod
    @no_type_check  # pydantic's ValidationInfo is a protocol no runtime check can test
    def _parse_slots(cls, data: Any, info: ValidationInfo) -> Any:
        """Send raw slot dicts to the component registry (passed in the validation context)."""
        if not isinstance(data, dict):
            return data
        registry = (info.context or {}).get("registry")
        out = dict(data)
        for slot in SLOTS:
            raw = out.get(slot)
            if isinstance(raw, dict):
                if registry is None:
                    raise ValueError(f"{slot}: a raw dict needs a component registry in the validation context")
                out[slot] = registry.parse(slot, raw)
        return out

    @model_validator(mode="after")
    def _check_requires(self) -> PipelineConfig:
        for slot in SLOTS:
            cfg = getattr(self, slot)
            if cfg is None:
                continue
            for needed in sorted(cfg.requires):
                if getattr(self, needed) is None:
                    raise ValueError(f"{slot}: kind {cfg.kind!r} requires the {needed!r} slot, which is empty")
        return self

    def slots(self) -> dict[Slot, ComponentConfig | None]:
        """The six slot configs by name."""
        return {slot: getattr(self, slot) for slot in SLOTS}


def config_hash(cfg: BaseModel, *, exclude: set[str] | None = None) -> str:
    """A stable 12-hex-digit hash of a config's JSON form (key order and float repr fixed), without
    the top-level fields in ``exclude``."""
    return json_hash(cfg.model_dump(mode="json", exclude=exclude))


def json_hash(data: Any) -> str:
    """:func:`config_hash` of a config already in its JSON form (a dict read back from a file)."""
    blob = json.dumps(data, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(blob.encode()).hexdigest()[:12]
