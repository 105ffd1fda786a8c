"""Action-head slot: refined tokens -> per-view heatmaps, rotation, gripper, collision, losses."""

from __future__ import annotations

import abc
from dataclasses import dataclass

from jaxtyping import Float
from torch import Tensor, nn

from .types import Action, ActionTarget, Observation

__all__ = ["ActionHead", "HeadOutput"]


@dataclass(frozen=True)
class HeadOutput:
    """Raw predictions of an action head."""

    heatmap_logits: Float[Tensor, "B V Hh Wh"]
    xyz: Float[Tensor, "B 3"]
    rot_logits: Float[Tensor, "B 3 K"]
    gripper_logits: Float[Tensor, "B 2"]
    collision_logits: Float[Tensor, "B 2"]


class ActionHead(nn.Module, abc.ABC):
    """Decodes the Spatial Transformer's tokens into a keyframe action."""

    @property
    @abc.abstractmethod
    def rot_bins(self) -> int:
        """Bins ``K`` per Euler axis of ``HeadOutput.rot_logits`` (and of ``ActionTarget.rot_bins``)."""

    @abc.abstractmethod
    def forward(
        self,
        tokens: Float[Tensor, "B V D h w"],
        obs: Observation,
        target_xyz: Float[Tensor, "B 3"] | None = None,
    ) -> HeadOutput:
        """Predict; with ``target_xyz`` (training) rotation and flags read features at the target."""

    @abc.abstractmethod
    def loss(self, out: HeadOutput, target: ActionTarget, obs: Observation) -> dict[str, Float[Tensor, ""]]:
        """Named scalar losses; ``"total"`` is their weighted sum."""

    @abc.abstractmethod
    def decode(self, out: HeadOutput) -> Action:
        """The action to execute."""
