"""Depth experts: the ViT encoders of Depth Anything (v1/v2, DINOv2) and ZoeDepth (BEiT), tapped per block.

Models are transformers' ``DepthAnythingForDepthEstimation`` / ``ZoeDepthForDepthEstimation``; only
their ``backbone`` is kept. Random init builds the backbone alone from the variant's config; weights
load from a local directory with ``local_files_only=True``. Nothing is downloaded.
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, ClassVar

import torch
import torch.nn.functional as F
from einops import rearrange
from jaxtyping import Float
from spatialactor_core.errors import WeightsError
from spatialactor_core.pretrained import from_pretrained_strict
from spatialactor_core.interfaces.depth import DepthExpert
from spatialactor_core.interfaces.specs import FeatureSpec
from torch import Tensor, nn
from transformers import (
    BeitConfig,
    DepthAnythingConfig,
    DepthAnythingForDepthEstimation,
    Dinov2Config,
    PreTrainedModel,
    ZoeDepthForDepthEstimation,
)
from transformers import ZoeDepthConfig as HFZoeDepthConfig

from .config import DA_VARIANTS, ZOE_VARIANTS, BackboneSize

__all__ = [
    "IMAGENET_MEAN",
    "IMAGENET_STD",
    "DepthAnythingV1Expert",
    "DepthAnythingV2Expert",
    "ViTTapExpert",
    "ZoeDepthExpert",
    "depth_anything_config",
    "load_expert_checkpoint",
    "zoedepth_config",
]

IMAGENET_MEAN = (0.485, 0.456, 0.406)  # Depth Anything's preprocessing
IMAGENET_STD = (0.229, 0.224, 0.225)
BEIT_MEAN = (0.5, 0.5, 0.5)  # ZoeDepth's preprocessing
BEIT_STD = (0.5, 0.5, 0.5)

CHECKPOINT_CLASSES: dict[str, type[PreTrainedModel]] = {
    "depth_anything": DepthAnythingForDepthEstimation,
    "zoedepth": ZoeDepthForDepthEstimation,
}

# Depth Anything's DPT neck per size: (neck_hidden_sizes, fusion_hidden_size); the blocks its head reads.
_DA_NECK = {
    "tiny": ((8, 16, 32, 32), 16),
    "vits": ((48, 96, 192, 384), 64),
    "vitb": ((96, 192, 384, 768), 128),
    "vitl": ((256, 512, 1024, 1024), 256),
}
_DA_HEAD_TAPS = {  # stage indices (1-based) of the upstream configs
    "v1": {"tiny": (2, 3, 4, 5), "vits": (9, 10, 11, 12), "vitb": (9, 10, 11, 12), "vitl": (21, 22, 23, 24)},
    "v2": {"tiny": (2, 3, 4, 5), "vits": (3, 6, 9, 12), "vitb": (3, 6, 9, 12), "vitl": (5, 12, 18, 24)},
}


def depth_anything_config(version: str, variant: str) -> DepthAnythingConfig:
    """The upstream config of Depth Anything ``version`` ("v1" or "v2") at ``variant`` (full model, head included)."""
    size = DA_VARIANTS[variant]
    neck, fusion = _DA_NECK[variant]
    backbone = Dinov2Config(
        hidden_size=size.hidden, num_hidden_layers=size.blocks, num_attention_heads=size.heads,
        patch_size=size.patch, image_size=518 if variant != "tiny" else 28, mlp_ratio=4,
        layerscale_value=1.0, apply_layernorm=True, reshape_hidden_states=False,
        out_indices=list(_DA_HEAD_TAPS[version][variant]),
    )  # fmt: skip
    return DepthAnythingConfig(
        backbone_config=backbone, reassemble_hidden_size=size.hidden, patch_size=size.patch,
        neck_hidden_sizes=list(neck), fusion_hidden_size=fusion, head_hidden_size=32 if variant != "tiny" else 8,
        depth_estimation_type="relative",
    )  # fmt: skip


def zoedepth_config(variant: str) -> HFZoeDepthConfig:
    """The upstream config of ZoeDepth at ``variant`` (nk: NYU + KITTI bins; full model, heads included)."""
    size = ZOE_VARIANTS[variant]
    taps = [6, 12, 18, 24] if variant == "nk" else [2, 3, 4, 5]
    backbone = BeitConfig(
        hidden_size=size.hidden, num_hidden_layers=size.blocks, num_attention_heads=size.heads,
        intermediate_size=4 * size.hidden, patch_size=size.patch, image_size=384 if variant == "nk" else 64,
        use_relative_position_bias=True, use_absolute_position_embeddings=False, use_mask_token=False,
        reshape_hidden_states=False, out_indices=taps,
    )  # fmt: skip
    if variant == "nk":
        bins = [
            {"name": "nyu", "n_bins": 64, "min_depth": 1e-3, "max_depth": 10.0},
            {"name": "kitti", "n_bins": 64, "min_depth": 1e-3, "max_depth": 80.0},
        ]
        return HFZoeDepthConfig(backbone_config=backbone, bin_configurations=bins)
    return HFZoeDepthConfig(
        backbone_config=backbone, neck_hidden_sizes=[8, 16, 32, 32], fusion_hidden_size=16,
        bottleneck_features=16, bin_embedding_dim=16, num_relative_features=8, num_attractors=[4, 4, 4, 1],
        bin_configurations=[{"n_bins": 8, "min_depth": 1e-3, "max_depth": 10.0}],
    )  # fmt: skip


def load_expert_checkpoint(
    path: str | Path, *, model_type: str | None = None, owner: str = "depth expert"
) -> PreTrainedModel:
    """Load a full depth model saved with ``save_pretrained`` (for the policy or for depth pretraining).

    Args:
        path: a local directory holding ``config.json`` and the weights.
        model_type: the expected ``config.model_type`` ("depth_anything" or "zoedepth"); None accepts either.
        owner: who asks, for error messages.

    Returns:
        The ``DepthAnythingForDepthEstimation`` or ``ZoeDepthForDepthEstimation``, in eval mode.

    Raises:
        WeightsError: the directory is missing, of another architecture, or has missing / mis-shaped weights.
    """
    path = Path(path)
    want = model_type or " or ".join(repr(t) for t in CHECKPOINT_CLASSES)
    config_file = path / "config.json"
    if not path.is_dir():
        raise WeightsError(f"{owner}: weights directory {path} does not exist (expected a {want} checkpoint)")
    if not config_file.is_file():
        raise WeightsError(f"{owner}: {path} has no config.json (expected a {want} checkpoint)")
    try:
        found = json.loads(config_file.read_text()).get("model_type")
    except (OSError, ValueError) as exc:
        raise WeightsError(f"{owner}: cannot read {config_file}: {exc}") from None
    if found not in CHECKPOINT_CLASSES or (model_type is not None and found != model_type):
        raise WeightsError(f"{owner}: {path} holds a {found!r} checkpoint, expected {want}")
    return from_pretrained_strict(CHECKPOINT_CLASSES[found], path, owner=owner, expected=f"its {found!r} config")


def _backbone_fields(size: BackboneSize) -> dict[str, int]:
    return {"hidden_size": size.hidden, "num_hidden_layers": size.blocks, "num_attention_heads": size.heads,
            "patch_size": size.patch}  # fmt: skip


def _check_backbone(
    config: Any,
    size: BackboneSize,
    *,
    path: Path,
    owner: str,
    expected: str,
    sizes: Mapping[str, BackboneSize] | None = None,
) -> None:
    want = _backbone_fields(size)
    diff = {k: (getattr(config, k, None), v) for k, v in want.items() if getattr(config, k, None) != v}
    if diff:
        shown = ", ".join(f"{k}={got} (expected {v})" for k, (got, v) in diff.items())
        match = [n for n, s in (sizes or {}).items()
                 if all(getattr(config, k, None) == v for k, v in _backbone_fields(s).items())]  # fmt: skip
        hint = f"; the checkpoint is variant {match[0]!r}: set variant: {match[0]}" if match else ""
        raise WeightsError(f"{owner}: {path} holds another backbone than {expected}: {shown}{hint}")


def _blocks(backbone: nn.Module) -> tuple[nn.Module, str]:
    """(owner module, attribute) of the backbone's block list (DINOv2: encoder.layer; BEiT: beit.layers)."""
    if hasattr(backbone, "encoder") and hasattr(backbone.encoder, "layer"):
        return backbone.encoder, "layer"
    if hasattr(backbone, "beit"):
        return backbone.beit, "layers"
    raise TypeError(f"unsupported backbone {type(backbone).__name__}")


