"""The neck: merges the semantic pyramid with the fused geometry pyramid into one token map.

Per geometry scale, the semantic map of the nearest stride (the deepest among equal strides) is
resized (bilinear) to that scale and concatenated; a :class:`torchvision.ops.FeaturePyramidNetwork`
maps the scales to ``neck_width``; only the level at ``token_stride`` is kept (the reference keeps
the stride-8 output), resized to the token grid when no level has that stride, and a 1x1 conv maps
it to the transformer width.

A top-down FPN's output at one level depends only on that level and the coarser ones, so finer
levels are not fed to the FPN, and the 3x3 output convs of the discarded levels are replaced by
identities: the kept output is exactly that of the full FPN, and every neck parameter gets a
gradient. Upstream, the fusion and geometry features of those finer scales are then unused
(``FeatureNeck.unused`` names them), as they are in the reference.
"""

from __future__ import annotations

import math
from collections import OrderedDict
from collections.abc import Mapping

import torch
import torch.nn.functional as F
from jaxtyping import Float
from torch import Tensor, nn
from torchvision.ops import FeaturePyramidNetwork

from .interfaces.specs import FeatureSpec

__all__ = ["FeatureNeck"]


class FeatureNeck(nn.Module):
    """Semantic + geometry pyramids -> one ``(N, width, h, w)`` token map.

    Args:
        semantic: specs of the semantic encoder's image features (may be empty: text-only encoder).
        geometry: specs of the fused geometry pyramid.
        neck_width: FPN channels.
        width: output channels (the transformer width).
        token_stride: stride of the token grid w.r.t. the image.
        image_size: square input resolution, fixing the token grid ``image_size // token_stride``.

    Raises:
        ValueError: the geometry pyramid is empty.
    """

    def __init__(
        self,
        semantic: Mapping[str, FeatureSpec],
        geometry: Mapping[str, FeatureSpec],
        *,
        neck_width: int,
        width: int,
        token_stride: int,
        image_size: int,
    ) -> None:
        super().__init__()
        if not geometry:
            raise ValueError("FeatureNeck: the fused geometry pyramid declares no features")
        self.grid = image_size // token_stride
        # The kept level: the geometry scale whose stride is nearest to token_stride (log scale).
        ordered = sorted(geometry.items(), key=lambda kv: kv[1].stride)
        kept = min(ordered, key=lambda kv: (abs(math.log(kv[1].stride / token_stride)), kv[1].stride))
        self.levels: list[str] = [name for name, spec in ordered if spec.stride >= kept[1].stride]
        self.kept = kept[0]
        # Finer scales cannot reach the kept output of a top-down FPN (the reference computes and drops them).
        self.unused: list[str] = [name for name, _ in ordered if name not in self.levels]
        # For each used level, the semantic feature of the nearest stride (None: no semantics).
        self.semantic_of: dict[str, str | None] = {
            name: _nearest(semantic, geometry[name].stride) for name in self.levels
        }
        in_channels = [
            geometry[name].channels + (semantic[s].channels if (s := self.semantic_of[name]) else 0)
            for name in self.levels
        ]
        self.fpn = FeaturePyramidNetwork(in_channels, neck_width)
        for i, name in enumerate(self.levels):
            if name != self.kept:
                self.fpn.layer_blocks[i] = nn.Identity()
        self.out = nn.Conv2d(neck_width, width, kernel_size=1)

    def forward(
        self,
        semantic: Mapping[str, Float[Tensor, "N Cs hs ws"]],
        geometry: Mapping[str, Float[Tensor, "N Cg h w"]],
    ) -> Float[Tensor, "N D gh gw"]:
        """Merge the pyramids; returns the token map on the ``image_size // token_stride`` grid."""
        merged: OrderedDict[str, Tensor] = OrderedDict()
        for name in self.levels:
            geo = geometry[name]
            sem_name = self.semantic_of[name]
            if sem_name is None:
                merged[name] = geo
                continue
            sem = F.interpolate(semantic[sem_name], size=geo.shape[-2:], mode="bilinear", align_corners=False)
            merged[name] = torch.cat([geo, sem], dim=1)  # (N, Cg + Cs, h, w)
        level = self.fpn(merged)[self.kept]  # (N, neck_width, h, w)
        if level.shape[-2:] != (self.grid, self.grid):
            level = F.interpolate(level, size=(self.grid, self.grid), mode="bilinear", align_corners=False)
        return self.out(level)  # (N, D, gh, gw)


def _nearest(specs: Mapping[str, FeatureSpec], stride: int) -> str | None:
    """Name of the spec whose stride is nearest to ``stride`` (log scale; ties to the finer stride,
    then to the last declared, i.e. the deepest of several same-stride ViT taps)."""
    if not specs:
        return None
    names = list(specs)
    best = min(
        range(len(names)),
        key=lambda i: (abs(math.log(specs[names[i]].stride / stride)), specs[names[i]].stride, -i),
    )
    return names[best]
