"""``KeyframeExecutor``: moves the robot to a predicted keyframe :class:`Action` with mplib.

For each action: the target pose (robot-base frame) is mapped to the world frame, a screw motion
is planned and, failing that, an RRTConnect path; the arm follows it; then the gripper is set.
``ignore_collision=False`` adds the task objects (oriented bounding boxes, sampled as points, as
ManiSkill's ``add_box_collision`` does) to the planner's world, except an object held in the
gripper and objects next to the TCP (the start state would otherwise be in collision); with
``ignore_collision=True`` the planner knows only the robot. The table is never added: targets at
grasp height would be refused. A planning failure, an invalid action or the keyframe limit ends
the episode as a failure, never as an exception.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..interfaces.types import Action
from .planning import ChainPlanner, PlanningFailed

__all__ = ["ExecResult", "KeyframeExecutor"]

NEAR_TCP = 0.06
"""Objects whose centre is this close to the TCP are left out of the collision world."""


@dataclass(frozen=True)
class ExecResult:
    """Outcome of one keyframe: ``status`` is ``ok``, ``planning_failed``, ``invalid_action`` or
    ``keyframe_limit``; ``planner`` is ``screw`` / ``rrt`` / None; ``steps`` env steps taken."""

    status: str
    planner: str | None = None
    steps: int = 0

    @property
    def ok(self) -> bool:
        return self.status == "ok"


class KeyframeExecutor:
    """Executes keyframe actions in a suite env (wrapped in :class:`~.recording.StepLog`).

    Args:
        env: the env; call :meth:`reset` after every ``env.reset``.
        max_keyframes: keyframes allowed per episode (DESIGN 3: 25).
        rrt_fallback: try RRTConnect when the screw motion fails.
        points_per_object: surface samples per object box in the collision world.
        settle_steps: control steps holding the final joint target after a path, so that the PD
            controller reaches the pose (matters for millimetre insertions under load).
        max_path_steps: a planned path longer than this (control steps, 20 Hz) counts as a
            planning failure.
    """

    def __init__(
        self,
        env,
        max_keyframes: int = 25,
        rrt_fallback: bool = True,
        points_per_object: int = 256,
        settle_steps: int = 5,
        max_path_steps: int = 400,
    ) -> None:
        self.settle_steps = settle_steps
        self.max_path_steps = max_path_steps
        self.env = env
        self.max_keyframes = max_keyframes
        self.rrt_fallback = rrt_fallback
        self.points_per_object = points_per_object
        self.planner = ChainPlanner(env)
        self.count = 0

    def reset(self) -> None:
        """Call after ``env.reset``; rebuilds the planner when the env reconfigured (new robot)."""
        self.count = 0
        if self.planner.solver.robot is not self.env.unwrapped.agent.robot:
            self.planner = ChainPlanner(self.env)
        self.planner.gripper_open = True
        self.planner.set_collision_points(None)

    def world_pose(self, xyz: np.ndarray, quat: np.ndarray):
        import sapien
        from mani_skill.utils.structs.pose import to_sapien_pose

        base = to_sapien_pose(self.env.unwrapped.agent.robot.pose)
        return base * sapien.Pose(np.asarray(xyz, dtype=np.float64), np.asarray(quat, dtype=np.float64))

    def _collision_points(self) -> np.ndarray:
        import trimesh
        from mani_skill.examples.motionplanning.base_motionplanner.utils import get_actor_obb

        base = self.env.unwrapped
        tcp = base.agent.tcp.pose.sp.p
        pts = []
        for actor in base.scene_actors():
            centre = actor.pose.sp.p
            if np.linalg.norm(centre - tcp) < NEAR_TCP or bool(base.agent.is_grasping(actor)[0]):
                continue
            obb = get_actor_obb(actor)
            box = trimesh.creation.box(obb.primitive.extents, transform=obb.primitive.transform)
            pts.append(trimesh.sample.sample_surface(box, self.points_per_object, seed=len(pts))[0])
        return np.concatenate(pts) if pts else np.zeros((0, 3))

    def execute(self, action: Action, index: int = 0) -> ExecResult:
        """Execute element ``index`` of the (batched) ``action``."""
        if self.count >= self.max_keyframes:
            return ExecResult("keyframe_limit")
        self.count += 1
        xyz = action.xyz[index].detach().cpu().double().numpy()
        quat = action.quat[index].detach().cpu().double().numpy()
        norm = np.linalg.norm(quat)
        if not (np.all(np.isfinite(xyz)) and np.isfinite(norm) and norm > 1e-6):
            return ExecResult("invalid_action")
        quat = quat / norm
        ignore = bool(action.ignore_collision[index])
        open_ = bool(action.gripper_open[index])
        n0 = len(self.env.log) if hasattr(self.env, "log") else 0
        self.planner.set_collision_points(None if ignore else self._collision_points())
        try:
            used = self.planner.move(
                self.world_pose(xyz, quat),
                rrt_fallback=self.rrt_fallback,
                refine_steps=self.settle_steps,
                max_path_steps=self.max_path_steps,
            )
        except PlanningFailed:
            return ExecResult("planning_failed")
        finally:
            self.planner.set_collision_points(None)
        if open_ != self.planner.gripper_open:
            self.planner.set_gripper(open_)
        steps = (len(self.env.log) - n0) if hasattr(self.env, "log") else 0
        return ExecResult("ok", used, steps)
