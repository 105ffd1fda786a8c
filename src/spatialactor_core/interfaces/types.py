"""Data types that cross module boundaries: observations, actions and training targets.

Every field is named; nothing is a packed tensor. Conventions:

* ``rgb`` is float in ``[0, 1]``; ``depth`` is metres along the camera's optical axis, ``0`` means
  invalid.
* ``intrinsics`` is the pinhole matrix ``K`` (OpenCV convention: x right, y down, z forward).
* ``cam_to_world`` maps OpenCV camera coordinates to the robot-base ("world") frame.
* Rotations are quaternions ``(w, x, y, z)`` in the world frame.
"""

from __future__ import annotations

from dataclasses import dataclass, fields, replace

import torch
from jaxtyping import Bool, Float, Int
from torch import Tensor

__all__ = ["Action", "ActionTarget", "Observation"]


@dataclass(frozen=True)
class Observation:
    """A batch of multi-view RGB-D observations with camera models, proprioception and language."""

    rgb: Float[Tensor, "B V 3 H W"]
    depth: Float[Tensor, "B V 1 H W"]
    intrinsics: Float[Tensor, "B V 3 3"]
    cam_to_world: Float[Tensor, "B V 4 4"]
    proprio: Float[Tensor, "B P"]
    instruction: list[str]

    @property
    def batch_size(self) -> int:
        return self.rgb.shape[0]

    @property
    def num_views(self) -> int:
        return self.rgb.shape[1]

    @property
    def image_size(self) -> tuple[int, int]:
        return self.rgb.shape[-2], self.rgb.shape[-1]

    def to(self, device: torch.device | str) -> Observation:
        """Move every tensor field to ``device``."""
        return replace(
            self,
            **{
                f.name: getattr(self, f.name).to(device)
                for f in fields(self)
                if isinstance(getattr(self, f.name), Tensor)
            },
        )

    def select_views(self, views: list[int]) -> Observation:
        """Keep only the given camera indices (e.g. ``[0]`` for the single-view ablation)."""
        idx = torch.as_tensor(views, dtype=torch.long, device=self.rgb.device)
        return replace(
            self,
            rgb=self.rgb.index_select(1, idx),
            depth=self.depth.index_select(1, idx),
            intrinsics=self.intrinsics.index_select(1, idx),
            cam_to_world=self.cam_to_world.index_select(1, idx),
        )

    def __post_init__(self) -> None:
        b, v = self.rgb.shape[:2]
        for name in ("depth", "intrinsics", "cam_to_world"):
            got = tuple(getattr(self, name).shape[:2])
            if got != (b, v):
                raise ValueError(f"Observation.{name} has leading dims {got}, rgb has {(b, v)}")
        if self.proprio.shape[0] != b:
            raise ValueError(f"Observation.proprio has batch {self.proprio.shape[0]}, rgb has {b}")
        if len(self.instruction) != b:
            raise ValueError(f"Observation.instruction has {len(self.instruction)} strings, batch is {b}")


@dataclass(frozen=True)
class Action:
    """One keyframe action per batch element: the end-effector goal pose and discrete flags."""

    xyz: Float[Tensor, "B 3"]
    quat: Float[Tensor, "B 4"]
    gripper_open: Bool[Tensor, " B"]
    ignore_collision: Bool[Tensor, " B"]


@dataclass(frozen=True)
class ActionTarget:
    """Supervision for one keyframe: continuous translation, discretised rotation, flags."""

    xyz: Float[Tensor, "B 3"]
    rot_bins: Int[Tensor, "B 3"]
    gripper_open: Int[Tensor, " B"]
    ignore_collision: Int[Tensor, " B"]
