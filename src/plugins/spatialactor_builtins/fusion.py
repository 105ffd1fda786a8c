"""Fusion of the raw-depth pyramid with the depth expert's: the SGM gate, concatenation, raw only."""

from __future__ import annotations

from collections.abc import Callable, Mapping

import torch
import torch.nn.functional as F
from jaxtyping import Float
from torch import Tensor, nn

from spatialactor_core.build import BuildContext
from spatialactor_core.interfaces import FeatureSpec, FusionGate

from .config import ConcatFusionConfig, RawOnlyFusionConfig, SGMGateConfig

__all__ = [
    "ConcatFusion",
    "ExpertProjection",
    "RawOnlyFusion",
    "SGMGate",
    "build_concat",
    "build_raw_only",
    "build_sgm_gate",
]


def pair_levels(
    geometry: Mapping[str, FeatureSpec], expert: Mapping[str, FeatureSpec], *, owner: str
) -> dict[str, str]:
    """Pair geometry scales with expert levels in declaration order: ``{geometry name: expert name}``.

    Raises:
        ValueError: the two pyramids have different numbers of levels (both specs are named).
    """
    if len(geometry) != len(expert):
        raise ValueError(
            f"{owner}: the depth expert declares {len(expert)} levels {dict(expert)}, but the geometry encoder "
            f"declares {len(geometry)} scales {dict(geometry)}; they are paired in order, so the counts must match"
        )
    return dict(zip(geometry, expert, strict=True))


class ExpertProjection(nn.Module):
    """Per scale: 1x1 conv of the paired expert level to the geometry channels, bilinear resize."""

    def __init__(self, geometry: Mapping[str, FeatureSpec], expert: Mapping[str, FeatureSpec], *, owner: str) -> None:
        super().__init__()
        self.pairs = pair_levels(geometry, expert, owner=owner)
        self.proj = nn.ModuleDict(
            {g: nn.Conv2d(expert[e].channels, geometry[g].channels, kernel_size=1) for g, e in self.pairs.items()}
        )

    def forward(
        self, name: str, expert: Mapping[str, Float[Tensor, "N Ce he we"]], size: tuple[int, int]
    ) -> Float[Tensor, "N C h w"]:
        """The projected expert features for geometry scale ``name``, resized to ``size``."""
        x = self.proj[name](expert[self.pairs[name]])  # (N, C, he, we)
        if x.shape[-2:] != size:
            x = F.interpolate(x, size=size, mode="bilinear", align_corners=False)  # (N, C, h, w)
        return x


def _need_expert(expert: Mapping[str, Tensor] | None, owner: str) -> Mapping[str, Tensor]:
    if expert is None:
        raise ValueError(f"{owner}: needs depth-expert features, got None (the pipeline has no depth expert)")
    return expert


class SGMGate(FusionGate):
    """``G = sigmoid(MLP([F_expert, F_raw]))``, ``F = G * F_raw + (1 - G) * F_expert`` per scale.

    Args:
        geometry: specs of the raw-depth pyramid (also the output specs).
        expert: specs of the depth expert's levels, paired with ``geometry`` in order.
        per_channel: one gate value per channel and pixel; False: one per pixel (the reference).
        mid_channels: hidden channels of the gate MLP.
        norm: a factory taking the channel count (``nn.BatchNorm2d`` or a GroupNorm partial).
    """

    def __init__(
        self,
        geometry: Mapping[str, FeatureSpec],
        expert: Mapping[str, FeatureSpec],
        *,
        per_channel: bool,
        mid_channels: int,
        norm: Callable[[int], nn.Module],
    ) -> None:
        super().__init__()
        self._specs = dict(geometry)
        self.project = ExpertProjection(geometry, expert, owner="fusion.sgm_gate")
        self.mlp = nn.ModuleDict(
            {
                name: nn.Sequential(
                    nn.Conv2d(2 * spec.channels, mid_channels, kernel_size=1),
                    norm(mid_channels),
                    nn.ReLU(inplace=True),
                    nn.Conv2d(mid_channels, spec.channels if per_channel else 1, kernel_size=1),
                )
                for name, spec in geometry.items()
            }
        )

    @property
    def feature_specs(self) -> Mapping[str, FeatureSpec]:
        return self._specs

    def gates(
        self, geometry: Mapping[str, Float[Tensor, "N C h w"]], expert: Mapping[str, Float[Tensor, "N Ce he we"]]
    ) -> dict[str, tuple[Float[Tensor, "N G h w"], Float[Tensor, "N C h w"]]]:
        """Per scale, the gate ``G`` (``G`` = 1 or C channels) and the projected expert features."""
        out = {}
        for name, raw in geometry.items():
            guide = self.project(name, expert, raw.shape[-2:])  # (N, C, h, w)
            gate = torch.sigmoid(self.mlp[name](torch.cat([guide, raw], dim=1)))  # (N, G, h, w)
            out[name] = (gate, guide)
        return out

    def forward(
        self,
        geometry: Mapping[str, Float[Tensor, "N C h w"]],
        expert: Mapping[str, Float[Tensor, "N Ce he we"]] | None,
    ) -> dict[str, Float[Tensor, "N C h w"]]:
        gated = self.gates(geometry, _need_expert(expert, "fusion.sgm_gate"))
        return {name: g * geometry[name] + (1 - g) * guide for name, (g, guide) in gated.items()}


