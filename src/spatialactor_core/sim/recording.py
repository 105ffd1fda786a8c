"""A light per-step log of an episode: what keyframe extraction and evaluation need.

:class:`StepLog` wraps a suite env and records, at reset and after every step, the TCP pose in
the robot-base frame, the arm joint velocities, the commanded joint targets and gripper command,
the poses of the task's objects, and ``success``; it also keeps ManiSkill's
``success_once`` (success at any step). Nothing is rendered.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import gymnasium as gym
import numpy as np

from .observation import pose_to_base

__all__ = ["EpisodeLog", "StepLog"]


@dataclass
class EpisodeLog:
    """Arrays indexed by state: ``0`` is the reset state, ``t >= 1`` the state after step ``t``.

    Attributes:
        tcp: ``(T+1, 7)`` TCP xyz + quat wxyz, base frame.
        qvel: ``(T+1, 7)`` arm joint velocities.
        qpos: ``(T+1, 9)`` joint positions.
        target: ``(T+1, 7)`` commanded arm joint targets (row 0: the reset qpos).
        gripper: ``(T+1,)`` gripper command (1 open, -1 closed; row 0: open).
        actors: ``(T+1, N, 7)`` poses of the task objects (``scene_actors()``), base frame.
        success: ``(T+1,)`` task success at each state.
        contacts: ``(T+1, N+1, N+1)`` bool, symmetric: which task objects (``0..N-1``) and the
            robot (index ``N``) touch each other (PhysX contact impulse > 0) in that state.
        grasped: ``(T+1, N)`` bool, ManiSkill's ``agent.is_grasping`` of each task object.

    ``contacts`` and ``grasped`` are evaluated only in states where the arm is at rest or the
    gripper command changed (the keyframe candidates, see :mod:`.keyframes`), False elsewhere.
    """

    tcp: list = field(default_factory=list)
    qvel: list = field(default_factory=list)
    qpos: list = field(default_factory=list)
    target: list = field(default_factory=list)
    gripper: list = field(default_factory=list)
    actors: list = field(default_factory=list)
    success: list = field(default_factory=list)
    contacts: list = field(default_factory=list)
    grasped: list = field(default_factory=list)

    def arrays(self) -> dict[str, np.ndarray]:
        return {k: np.asarray(v) for k, v in self.__dict__.items()}

    def __len__(self) -> int:
        return len(self.tcp)


class StepLog(gym.Wrapper):
    """Records an :class:`EpisodeLog` per episode; ``success_once`` is reset with the env."""

    def __init__(self, env: gym.Env, rest_speed: float = 0.05) -> None:
        super().__init__(env)
        self.rest_speed = rest_speed
        self.log = EpisodeLog()
        self.success_once = False
        self.frame_hook = None  # optional callable(StepLog) run after every step (video frames)

    def _record(self, action, info: dict) -> None:
        base = self.env.unwrapped
        xyz, quat = pose_to_base(base, base.agent.tcp.pose)
        qpos = base.agent.robot.get_qpos()[0].cpu().numpy()
        self.log.tcp.append(np.concatenate([xyz, quat]))
        self.log.qvel.append(base.agent.robot.get_qvel()[0, :7].cpu().numpy())
        self.log.qpos.append(qpos)
        if action is None:
            self.log.target.append(qpos[:7])
            self.log.gripper.append(1.0)
        else:
            a = np.asarray(action, dtype=np.float64).reshape(-1)
            self.log.target.append(a[:7])
            self.log.gripper.append(float(a[-1]))
        self.log.actors.append(np.stack([np.concatenate(pose_to_base(base, a.pose)) for a in base.scene_actors()]))
        n = len(self.log.actors[-1])
        qvel = self.log.qvel[-1]
        changed = len(self.log.gripper) < 2 or self.log.gripper[-1] != self.log.gripper[-2]
        if np.linalg.norm(qvel) < self.rest_speed or changed:
            self.log.contacts.append(self._contacts(base))
            self.log.grasped.append(np.array([bool(base.agent.is_grasping(a)[0]) for a in base.scene_actors()]))
        else:  # contact queries cost ~10 ms; keyframes only read them at rest states
            self.log.contacts.append(np.zeros((n + 1, n + 1), dtype=bool))
            self.log.grasped.append(np.zeros(n, dtype=bool))
        success = bool(np.asarray(info.get("success", False)).reshape(-1)[0])
        self.log.success.append(success)
        self.success_once |= success

    @staticmethod
    def _contacts(base) -> np.ndarray:
        actors = base.scene_actors()
        n = len(actors)
        index = {a._objs[0].name: i for i, a in enumerate(actors)}
        robot = {link._objs[0].entity.name for link in base.agent.robot.links}
        out = np.zeros((n + 1, n + 1), dtype=bool)
        for c in base.scene.px.get_contacts():
            names = [b.entity.name for b in c.bodies]
            ids = [index.get(m, n if m in robot else -1) for m in names]
            if -1 in ids or ids[0] == ids[1]:
                continue
            if any(np.abs(p.impulse).sum() > 1e-6 for p in c.points):
                out[ids[0], ids[1]] = out[ids[1], ids[0]] = True
        return out

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        self.log = EpisodeLog()
        self.success_once = False
        self._record(None, info)
        return obs, info

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        self._record(action, info)
        if self.frame_hook is not None:
            self.frame_hook(self)
        return obs, reward, terminated, truncated, info
