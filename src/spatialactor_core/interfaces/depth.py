"""Depth-expert slot: a monocular depth prior that maps RGB to multi-scale geometric features."""

from __future__ import annotations

import abc
from collections.abc import Mapping

from jaxtyping import Float
from torch import Tensor, nn

from .specs import FeatureSpec

__all__ = ["DepthExpert"]


class DepthExpert(nn.Module, abc.ABC):
    """Monocular depth prior. Returns multi-scale features, not depth maps."""

    @property
    @abc.abstractmethod
    def feature_specs(self) -> Mapping[str, FeatureSpec]:
        """Output features by name. Fusion is built from these, never from a dry forward."""

    @property
    @abc.abstractmethod
    def frozen(self) -> bool:
        """True when the expert's parameters take no gradient and it runs without autograd."""

    @abc.abstractmethod
    def forward(self, rgb: Float[Tensor, "N 3 H W"]) -> dict[str, Float[Tensor, "N C h w"]]:
        """Features of images in ``[0, 1]``."""
