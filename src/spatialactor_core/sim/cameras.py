"""The camera rig shared by every task: front, left/right shoulder and wrist RGB-D cameras.

Poses are in ManiSkill's world frame of the table scene (table top at ``z = 0``, workspace around
the origin, Panda base at ``x = -0.615``). The shoulder cameras sit about 0.5 m from the
workspace centre with a 1 rad field of view: a 4 cm cube covers a median 114-191 px in them at
128^2 (front 149, wrist 253; ``benchmarks/camera_coverage.py``), against ~41 px with the first
rig's shoulder cameras (DESIGN 4b). The static cameras look at points 0.1-0.12 m above the table,
not at its surface, so that every keyframe target of the suite (LiftPegUpright raises the peg to
0.32 m) projects into at least two of them (``tests/sim/test_frames.py``). The wrist
camera is mounted on the Panda hand link at the RealSense mount of ManiSkill's
``panda_wristcam`` URDF, looking along the approach axis.

Rendering is requested only at keyframes (see :mod:`spatialactor_core.sim.observation`); the
ManiSkill shader is ``minimal`` (fastest; depth as int16 millimetres).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from ..sensors import CAMERA_NAMES

__all__ = ["CameraRig", "CameraSpec", "DEFAULT_CAMERAS"]


@dataclass(frozen=True)
class CameraSpec:
    """One static camera given by look-at (world frame) or a mount on a robot link.

    Attributes:
        eye: camera position (static cameras).
        target: point looked at (static cameras).
        fov: vertical field of view in radians.
        mount_link: robot link name for mounted cameras; ``eye``/``target`` are then ignored and
            the pose is ``mount_xyz``/``mount_rpy`` (URDF convention) in the link frame, then a
            translation ``mount_offset`` in the rotated frame.
    """

    eye: tuple[float, float, float] = (0.0, 0.0, 0.0)
    target: tuple[float, float, float] = (0.0, 0.0, 0.0)
    fov: float = 1.0
    mount_link: str | None = None
    mount_xyz: tuple[float, float, float] = (0.0, 0.0, 0.0)
    mount_rpy: tuple[float, float, float] = (0.0, 0.0, 0.0)
    mount_offset: tuple[float, float, float] = (0.0, 0.0, 0.0)


DEFAULT_CAMERAS: dict[str, CameraSpec] = {
    "front": CameraSpec(eye=(0.42, 0.0, 0.38), target=(-0.05, 0.0, 0.1), fov=0.9),
    "left_shoulder": CameraSpec(eye=(-0.15, 0.33, 0.36), target=(0.02, 0.0, 0.12), fov=1.0),
    "right_shoulder": CameraSpec(eye=(-0.15, -0.33, 0.36), target=(0.02, 0.0, 0.12), fov=1.0),
    # panda_v3.urdf: realsense_joint (rpy 0 -pi/2 pi, xyz 0.035 0 0.036) then (0, 0.02, 0.0115).
    "wrist": CameraSpec(
        fov=math.pi / 2,
        mount_link="panda_hand",
        mount_xyz=(0.035, 0.0, 0.036),
        mount_rpy=(0.0, -1.5707, 3.1415),
        mount_offset=(0.0, 0.02, 0.0115),
    ),
}


@dataclass(frozen=True)
class CameraRig:
    """Which cameras to build, at what resolution, and how much to jitter their poses.

    Attributes:
        views: camera names, in the order of the observation's ``V`` axis.
        width: image width in pixels.
        height: image height in pixels.
        specs: camera definitions by name (override to move cameras).
        pose_jitter: standard deviation (metres) of the per-episode Gaussian offset of each static
            camera's eye and target (Colosseum ``camera_pose`` perturbation); 0 disables it.
    """

    views: tuple[str, ...] = CAMERA_NAMES
    width: int = 128
    height: int = 128
    specs: dict[str, CameraSpec] = field(default_factory=lambda: dict(DEFAULT_CAMERAS))
    pose_jitter: float = 0.0

    def __post_init__(self) -> None:
        unknown = [v for v in self.views if v not in self.specs]
        if unknown:
            raise ValueError(f"CameraRig.views has unknown cameras {unknown}; known: {sorted(self.specs)}")
        if len(set(self.views)) != len(self.views):
            raise ValueError(f"CameraRig.views has duplicates: {self.views}")
        if self.width <= 0 or self.height <= 0:
            raise ValueError(f"CameraRig size must be positive, got {self.width}x{self.height}")

    @classmethod
    def coerce(cls, value: CameraRig | dict[str, Any] | None) -> CameraRig:
        """Accept a rig, a dict of its fields (gym.make kwargs must be plain data) or None."""
        if value is None:
            return cls()
        if isinstance(value, cls):
            return value
        kwargs = dict(value)
        if "views" in kwargs:
            kwargs["views"] = tuple(kwargs["views"])
        return cls(**kwargs)

    def with_views(self, views: tuple[str, ...]) -> CameraRig:
        return replace(self, views=tuple(views))

    def static_pose(self, name: str, rng: np.random.RandomState | None = None):
        """SAPIEN pose of static camera ``name``; jittered when ``pose_jitter > 0`` and ``rng`` given."""
        from mani_skill.utils import sapien_utils

        spec = self.specs[name]
        eye, target = np.asarray(spec.eye, float), np.asarray(spec.target, float)
        if rng is not None and self.pose_jitter > 0:
            eye = eye + rng.normal(0.0, self.pose_jitter, size=3)
            target = target + rng.normal(0.0, self.pose_jitter, size=3)
        return sapien_utils.look_at(eye=eye.tolist(), target=target.tolist()).sp

    def camera_configs(self, agent) -> list:
        """ManiSkill ``CameraConfig`` list for ``_default_sensor_configs`` (mounted ones need ``agent``)."""
        import sapien
        from mani_skill.sensors.camera import CameraConfig
        from transforms3d.euler import euler2quat

        configs = []
        for name in self.views:
            spec = self.specs[name]
            if spec.mount_link is None:
                configs.append(
                    CameraConfig(name, self.static_pose(name), self.width, self.height, spec.fov, 0.01, 10.0)
                )
            else:
                pose = sapien.Pose(spec.mount_xyz, euler2quat(*spec.mount_rpy)) * sapien.Pose(spec.mount_offset)
                configs.append(
                    CameraConfig(
                        name,
                        pose,
                        self.width,
                        self.height,
                        spec.fov,
                        0.01,
                        10.0,
                        mount=agent.robot.links_map[spec.mount_link],
                    )
                )
        return configs