class ConcatFusion(FusionGate):
    """Per scale: ``conv1x1([F_expert, F_raw])`` back to the geometry channels."""

    def __init__(self, geometry: Mapping[str, FeatureSpec], expert: Mapping[str, FeatureSpec]) -> None:
        super().__init__()
        self._specs = dict(geometry)
        self.project = ExpertProjection(geometry, expert, owner="fusion.concat")
        self.mix = nn.ModuleDict(
            {name: nn.Conv2d(2 * spec.channels, spec.channels, kernel_size=1) for name, spec in geometry.items()}
        )

    @property
    def feature_specs(self) -> Mapping[str, FeatureSpec]:
        return self._specs

    def forward(
        self,
        geometry: Mapping[str, Float[Tensor, "N C h w"]],
        expert: Mapping[str, Float[Tensor, "N Ce he we"]] | None,
    ) -> dict[str, Float[Tensor, "N C h w"]]:
        expert = _need_expert(expert, "fusion.concat")
        out = {}
        for name, raw in geometry.items():
            guide = self.project(name, expert, raw.shape[-2:])  # (N, C, h, w)
            out[name] = self.mix[name](torch.cat([guide, raw], dim=1))  # (N, C, h, w)
        return out


class RawOnlyFusion(FusionGate):
    """Identity on the raw-depth pyramid; any expert features are ignored."""

    def __init__(self, geometry: Mapping[str, FeatureSpec]) -> None:
        super().__init__()
        self._specs = dict(geometry)

    @property
    def feature_specs(self) -> Mapping[str, FeatureSpec]:
        return self._specs

    def forward(
        self,
        geometry: Mapping[str, Float[Tensor, "N C h w"]],
        expert: Mapping[str, Float[Tensor, "N Ce he we"]] | None,
    ) -> dict[str, Float[Tensor, "N C h w"]]:
        return dict(geometry)


def _specs(ctx: BuildContext, slot: str, owner: str) -> Mapping[str, FeatureSpec]:
    if slot not in ctx.specs:
        raise ValueError(f"{owner}: no feature specs of slot {slot!r} in the build context (is the slot empty?)")
    return ctx.specs[slot]


def build_sgm_gate(cfg: SGMGateConfig, ctx: BuildContext) -> SGMGate:
    """Build ``fusion.sgm_gate`` from the geometry and depth-expert specs."""
    owner = "fusion.sgm_gate"
    norm = nn.BatchNorm2d if cfg.norm == "batch" else (lambda c: nn.GroupNorm(cfg.groups, c))
    if cfg.norm == "group" and cfg.mid_channels % cfg.groups:
        raise ValueError(f"{owner}: mid_channels={cfg.mid_channels} is not divisible by groups={cfg.groups}")
    return SGMGate(
        _specs(ctx, "geometry", owner),
        _specs(ctx, "depth_expert", owner),
        per_channel=cfg.gate == "channel",
        mid_channels=cfg.mid_channels,
        norm=norm,
    )


def build_concat(cfg: ConcatFusionConfig, ctx: BuildContext) -> ConcatFusion:
    """Build ``fusion.concat`` from the geometry and depth-expert specs."""
    return ConcatFusion(_specs(ctx, "geometry", "fusion.concat"), _specs(ctx, "depth_expert", "fusion.concat"))


def build_raw_only(cfg: RawOnlyFusionConfig, ctx: BuildContext) -> RawOnlyFusion:
    """Build ``fusion.raw_only`` from the geometry specs."""
    return RawOnlyFusion(_specs(ctx, "geometry", "fusion.raw_only"))
