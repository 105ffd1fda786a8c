"""The robot's sensors as data: camera names, the proprioception layout, raw captures, and their
one conversion to the project's :class:`~spatialactor_core.interfaces.types.Observation`.

A capture is stored and captured in raw sim form (:class:`RawFrame`: uint8 RGB, int16 millimetres
along the optical axis, camera matrices already in the **robot-base frame**).
:func:`raw_to_observation` converts both fresh captures (:mod:`spatialactor_core.sim.observation`)
and stored keyframes (:mod:`spatialactor_core.data.dataset`), so training and evaluation see the
same units and frames and the conversion exists exactly once, below both.

``proprio`` (``P = 17``): arm joint positions (7), finger joint positions (2), TCP position (3)
and orientation as quaternion ``wxyz`` (4) in the base frame, and the last gripper command as
``1.0`` open / ``0.0`` closed (1). See :data:`PROPRIO_LAYOUT`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from jaxtyping import Float, Integer, UInt8
from torch import Tensor

from .interfaces.types import Observation

__all__ = ["CAMERA_NAMES", "PROPRIO_DIM", "PROPRIO_LAYOUT", "RawFrame", "raw_to_observation"]

CAMERA_NAMES: tuple[str, ...] = ("front", "left_shoulder", "right_shoulder", "wrist")
"""The cameras of the rig, in the default order of an observation's ``V`` axis."""

PROPRIO_LAYOUT: dict[str, slice] = {
    "arm_qpos": slice(0, 7),
    "finger_qpos": slice(7, 9),
    "tcp_xyz": slice(9, 12),
    "tcp_quat": slice(12, 16),
    "gripper_open": slice(16, 17),
}
PROPRIO_DIM = 17


@dataclass(frozen=True)
class RawFrame:
    """One multi-view capture in raw sim units, camera matrices already in the base frame.

    Attributes:
        rgb: ``(V, H, W, 3)`` uint8.
        depth_mm: ``(V, H, W)`` int16 millimetres, 0 = invalid.
        intrinsics: ``(V, 3, 3)`` float32 pinhole matrices.
        cam_to_base: ``(V, 4, 4)`` float32, OpenCV camera -> robot base.
        proprio: ``(P,)`` float32, see :data:`PROPRIO_LAYOUT`.
    """

    rgb: UInt8[np.ndarray, "V H W 3"]
    depth_mm: Integer[np.ndarray, "V H W"]
    intrinsics: Float[np.ndarray, "V 3 3"]
    cam_to_base: Float[np.ndarray, "V 4 4"]
    proprio: Float[np.ndarray, " P"]


def raw_to_observation(
    rgb: UInt8[np.ndarray, "*B V H W 3"] | UInt8[Tensor, "*B V H W 3"],
    depth_mm: Integer[np.ndarray, "*B V H W"] | Integer[Tensor, "*B V H W"],
    intrinsics: Float[np.ndarray, "*B V 3 3"] | Float[Tensor, "*B V 3 3"],
    cam_to_base: Float[np.ndarray, "*B V 4 4"] | Float[Tensor, "*B V 4 4"],
    proprio: Float[np.ndarray, "*B P"] | Float[Tensor, "*B P"],
    instruction: list[str] | None = None,
) -> Observation | dict[str, Tensor]:
    """Convert raw sim arrays to project conventions.

    With ``instruction`` given, the inputs are batched (``B`` leading) and an :class:`Observation`
    is returned; without, they are one sample (no batch axis) and a dict of tensors
    ``rgb (V,3,H,W)``, ``depth (V,1,H,W)``, ``intrinsics``, ``cam_to_world``, ``proprio`` is returned.
    """
    rgb_t = torch.as_tensor(np.asarray(rgb)).float().div_(255.0)  # (*B, V, H, W, 3)
    rgb_t = rgb_t.movedim(-1, -3).contiguous()  # (*B, V, 3, H, W)
    depth_t = torch.as_tensor(np.asarray(depth_mm)).float().clamp_min_(0.0).div_(1000.0)  # (*B, V, H, W)
    depth_t = depth_t.unsqueeze(-3)  # (*B, V, 1, H, W)
    fields = {
        "rgb": rgb_t,
        "depth": depth_t,
        "intrinsics": torch.as_tensor(np.asarray(intrinsics), dtype=torch.float32),
        "cam_to_world": torch.as_tensor(np.asarray(cam_to_base), dtype=torch.float32),
        "proprio": torch.as_tensor(np.asarray(proprio), dtype=torch.float32),
    }
    if instruction is None:
        return fields
    return Observation(instruction=list(instruction), **fields)
