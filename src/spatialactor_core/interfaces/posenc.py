"""Position-encoding slot: tokens + their 3D points (or grid positions) -> position-aware tokens."""

from __future__ import annotations

import abc
from dataclasses import dataclass

from jaxtyping import Float
from torch import Tensor, nn

__all__ = ["PositionEncoding", "RotaryTables"]


@dataclass(frozen=True)
class RotaryTables:
    """Per-token rotary tables for query/key rotation inside attention."""

    cos: Float[Tensor, "B L Dh"]
    sin: Float[Tensor, "B L Dh"]


class PositionEncoding(nn.Module, abc.ABC):
    """Adds position information to the visual tokens of one view."""

    @abc.abstractmethod
    def forward(
        self,
        tokens: Float[Tensor, "N L D"],
        xyz: Float[Tensor, "N L 3"],
        grid_hw: tuple[int, int],
    ) -> Float[Tensor, "N L D"]:
        """Encode positions into the token features (identity for encodings applied in attention).

        ``xyz`` is each token's 3D point in the robot-base frame, ``(0, 0, 0)`` where the token has
        no valid depth; tokens are in row-major order of a ``grid_hw`` grid.
        """

    def qk_rotary(self, xyz: Float[Tensor, "N L 3"], head_dim: int) -> RotaryTables | None:
        """Tables for rotating queries and keys inside attention, or None (the default)."""
        return None
