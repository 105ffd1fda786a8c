"""ManiSkill sensor data as raw captures (:class:`~spatialactor_core.sensors.RawFrame`) and observations.

ManiSkill (minimal shader, CPU renderer) gives, per camera, ``rgb`` as ``(1, H, W, 3)`` uint8,
``depth`` as ``(1, H, W, 1)`` int16 millimetres along the optical axis (0 = nothing rendered), and
``extrinsic_cv`` ``(1, 3, 4)``: the world -> OpenCV-camera transform. ManiSkill's world frame is
*not* the robot base: in the table scenes the Panda root sits at ``(-0.615, 0, 0)``. Everything
this module returns is in the **robot-base frame** (``T_base_world = inverse(robot root pose)``):

* ``cam_to_world``: ``T_base_world @ inverse(extrinsic_cv)`` (OpenCV camera -> base);
* ``proprio``: the layout of :data:`~spatialactor_core.sensors.PROPRIO_LAYOUT`.

The arrays are stored on disk in their raw sim form; :func:`~spatialactor_core.sensors.raw_to_observation`,
below both the simulation and the datasets, converts fresh captures and stored keyframes alike.

Render only at keyframes: step physics with ``obs_mode="state"`` and call :func:`capture` when an
observation is needed. The first render of a process costs 4-8 s; :func:`warm_renderer` pays it
once, up front.
"""

from __future__ import annotations

import numpy as np

from ..interfaces.types import Observation
from ..sensors import RawFrame, raw_to_observation

__all__ = ["base_pose_matrix", "capture", "capture_raw", "pose_to_base", "proprio_vector", "warm_renderer"]


def base_pose_matrix(env) -> np.ndarray:
    """``(4, 4)`` world -> robot-base transform ``T_base_world`` of a ManiSkill env."""
    world_base = env.unwrapped.agent.robot.pose.to_transformation_matrix()[0].cpu().numpy().astype(np.float64)
    return np.linalg.inv(world_base)


def pose_to_base(env, pose) -> tuple[np.ndarray, np.ndarray]:
    """A ManiSkill/SAPIEN world pose as ``(xyz (3,), quat wxyz (4,))`` in the robot-base frame."""
    import sapien
    from mani_skill.utils.structs.pose import to_sapien_pose

    base = to_sapien_pose(env.unwrapped.agent.robot.pose)
    rel = base.inv() * to_sapien_pose(pose)
    assert isinstance(rel, sapien.Pose)
    return np.asarray(rel.p, dtype=np.float32), np.asarray(rel.q, dtype=np.float32)


def proprio_vector(env, gripper_open: bool) -> np.ndarray:
    """``(P,)`` proprioception of the current sim state (layout :data:`~spatialactor_core.sensors.PROPRIO_LAYOUT`)."""
    agent = env.unwrapped.agent
    qpos = agent.robot.get_qpos()[0].cpu().numpy().astype(np.float32)  # (9,)
    xyz, quat = pose_to_base(env, agent.tcp.pose)
    return np.concatenate([qpos[:9], xyz, quat, [1.0 if gripper_open else 0.0]]).astype(np.float32)


def capture_raw(env, views: tuple[str, ...], gripper_open: bool) -> RawFrame:
    """Render the cameras ``views`` of the current state and return raw arrays.

    Uses ManiSkill's ``_get_obs_sensor_data`` (hides ``_hidden_objects``, updates the render scene,
    captures every sensor); in ``obs_mode="state"`` it returns RGB and depth.
    """
    base_env = env.unwrapped
    data = base_env._get_obs_sensor_data()
    params = base_env.get_sensor_params()
    t_base_world = base_pose_matrix(env)
    rgb, depth, intr, c2b = [], [], [], []
    for name in views:
        rgb.append(data[name]["rgb"][0].cpu().numpy())  # (H, W, 3)
        depth.append(data[name]["depth"][0, ..., 0].cpu().numpy().astype(np.int16))  # (H, W)
        extr = np.eye(4)
        extr[:3] = params[name]["extrinsic_cv"][0].cpu().numpy()
        c2b.append(t_base_world @ np.linalg.inv(extr))
        intr.append(params[name]["intrinsic_cv"][0].cpu().numpy())
    return RawFrame(
        rgb=np.stack(rgb),  # (V, H, W, 3)
        depth_mm=np.stack(depth),  # (V, H, W)
        intrinsics=np.stack(intr).astype(np.float32),  # (V, 3, 3)
        cam_to_base=np.stack(c2b).astype(np.float32),  # (V, 4, 4)
        proprio=proprio_vector(env, gripper_open),
    )


def capture(env, views: tuple[str, ...] | None = None, gripper_open: bool = True) -> Observation:
    """Render the current state of a single env as a batch-1 :class:`Observation`.

    Args:
        env: a ManiSkill env of the suite (or wrapper); its ``instruction`` attribute is used.
        views: camera names (default: the env's camera rig order).
        gripper_open: the last gripper command, for ``proprio``.
    """
    base_env = env.unwrapped
    views = tuple(views or base_env.camera_rig.views)
    raw = capture_raw(env, views, gripper_open)
    return raw_to_observation(
        raw.rgb[None], raw.depth_mm[None], raw.intrinsics[None], raw.cam_to_base[None], raw.proprio[None],
        instruction=[getattr(base_env, "instruction", "")],
    )


def warm_renderer(env) -> float:
    """Render once so the 4-8 s first-render cost is paid up front; returns the seconds spent."""
    import time

    t0 = time.perf_counter()
    env.unwrapped._get_obs_sensor_data()
    return time.perf_counter() - t0