class ViTTapExpert(DepthExpert):
    """A ViT backbone whose tapped blocks are returned as maps ``layer{i}``, ``(N, hidden, h, w)``.

    Images are resized to a multiple of the patch and normalised as the upstream model expects.
    Tokens after each tapped block are taken from the residual stream, passed through the backbone's
    final norm when the upstream backbone applies it to its outputs (DINOv2 in Depth Anything), and
    the prefix tokens (CLS, registers) are dropped. Blocks after the deepest tap are removed.

    The declared stride is ``round(image_size / grid)``, the grid being the token grid of an
    ``image_size`` input (126 -> 9 for patch 14, so stride 14 for 128-pixel images).
    """

    def __init__(
        self,
        backbone: nn.Module,
        *,
        layer_ids: Sequence[int],
        image_size: int,
        input_size: int | None,
        freeze: bool,
    ) -> None:
        super().__init__()
        cfg = backbone.config
        self.patch, width = int(cfg.patch_size), int(cfg.hidden_size)
        self.layer_ids, self.input_size, self._frozen = tuple(layer_ids), input_size, freeze
        owner, attr = _blocks(backbone)
        setattr(owner, attr, getattr(owner, attr)[: max(self.layer_ids) + 1])
        emb = backbone.beit.embeddings if hasattr(backbone, "beit") else backbone.embeddings
        if getattr(emb, "mask_token", None) is not None:
            emb.mask_token = None  # only used for masked-image pretraining; never reaches an output
        self.backbone = backbone
        # The backbone's own final norm, called through the backbone (no second module name, so
        # state dicts have no aliased tensors).
        self._apply_norm = bool(getattr(cfg, "apply_layernorm", False))
        if hasattr(backbone, "beit"):
            backbone.beit.layernorm = nn.Identity()  # BEiT's backbone outputs are un-normed
        self.register_buffer("pixel_mean", torch.tensor(self.mean).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("pixel_std", torch.tensor(self.std).view(1, 3, 1, 1), persistent=False)
        grid = self._resized(image_size) // self.patch
        self._specs = {f"layer{i}": FeatureSpec(width, max(1, round(image_size / grid))) for i in self.layer_ids}
        if freeze:
            self.requires_grad_(False)
            self.eval()

    @property
    def feature_specs(self) -> Mapping[str, FeatureSpec]:
        """One map per tapped block, ``layer{i}``, shallow to deep."""
        return dict(self._specs)

    @property
    def frozen(self) -> bool:
        """True when the parameters take no gradient and forward runs without autograd."""
        return self._frozen

    def train(self, mode: bool = True) -> ViTTapExpert:
        """Set the mode; a frozen expert stays in eval mode whatever the policy asks."""
        return super().train(mode and not self._frozen)

    model_type: ClassVar[str]
    sizes: ClassVar[Mapping[str, BackboneSize]]
    mean: ClassVar[tuple[float, float, float]]
    std: ClassVar[tuple[float, float, float]]

    @classmethod
    def upstream_config(cls, variant: str) -> Any:
        """The transformers config of the full upstream model at ``variant``."""
        raise NotImplementedError

    @classmethod
    def create(
        cls,
        variant: str,
        *,
        layer_ids: Sequence[int],
        image_size: int,
        input_size: int | None = None,
        weights: Path | None = None,
        freeze: bool = True,
        owner: str = "depth expert",
    ) -> ViTTapExpert:
        """Random init (the backbone alone, from the variant's config) or the backbone of a checkpoint.

        Raises:
            WeightsError: ``weights`` is missing, of another architecture or of another variant.
        """
        size = cls.sizes[variant]
        if weights is None:
            from transformers import AutoBackbone

            backbone = AutoBackbone.from_config(cls.upstream_config(variant).backbone_config).eval()
        else:
            model = load_expert_checkpoint(weights, model_type=cls.model_type, owner=owner)
            _check_backbone(model.backbone.config, size, path=Path(weights), owner=owner,
                            expected=f"{cls.__name__} {variant!r}", sizes=cls.sizes)  # fmt: skip
            backbone = model.backbone
        return cls(backbone, layer_ids=layer_ids, image_size=image_size, input_size=input_size, freeze=freeze)

    def _resized(self, side: int) -> int:
        return self.input_size or max(self.patch, round(side / self.patch) * self.patch)

    def forward(self, rgb: Float[Tensor, "N 3 H W"]) -> dict[str, Float[Tensor, "N C h w"]]:
        """Per-block features of images in ``[0, 1]``."""
        with torch.set_grad_enabled(torch.is_grad_enabled() and not self._frozen):
            return self._features(rgb)

    def _features(self, rgb: Tensor) -> dict[str, Tensor]:
        size = (self._resized(rgb.shape[-2]), self._resized(rgb.shape[-1]))
        if size != tuple(rgb.shape[-2:]):
            rgb = F.interpolate(rgb, size=size, mode="bilinear", align_corners=False)  # (N, 3, H', W')
        x = (rgb - self.pixel_mean) / self.pixel_std
        h, w = size[0] // self.patch, size[1] // self.patch
        hidden = self.backbone(pixel_values=x, output_hidden_states=True).hidden_states  # [embeddings, block 0, ...]
        out = {}
        for i in self.layer_ids:
            tokens = hidden[i + 1]  # (N, prefix + h*w, C)
            if self._apply_norm:
                tokens = self.backbone.layernorm(tokens)
            tokens = tokens[:, tokens.shape[1] - h * w :]  # (N, h*w, C)
            out[f"layer{i}"] = rearrange(tokens, "n (h w) c -> n c h w", h=h, w=w)  # (N, C, h, w)
        return out


class DepthAnythingV2Expert(ViTTapExpert):
    """Depth Anything V2's DINOv2 encoder as a depth expert."""

    model_type: ClassVar[str] = "depth_anything"
    sizes: ClassVar[Mapping[str, BackboneSize]] = DA_VARIANTS
    mean, std = IMAGENET_MEAN, IMAGENET_STD

    @classmethod
    def upstream_config(cls, variant: str) -> Any:
        return depth_anything_config("v2", variant)


class DepthAnythingV1Expert(DepthAnythingV2Expert):
    """Depth Anything (v1)'s DINOv2 encoder as a depth expert (same encoders as v2)."""

    @classmethod
    def upstream_config(cls, variant: str) -> Any:
        return depth_anything_config("v1", variant)


class ZoeDepthExpert(ViTTapExpert):
    """ZoeDepth's BEiT encoder as a depth expert."""

    model_type: ClassVar[str] = "zoedepth"
    sizes: ClassVar[Mapping[str, BackboneSize]] = ZOE_VARIANTS
    mean, std = BEIT_MEAN, BEIT_STD

    @classmethod
    def upstream_config(cls, variant: str) -> Any:
        return zoedepth_config(variant)


PRETRAINABLE: dict[str, type[ViTTapExpert]] = {"depth_anything_v2": DepthAnythingV2Expert, "zoedepth": ZoeDepthExpert}
"""The expert kinds ``pretrain-expert`` trains (``TrainConfig.kind``), by kind: their upstream
config, checkpoint ``model_type`` and input normalisation."""
