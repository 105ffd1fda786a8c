"""Fusion slot: combines the raw-depth pyramid with the depth expert's pyramid (the SGM)."""

from __future__ import annotations

import abc
from collections.abc import Mapping

from jaxtyping import Float
from torch import Tensor, nn

from .specs import FeatureSpec

__all__ = ["FusionGate"]


class FusionGate(nn.Module, abc.ABC):
    """Fuses geometric feature pyramids; built from the geometry and expert feature specs."""

    @property
    @abc.abstractmethod
    def feature_specs(self) -> Mapping[str, FeatureSpec]:
        """Fused output features by name (normally the geometry encoder's names and strides)."""

    @abc.abstractmethod
    def forward(
        self,
        geometry: Mapping[str, Float[Tensor, "N C h w"]],
        expert: Mapping[str, Float[Tensor, "N C2 h2 w2"]] | None,
    ) -> dict[str, Float[Tensor, "N C3 h w"]]:
        """Fused features; ``expert`` is None when the pipeline has no depth expert."""
