"""Data types that cross module boundaries: observations, actions and training targets.

Every field is named; nothing is a packed tensor. Conventions:

* ``rgb`` is float in ``[0, 1]``; ``depth`` is metres along the camera's optical axis, ``0`` means
  invalid (:meth:`Observation.validated` also turns non-finite and negative depth into ``0``).
* ``intrinsics`` is the pinhole matrix ``K`` (OpenCV convention: x right, y down, z forward).
* ``cam_to_world`` maps OpenCV camera coordinates to the robot-base ("world") frame.
* Rotations are quaternions ``(w, x, y, z)`` in the world frame.
* ``orthographic`` marks virtual orthographic views (``K`` then maps metres to pixels, see
  :mod:`spatialactor_core.geometry`); absent means every view is a pinhole camera.
* ``points`` optionally carries each pixel's exact world point (virtual views render it); absent,
  points come from unprojecting ``depth``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace

import torch
from jaxtyping import Bool, Float, Int
from torch import Tensor

from ..errors import ObservationError
from ..geometry import project_points, unproject_depth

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
    orthographic: Bool[Tensor, "B V"] | None = None
    points: Float[Tensor, "B V 3 H W"] | None = None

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
        """Keep only the given camera indices (e.g. ``[0]``: the front camera alone, whose cloud the
        virtual views then render; the heatmap head needs two views or more)."""
        idx = torch.as_tensor(views, dtype=torch.long, device=self.rgb.device)
        per_view = ("rgb", "depth", "intrinsics", "cam_to_world", "orthographic", "points")
        return replace(
            self,
            **{name: getattr(self, name).index_select(1, idx) for name in per_view if getattr(self, name) is not None},
        )

    def world_points(self) -> Float[Tensor, "B V 3 H W"]:
        """Every pixel's point in the world frame (meaningful where ``depth > 0``)."""
        if self.points is not None:
            return self.points
        return unproject_depth(self.depth, self.intrinsics, self.cam_to_world, self.orthographic)

    def project(
        self, points: Float[Tensor, "B V N 3"]
    ) -> tuple[Float[Tensor, "B V N 2"], Float[Tensor, "B V N"], Bool[Tensor, "B V N"]]:
        """Pixel coordinates, depth and in-front flag of world points in each view."""
        return project_points(points, self.intrinsics, self.cam_to_world, self.orthographic)

    def validated(self) -> Observation:
        """Check shapes, value ranges and camera models; return a copy whose invalid depth is ``0``.

        Depth that is non-finite or negative counts as invalid, like the ``0`` of a pixel where
        nothing was rendered, and is set to ``0``. Model-dependent checks (views, image size,
        proprio size) are :meth:`~spatialactor_core.pipeline.SpatialActorPolicy.check_observation`'s,
        which calls this once per forward; the value checks cost one device sync.

        Raises:
            ObservationError: a shape, dtype or range that is wrong (the field and what was expected
                are named), a frame with no valid depth in any view, or singular intrinsics.
        """
        if self.rgb.ndim != 5 or self.rgb.shape[2] != 3:
            raise ObservationError(f"Observation.rgb has shape {tuple(self.rgb.shape)}, expected (B, V, 3, H, W)")
        b, v, _, h, w = self.rgb.shape
        expected = {"depth": (b, v, 1, h, w), "intrinsics": (b, v, 3, 3), "cam_to_world": (b, v, 4, 4)}
        for name, shape in expected.items():
            got = tuple(getattr(self, name).shape)
            if got != shape:
                raise ObservationError(f"Observation.{name} has shape {got}, expected {shape} (B, V, H, W from rgb)")
        if self.proprio.ndim != 2:
            raise ObservationError(f"Observation.proprio has shape {tuple(self.proprio.shape)}, expected (B, P)")
        for name in ("rgb", "depth", "intrinsics", "cam_to_world", "proprio"):
            if not getattr(self, name).is_floating_point():
                raise ObservationError(f"Observation.{name} has dtype {getattr(self, name).dtype}, expected a float dtype")
        valid = (self.depth > 0) & (self.depth < math.inf)  # (B, V, 1, H, W); NaN compares False
        det = torch.linalg.det(self.intrinsics.float().nan_to_num())  # (B, V)
        lo, hi = torch.aminmax(self.rgb)  # NaN propagates, so one pass checks range and finiteness
        ok = torch.stack([
            (lo >= 0) & (hi <= 1),
            torch.isfinite(self.intrinsics).all(),
            (det.abs() > 1e-6).all(),
            torch.isfinite(self.cam_to_world).all(),
            valid.flatten(1).any(1).all(),
        ]).tolist()  # fmt: skip
        if not all(ok):
            raise ObservationError(self._invalid_values(ok, valid, det))
        return replace(self, depth=self.depth.masked_fill(~valid, 0.0))

    def _invalid_values(self, ok: list[bool], valid: Tensor, det: Tensor) -> str:
        """The message for the first failed value check of :meth:`validated`."""
        if not ok[0]:
            bad = int((~torch.isfinite(self.rgb)).sum())
            if bad:
                return f"Observation.rgb has {bad} non-finite values, expected float in [0, 1]"
            lo, hi = self.rgb.min().item(), self.rgb.max().item()
            hint = " (uint8 images must be divided by 255)" if hi > 1.5 else ""
            return f"Observation.rgb has values in [{lo:.4g}, {hi:.4g}], expected float in [0, 1]{hint}"
        if not ok[1]:
            return "Observation.intrinsics has non-finite entries, expected finite (B, V, 3, 3) camera matrices K"
        if not ok[2]:
            bad = (det.abs() <= 1e-6).nonzero()[0].tolist()
            return f"Observation.intrinsics[{bad[0]}, {bad[1]}] is singular (det {det[bad[0], bad[1]].item():.3g}), expected K with fx, fy != 0"
        if not ok[3]:
            return "Observation.cam_to_world has non-finite entries, expected finite (B, V, 4, 4) poses"
        empty = (~valid.flatten(1).any(1)).nonzero()[:, 0].tolist()
        return f"Observation.depth has no valid pixel (finite and > 0) in any view for batch element(s) {empty}"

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
