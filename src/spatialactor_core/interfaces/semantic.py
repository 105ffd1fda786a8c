"""Semantic encoder slot: RGB -> multi-scale feature maps; instruction -> text tokens."""

from __future__ import annotations

import abc
from collections.abc import Mapping

import torch
from jaxtyping import Bool, Float
from torch import Tensor, nn

from .specs import FeatureSpec

__all__ = ["SemanticEncoder"]


class SemanticEncoder(nn.Module, abc.ABC):
    """A vision-language encoder (CLIP in the paper; DINO as the backbone ablation)."""

    @property
    @abc.abstractmethod
    def feature_specs(self) -> Mapping[str, FeatureSpec]:
        """Image features by name; empty when the encoder runs text-only."""

    @property
    @abc.abstractmethod
    def text_dim(self) -> int:
        """Width of the text tokens."""

    @abc.abstractmethod
    def forward(self, rgb: Float[Tensor, "N 3 H W"]) -> dict[str, Float[Tensor, "N C h w"]]:
        """Multi-scale semantic features of images in ``[0, 1]``."""

    @abc.abstractmethod
    def encode_text(
        self, instruction: list[str], device: torch.device
    ) -> tuple[Float[Tensor, "B L D"], Bool[Tensor, "B L"]]:
        """Text tokens and their validity mask (True = a real token)."""
