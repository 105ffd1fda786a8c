"""Keyframe extraction from a logged trajectory (:class:`~spatialactor_core.sim.recording.EpisodeLog`).

A state ``t`` is a keyframe when (PerAct/RVT-style keypoint discovery, adapted to ManiSkill's
20 Hz joint-position control):

* the arm is **at rest**: the norm of the arm joint velocities is below ``rest_speed`` (rad/s),
  and ``t`` is the last state of such a run (screw motions end at rest, and the gripper phase
  keeps the arm at rest until the gripper has finished), or the speed has a local minimum
  (over +-3 states) below ``dip_speed`` (a motion ending while the PD controller still lags,
  typically when carrying a load, followed at once by the next motion);
* the **gripper command changed** within the rest run ending at ``t`` (covered by the rule above
  when the arm holds still while the gripper moves; added explicitly otherwise, at the last state
  before the arm moves again);
* ``t`` is the **last state** of the trajectory.

Rest runs that begin at the reset state are not keyframes (nothing has happened yet), and a
candidate whose TCP pose (within ``min_move``) and gripper command equal the previous keyframe's
is dropped (so the
last state is a keyframe unless it repeats the previous one).

Each keyframe's target is the TCP pose at ``t`` (xyz, quat wxyz, robot-base frame) and the
gripper command at ``t``. ``ignore_collision`` is derived from what the motion into the keyframe
does to the scene: it is True when

* the gripper closes during the segment (the approach to a grasp has to touch the object), or
* some object that the gripper does not hold moves by more than ``contact_move`` metres during
  the segment (pushing, pulling: the robot makes contact on purpose), or
* at the keyframe the robot or a held object touches an object that is not held (inserting a
  peg, plugging a charger, placing on a receiver), when the log has ``contacts``.

A held object is one ManiSkill's ``agent.is_grasping`` reports at the keyframe (or, without that
log entry, one that keeps its position relative to the TCP over the segment). Otherwise the flag
is False, and the executor plans around the scene objects.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["Keyframe", "extract_keyframes"]


@dataclass(frozen=True)
class Keyframe:
    """One keyframe target.

    Attributes:
        index: state index ``t`` in the episode (0 = reset state).
        xyz: ``(3,)`` TCP position, robot-base frame.
        quat: ``(4,)`` TCP orientation, wxyz.
        gripper_open: the gripper command at ``t``.
        ignore_collision: see the module docstring.
    """

    index: int
    xyz: np.ndarray
    quat: np.ndarray
    gripper_open: bool
    ignore_collision: bool


def _quat_angle(q1: np.ndarray, q2: np.ndarray) -> float:
    return float(2 * np.arccos(np.clip(abs(np.dot(q1, q2)), 0.0, 1.0)))


def _world_to_tcp(tcp_pose: np.ndarray, p: np.ndarray) -> np.ndarray:
    from transforms3d.quaternions import quat2mat

    return quat2mat(tcp_pose[3:]).T @ (p - tcp_pose[:3])


def extract_keyframes(
    log: dict[str, np.ndarray],
    rest_speed: float = 0.02,
    dip_speed: float = 0.05,
    contact_move: float = 0.005,
    min_move: float = 0.01,
) -> list[Keyframe]:
    """Keyframes of one episode.

    Args:
        log: :meth:`EpisodeLog.arrays` output (``tcp``, ``qvel``, ``gripper``, ``actors``; TCP and
            actor poses in the same frame).
        rest_speed: joint-speed threshold (rad/s) of "arm at rest".
        dip_speed: threshold (rad/s) of a local speed minimum that also counts as rest.
        contact_move: displacement (m) of a non-held object that marks a contact segment.
        min_move: a candidate closer than this (m, and 0.05 rad) to the previous keyframe with the
            same gripper command is dropped.

    Returns:
        Keyframes in time order.
    """
    tcp, qvel, grip, actors = log["tcp"], log["qvel"], log["gripper"], log["actors"]
    n = len(tcp)
    if n < 2:
        raise ValueError(f"trajectory has {n} states; need at least one step")
    speed = np.linalg.norm(qvel, axis=1)  # (T+1,)
    rest = speed < rest_speed  # (T+1,)
    padded = np.pad(speed, 3, mode="edge")
    window_min = np.min(np.lib.stride_tricks.sliding_window_view(padded, 7), axis=1)  # (T+1,)
    rest |= (speed < dip_speed) & (speed <= window_min)
    changed = np.r_[False, grip[1:] != grip[:-1]]  # (T+1,)

    candidates: list[int] = []
    t = 0
    while t < n:
        if rest[t]:
            start = t
            while t + 1 < n and rest[t + 1]:
                t += 1
            if start > 0:
                candidates.append(t)
        elif changed[t]:
            candidates.append(t)
        t += 1
    if not candidates or candidates[-1] != n - 1:
        candidates.append(n - 1)

    keyframes: list[Keyframe] = []
    prev = 0
    for t in sorted(set(candidates)):
        same_pose = np.linalg.norm(tcp[t, :3] - tcp[prev, :3]) < min_move and _quat_angle(tcp[t, 3:], tcp[prev, 3:]) < 0.05
        if same_pose and grip[t] == grip[prev] and (keyframes or t < n - 1):
            continue  # nothing happened since the previous keyframe
        closes = bool(np.any((grip[prev + 1 : t + 1] < 0) & changed[prev + 1 : t + 1]))
        disp = np.linalg.norm(actors[t, :, :3] - actors[prev, :, :3], axis=1)  # (N,)
        rel_prev = np.stack([_world_to_tcp(tcp[prev], p) for p in actors[prev, :, :3]])
        rel_now = np.stack([_world_to_tcp(tcp[t], p) for p in actors[t, :, :3]])
        held = np.linalg.norm(rel_now - rel_prev, axis=1) < contact_move
        if "grasped" in log and len(log["grasped"]):
            held = log["grasped"][t] | (held & log["grasped"][prev])
        pushed = bool(np.any((disp > contact_move) & ~held))
        if "contacts" in log and len(log["contacts"]):
            c = log["contacts"][t]  # (N+1, N+1)
            touching = c[-1, :-1] | (held[:, None] & c[:-1, :-1]).any(0)  # robot or held object touches j
            pushed = pushed or bool(np.any(touching & ~held))
        keyframes.append(
            Keyframe(
                index=int(t),
                xyz=tcp[t, :3].astype(np.float32),
                quat=tcp[t, 3:].astype(np.float32),
                gripper_open=bool(grip[t] > 0),
                ignore_collision=closes or pushed,
            )
        )
        prev = t
    return keyframes
