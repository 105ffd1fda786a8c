"""Geometry encoder slot: raw depth (and, for entangled encoders, RGB and xyz) -> feature maps."""

from __future__ import annotations

import abc
from collections.abc import Mapping

from jaxtyping import Float
from torch import Tensor, nn

from .specs import FeatureSpec

__all__ = ["GeometryEncoder"]


class GeometryEncoder(nn.Module, abc.ABC):
    """Encodes the (possibly noisy) sensor geometry of one view."""

    @property
    @abc.abstractmethod
    def feature_specs(self) -> Mapping[str, FeatureSpec]:
        """Output features by name."""

    @abc.abstractmethod
    def forward(
        self,
        depth: Float[Tensor, "N 1 H W"],
        xyz: Float[Tensor, "N 3 H W"],
        rgb: Float[Tensor, "N 3 H W"],
    ) -> dict[str, Float[Tensor, "N C h w"]]:
        """Features from depth in metres (0 = invalid), world points and RGB in ``[0, 1]``.

        Decoupled encoders read ``depth`` only; the entangled baseline reads all three.
        """
