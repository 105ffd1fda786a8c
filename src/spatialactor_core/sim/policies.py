"""The policy protocol of evaluation, and two reference policies (oracle, random).

A policy is any object with ``reset(task, instruction)`` and ``act(obs) -> Action`` (batch 1).
Evaluation additionally calls ``prepare_episode(task, seed, variation, env_kwargs)`` when the
policy has it: the oracle uses it to know which demo to replay.
"""

from __future__ import annotations

from typing import Any, Protocol, runtime_checkable

import numpy as np
import torch

from ..interfaces.types import Action, Observation

__all__ = ["OraclePolicy", "Policy", "RandomPolicy", "WORKSPACE_BOUNDS"]

WORKSPACE_BOUNDS = ((0.35, -0.35, 0.0), (0.85, 0.35, 0.4))
"""``(low, high)`` xyz of the table workspace in the robot-base frame (metres)."""


@runtime_checkable
class Policy(Protocol):
    """What evaluation needs from a policy."""

    def reset(self, task: str, instruction: str) -> None:
        """Start an episode of ``task`` with the language ``instruction``."""

    def act(self, obs: Observation) -> Action:
        """The next keyframe action for a batch-1 observation."""


def _action(xyz, quat, gripper_open: bool, ignore_collision: bool) -> Action:
    return Action(
        xyz=torch.as_tensor(np.asarray(xyz, dtype=np.float32))[None],
        quat=torch.as_tensor(np.asarray(quat, dtype=np.float32))[None],
        gripper_open=torch.tensor([bool(gripper_open)]),
        ignore_collision=torch.tensor([bool(ignore_collision)]),
    )


class OraclePolicy:
    """Replays the keyframes of the motion-planning solution for the episode's seed.

    The solution runs in the oracle's own env (same task, kwargs, seed and variation), so the
    evaluated env is untouched; the keyframes are then returned one per ``act``, the last one
    repeated when exhausted. An episode whose solution fails yields an empty plan; the oracle then
    returns a NaN action, which the executor rejects (``invalid_action``), ending the episode; so
    does the end of a plan (after repeating its last keyframe once).
    It checks the harness: executor, success detection, resuming.
    """

    def __init__(self) -> None:
        self._envs: dict[str, Any] = {}
        self._plan: list = []
        self._k = 0

    def prepare_episode(self, task: str, seed: int, variation: int | None, env_kwargs: dict[str, Any]) -> None:
        from .demos import make_env, plan_keyframes
        from .recording import StepLog

        key = f"{task}|{sorted(env_kwargs.items())!r}"
        if key not in self._envs:
            self._envs[key] = StepLog(make_env(task, **env_kwargs))
        self._plan = plan_keyframes(self._envs[key], seed, variation)
        self._k = 0

    def reset(self, task: str, instruction: str) -> None:
        self._k = 0

    def act(self, obs: Observation) -> Action:
        if not self._plan or self._k > len(self._plan):  # no plan, or plan done (+1 repeat)
            return _action([np.nan] * 3, [1.0, 0.0, 0.0, 0.0], True, True)
        kf = self._plan[min(self._k, len(self._plan) - 1)]
        self._k += 1
        return _action(kf.xyz, kf.quat, kf.gripper_open, kf.ignore_collision)

    def close(self) -> None:
        for env in self._envs.values():
            env.close()
        self._envs.clear()


class RandomPolicy:
    """Uniformly random position in :data:`WORKSPACE_BOUNDS`, gripper pointing down at a random
    yaw, random gripper and collision flags; seeded."""

    def __init__(self, seed: int = 0) -> None:
        self.rng = np.random.RandomState(seed)

    def reset(self, task: str, instruction: str) -> None:
        pass

    def act(self, obs: Observation) -> Action:
        low, high = WORKSPACE_BOUNDS
        xyz = self.rng.uniform(low, high)
        yaw = self.rng.uniform(-np.pi, np.pi)
        # top-down grasp frame (TCP z down) rotated by yaw about the world z axis: q = qz(yaw) * qx(pi)
        quat = [0.0, np.cos(yaw / 2), np.sin(yaw / 2), 0.0]
        return _action(xyz, quat, self.rng.rand() < 0.5, self.rng.rand() < 0.5)
