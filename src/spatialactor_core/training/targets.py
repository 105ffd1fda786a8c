"""From a dataset's keyframe targets to the supervision an action head consumes."""

from __future__ import annotations

from collections.abc import Mapping

from jaxtyping import Float
from torch import Tensor

from ..interfaces.types import ActionTarget
from ..rotation import euler_to_bins, quat_to_euler

__all__ = ["make_target"]


def make_target(
    xyz: Float[Tensor, "B 3"],
    quat: Float[Tensor, "B 4"],
    flags: Mapping[str, Tensor],
    rot_bins: int,
) -> ActionTarget:
    """Discretise the rotation into Euler bins and turn the flags into class indices."""
    return ActionTarget(
        xyz=xyz,
        rot_bins=euler_to_bins(quat_to_euler(quat), rot_bins),
        gripper_open=flags["gripper_open"].long(),
        ignore_collision=flags["ignore_collision"].long(),
    )
