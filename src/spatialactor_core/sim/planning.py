"""Screw-motion planning on top of ManiSkill's ``PandaArmMotionPlanningSolver`` (mplib).

Two things the bundled ManiSkill solutions do not do, and that made the difference in the
prototype (DESIGN 4b): every planning failure (status other than ``Success``, ``-1`` in the
bundled code) is checked, and a whole chain of screw motions is planned (dry run, each segment
starting from the previous segment's final joint positions) before anything is executed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["ARM_DOF", "ChainPlanner", "PlanningFailed"]

ARM_DOF = 7


class PlanningFailed(RuntimeError):
    """A screw motion (and, where allowed, the RRTConnect fallback) found no path."""


def _unless_unparameterizable(plan, *args, **kwargs) -> dict:
    """``plan(*args, **kwargs)``, an mplib planner call, with the time parameterisation's failure as
    a failed status: mplib's TOPP raises ``RuntimeError("Fail to parameterize path")`` for a path it
    found but cannot time (seen on a policy's keyframe in evaluation), where every other failure is a
    status; uncaught, it ended the whole evaluation."""
    try:
        return plan(*args, **kwargs)
    except RuntimeError as exc:
        if "parameterize" not in str(exc):
            raise
        return {"status": f"time parameterisation failed: {exc}"}


@dataclass
class _Segment:
    pose: object
    result: dict


class ChainPlanner:
    """Plans and executes Panda TCP motions in a ManiSkill env with mplib.

    Args:
        env: the (wrapped) env; stepping goes through the wrappers.
        joint_vel_limits: fraction of the Panda's joint velocity limits.
        joint_acc_limits: fraction of the Panda's joint acceleration limits.
    """

    def __init__(self, env, joint_vel_limits: float = 0.9, joint_acc_limits: float = 0.9) -> None:
        from mani_skill.examples.motionplanning.panda.motionplanner import PandaArmMotionPlanningSolver

        self.env = env
        self.base_env = env.unwrapped
        self.solver = PandaArmMotionPlanningSolver(
            env,
            debug=False,
            vis=False,
            base_pose=self.base_env.agent.robot.pose,
            visualize_target_grasp_pose=False,
            print_env_info=False,
            joint_vel_limits=joint_vel_limits,
            joint_acc_limits=joint_acc_limits,
        )
        self.gripper_open = True
        self.closed_state = float(self.solver.CLOSED)

    # ------------------------------------------------------------------ planning
    def qpos(self) -> np.ndarray:
        return self.base_env.agent.robot.get_qpos()[0].cpu().numpy()

    def plan_screw(self, pose, qpos: np.ndarray | None = None) -> dict | None:
        """Screw-motion plan to world ``pose`` from ``qpos`` (default: current); None on failure."""
        from mani_skill.utils.structs.pose import to_sapien_pose

        pose = to_sapien_pose(pose)
        qpos = self.qpos() if qpos is None else qpos
        target = np.concatenate([pose.p, pose.q])
        for _ in range(2):  # mplib's screw planner occasionally fails once; retry as ManiSkill does
            result = _unless_unparameterizable(
                self.solver.planner.plan_screw,
                target, qpos, time_step=self.base_env.control_timestep, use_point_cloud=self.solver.use_point_cloud,
            )  # fmt: skip
            if result["status"] == "Success":
                return result
        return None

    def plan_rrt(self, pose, qpos: np.ndarray | None = None, planning_time: float = 1.0) -> dict | None:
        """RRTConnect plan to world ``pose``; None on failure."""
        from mani_skill.utils.structs.pose import to_sapien_pose

        pose = to_sapien_pose(pose)
        qpos = self.qpos() if qpos is None else qpos
        result = _unless_unparameterizable(
            self.solver.planner.plan_qpos_to_pose,
            np.concatenate([pose.p, pose.q]),
            qpos,
            time_step=self.base_env.control_timestep,
            use_point_cloud=self.solver.use_point_cloud,
            planning_time=planning_time,
            wrt_world=True,
        )
        return result if result["status"] == "Success" else None

    def check_chain(self, poses: list) -> bool:
        """Whether every screw motion of ``poses`` is plannable, each from the previous end."""
        qpos = self.qpos()
        for pose in poses:
            result = self.plan_screw(pose, qpos)
            if result is None:
                return False
            if len(result["position"]):
                qpos = np.concatenate([result["position"][-1], qpos[ARM_DOF:]])
        return True

    # ------------------------------------------------------------------ execution
    def follow(self, result: dict, refine_steps: int = 0) -> None:
        if len(result["position"]) == 0 and refine_steps == 0:
            return
        if len(result["position"]) == 0:
            result = {"position": self.qpos()[None, :ARM_DOF], "velocity": np.zeros((1, ARM_DOF))}
        self.solver.gripper_state = self.solver.OPEN if self.gripper_open else self.closed_state
        self.solver.follow_path(result, refine_steps=refine_steps)

    def move_screw(self, pose, refine_steps: int = 0) -> None:
        """Plan from the current state and execute; raises :class:`PlanningFailed`."""
        result = self.plan_screw(pose)
        if result is None:
            raise PlanningFailed(f"screw motion to {pose} failed")
        self.follow(result, refine_steps)

    def move(self, pose, rrt_fallback: bool = True, refine_steps: int = 0, max_path_steps: int | None = None) -> str:
        """Screw motion, falling back to RRTConnect; returns the planner used.

        Raises:
            PlanningFailed: no path, or a path longer than ``max_path_steps`` control steps
                (mplib's RRT occasionally returns huge detours; following one would take minutes).
        """
        result = self.plan_screw(pose)
        used = "screw"
        if result is None and rrt_fallback:
            result, used = self.plan_rrt(pose), "rrt"
        if result is None:
            raise PlanningFailed(f"no screw or RRTConnect path to {pose}")
        if max_path_steps is not None and len(result["position"]) > max_path_steps:
            raise PlanningFailed(f"{used} path of {len(result['position'])} steps exceeds {max_path_steps}")
        self.follow(result, refine_steps)
        return used

    def set_gripper(self, open_: bool, steps: int = 6, closed_state: float | None = None) -> None:
        self.gripper_open = open_
        if open_:
            self.solver.open_gripper(t=steps)
        else:
            if closed_state is None:
                closed_state = getattr(self.base_env, "GRIPPER_CLOSED", self.solver.CLOSED)
            self.closed_state = float(closed_state)
            self.solver.close_gripper(t=steps, gripper_state=self.closed_state)

    # ------------------------------------------------------------------ collisions
    def set_collision_points(self, points: np.ndarray | None) -> None:
        """World-frame obstacle points for the planner (None clears them)."""
        self.solver.clear_collisions()
        if points is not None and len(points):
            self.solver.use_point_cloud = True
            self.solver.add_collision_pts(np.asarray(points, dtype=np.float64))
