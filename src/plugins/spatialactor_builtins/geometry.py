"""Geometry encoders built on timm ResNets: raw depth only (``depth_resnet``) and the RVT-2-style
entangled RGB + depth + xyz encoder (``entangled``)."""

from __future__ import annotations

from collections.abc import Mapping
from functools import partial
from pathlib import Path

import timm
import torch
from jaxtyping import Float
from timm.layers import GroupNorm, freeze_batch_norm_2d
from torch import Tensor, nn

from spatialactor_core.build import BuildContext
from spatialactor_core.errors import WeightsError
from spatialactor_core.interfaces import FeatureSpec, GeometryEncoder
from spatialactor_core.pretrained import refused_pickle, refused_pickle_error

from .config import DepthResNetConfig, EntangledEncoderConfig, ResNetGeometryFields

__all__ = ["DepthResNet", "EntangledEncoder", "build_depth_resnet", "build_entangled"]

TIMM_RESNETS = {10: "resnet10t", 14: "resnet14t", 18: "resnet18", 26: "resnet26", 34: "resnet34", 50: "resnet50",
                101: "resnet101"}  # fmt: skip
WEIGHT_FILES = ("model.safetensors", "pytorch_model.bin")


def timm_feature_resnet(
    cfg: ResNetGeometryFields, in_chans: int, weights_dir: Path | None, *, owner: str
) -> nn.Module:
    """A ``features_only`` timm ResNet as ``cfg`` describes, optionally loaded from a local directory.

    Raises:
        ValueError: ``norm='group'`` with a width that ``groups`` does not divide.
        WeightsError: ``weights_dir`` holds no timm checkpoint, or a pickled one that holds more
            than tensors (refused unexecuted; safetensors is the way out).
    """
    depth, channels, stem_width = cfg.backbone()
    kwargs: dict[str, object] = {}
    if channels is not None:
        kwargs["channels"] = channels
    if stem_width is not None:
        kwargs["stem_width"] = stem_width
    if cfg.norm == "group":
        kwargs["norm_layer"] = partial(GroupNorm, num_groups=cfg.groups)
    if weights_dir is not None:
        file = next((weights_dir / f for f in WEIGHT_FILES if (weights_dir / f).is_file()), None)
        if file is None:
            raise WeightsError(f"{owner}: {weights_dir} holds none of {', '.join(WEIGHT_FILES)}")
        kwargs["pretrained_cfg_overlay"] = {"file": str(file)}
    try:
        model = timm.create_model(
            TIMM_RESNETS[depth],
            pretrained=weights_dir is not None,
            in_chans=in_chans,
            features_only=True,
            out_indices=cfg.out_indices,
            **kwargs,
        )
    except (ValueError, AssertionError) as exc:  # GroupNorm raises when groups do not divide channels
        raise ValueError(f"{owner}: cannot build resnet depth={depth} with norm={cfg.norm!r}: {exc}") from exc
    except Exception as exc:  # timm re-raises torch.load's refusal of an unsafe pickle as a RuntimeError
        refused = refused_pickle(exc)
        if refused is None:
            raise
        raise refused_pickle_error(owner, file if weights_dir is not None else "its weights", refused) from None
    if cfg.norm == "frozen_batch":
        model = freeze_batch_norm_2d(model)
    return model


def _specs_of(backbone: nn.Module) -> dict[str, FeatureSpec]:
    info = backbone.feature_info
    return {f"s{r}": FeatureSpec(channels=c, stride=r) for c, r in zip(info.channels(), info.reduction(), strict=True)}


class DepthResNet(GeometryEncoder):
    """A timm ResNet on raw depth (metres divided by ``max_depth``; invalid pixels stay 0).

    Args:
        backbone: a ``features_only`` timm model with one input channel.
        max_depth: depth in metres mapped to 1.0.
    """

    def __init__(self, backbone: nn.Module, max_depth: float) -> None:
        super().__init__()
        self.backbone, self.max_depth = backbone, max_depth
        self._specs = _specs_of(backbone)

    @property
    def feature_specs(self) -> Mapping[str, FeatureSpec]:
        return self._specs

    def forward(
        self,
        depth: Float[Tensor, "N 1 H W"],
        xyz: Float[Tensor, "N 3 H W"],
        rgb: Float[Tensor, "N 3 H W"],
    ) -> dict[str, Float[Tensor, "N C h w"]]:
        maps = self.backbone(depth / self.max_depth)
        return dict(zip(self._specs, maps, strict=True))


class EntangledEncoder(GeometryEncoder):
    """One shared timm ResNet over RGB, depth and xyz concatenated (7 channels), as in RVT-2.

    Args:
        backbone: a ``features_only`` timm model with seven input channels.
        max_depth: depth in metres mapped to 1.0.
        bounds: workspace ``(min xyz, max xyz)``; points are mapped to ``[-1, 1]`` inside it.
    """

    def __init__(
        self,
        backbone: nn.Module,
        max_depth: float,
        bounds: tuple[tuple[float, float, float], tuple[float, float, float]],
    ) -> None:
        super().__init__()
        self.backbone, self.max_depth = backbone, max_depth
        self.register_buffer("lo", torch.tensor(bounds[0]).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("hi", torch.tensor(bounds[1]).view(1, 3, 1, 1), persistent=False)
        self._specs = _specs_of(backbone)

    @property
    def feature_specs(self) -> Mapping[str, FeatureSpec]:
        return self._specs

    def normalised_points(self, xyz: Float[Tensor, "N 3 H W"], depth: Float[Tensor, "N 1 H W"]) -> Float[Tensor, "N 3 H W"]:
        """Points mapped to ``[-1, 1]`` inside the workspace box (beyond it outside); 0 where depth is invalid."""
        valid = (depth > 0).to(xyz.dtype)  # (N, 1, H, W)
        return (2 * (xyz - self.lo) / (self.hi - self.lo) - 1) * valid

    def forward(
        self,
        depth: Float[Tensor, "N 1 H W"],
        xyz: Float[Tensor, "N 3 H W"],
        rgb: Float[Tensor, "N 3 H W"],
    ) -> dict[str, Float[Tensor, "N C h w"]]:
        x = torch.cat([2 * rgb - 1, depth / self.max_depth, self.normalised_points(xyz, depth)], dim=1)  # (N, 7, H, W)
        return dict(zip(self._specs, self.backbone(x), strict=True))


def build_depth_resnet(cfg: DepthResNetConfig, ctx: BuildContext) -> DepthResNet:
    """Build ``geometry.depth_resnet``."""
    owner = "geometry.depth_resnet"
    backbone = timm_feature_resnet(cfg, 1, ctx.weights_path(cfg.weights, owner=owner), owner=owner)
    return DepthResNet(backbone, cfg.max_depth)


def build_entangled(cfg: EntangledEncoderConfig, ctx: BuildContext) -> EntangledEncoder:
    """Build ``geometry.entangled``; the xyz normalisation comes from ``ctx.model.workspace_bounds``."""
    owner = "geometry.entangled"
    backbone = timm_feature_resnet(cfg, 7, ctx.weights_path(cfg.weights, owner=owner), owner=owner)
    return EntangledEncoder(backbone, cfg.max_depth, ctx.model.workspace_bounds)
