"""Motion-planning solutions of the task suite, one per task, covering all its variations.

Each solution follows the corresponding bundled ManiSkill solution
(``mani_skill.examples.motionplanning.panda.solutions``) where one exists, using ManiSkill's grasp
helpers (``get_actor_obb``, ``compute_grasp_info_by_obb``, ``build_grasp_pose``) and its
``PandaArmMotionPlanningSolver`` through :class:`~spatialactor_core.sim.planning.ChainPlanner`.
Differences from the bundled code:

* the whole chain of screw motions is checked before anything moves, and every planning failure
  raises :class:`~spatialactor_core.sim.planning.PlanningFailed` (the bundled code ignores ``-1``);
* the grasp yaw is chosen among the symmetric candidates so that the open fingers stay clear of
  neighbouring objects (largest clearance first, among plannable chains);
* they run on an already reset env (the bundled ``solve`` resets with a seed and no options,
  which would lose the forced variation).

A solution returns nothing; success is read from the env (``info["success"]``).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from .planning import ChainPlanner, PlanningFailed

__all__ = ["SOLUTIONS", "solve"]

FINGER_LENGTH = 0.025
FINGER_HALF_SPAN = 0.05
"""Distance from the TCP to an open finger, along the closing axis (Panda opens to 8 cm)."""


def _sp(pose):
    from mani_skill.utils.structs.pose import to_sapien_pose

    return to_sapien_pose(pose)


def _yaw(angle: float):
    import sapien
    from transforms3d.euler import euler2quat

    return sapien.Pose(q=euler2quat(0, 0, angle))


def _top_grasp(env, actor):
    """ManiSkill's top-down grasp of ``actor``'s oriented bounding box."""
    from mani_skill.examples.motionplanning.base_motionplanner.utils import compute_grasp_info_by_obb, get_actor_obb

    base = env.unwrapped
    obb = get_actor_obb(actor)
    approaching = np.array([0, 0, -1])
    target_closing = base.agent.tcp.pose.to_transformation_matrix()[0, :3, 1].cpu().numpy()
    info = compute_grasp_info_by_obb(obb, approaching=approaching, target_closing=target_closing, depth=FINGER_LENGTH)
    return base.agent.build_grasp_pose(approaching, info["closing"], info["center"])


def _finger_clearance(grasp_pose, neighbours: list[np.ndarray]) -> float:
    """Smallest xy distance from either open finger of ``grasp_pose`` to a neighbour centre."""
    if not neighbours:
        return np.inf
    closing = grasp_pose.to_transformation_matrix()[:3, 1]
    fingers = [grasp_pose.p + s * FINGER_HALF_SPAN * closing for s in (-1.0, 1.0)]
    return float(min(np.linalg.norm((f - n)[:2]) for f in fingers for n in neighbours))


def _choose_grasp(planner: ChainPlanner, grasp_pose, neighbours: list[np.ndarray], chain: Callable, yaws):
    """The candidate yaw with the most finger clearance whose whole chain is plannable."""
    candidates = [grasp_pose * _yaw(a) for a in yaws]
    candidates.sort(key=lambda g: -_finger_clearance(g, neighbours))
    for g in candidates:
        if planner.check_chain(chain(g)):
            return g
    raise PlanningFailed("no grasp yaw with a plannable chain of screw motions")


def _lift(pose, dz: float):
    import sapien

    return sapien.Pose([0, 0, dz]) * pose


# ---------------------------------------------------------------------------------------- tasks
def solve_pick_color_cube(env, planner: ChainPlanner) -> None:
    base = env.unwrapped
    cube = base.target_cube
    neighbours = [c.pose.sp.p for c in base.distractor_cubes]
    grasp = _top_grasp(env, cube)
    grasp = _sp(grasp)

    def chain(g):
        return [g * _sp_offset(-0.05), g, _lift(g, 0.12)]

    grasp = _choose_grasp(planner, grasp, neighbours, chain, yaws=(0.0, np.pi / 2, -np.pi / 2, np.pi))
    reach, _, lift = chain(grasp)
    planner.move_screw(reach)
    planner.move_screw(grasp)
    planner.set_gripper(False)
    planner.move_screw(lift)


def solve_stack_color_cube(env, planner: ChainPlanner) -> None:
    import sapien

    base = env.unwrapped
    cube_a, cube_b = base.cubeA, base.cubeB
    neighbours = [a.pose.sp.p for a in base.scene_actors() if a is not cube_a]
    grasp = _sp(_top_grasp(env, cube_a))
    goal_centre = cube_b.pose.sp.p + np.array([0, 0, base.half_a + base.half_b + 0.003])

    def chain(g):
        lift = _lift(g, 0.1)
        offset = g.p - cube_a.pose.sp.p  # nominal TCP offset from the cube centre
        above = sapien.Pose(goal_centre + offset + np.array([0, 0, 0.05]), lift.q)
        return [g * _sp_offset(-0.05), g, lift, above, sapien.Pose(goal_centre + offset, lift.q)]

    grasp = _choose_grasp(planner, grasp, neighbours, chain, yaws=(0.0, np.pi / 2, -np.pi / 2, np.pi))
    reach, _, lift, _, _ = chain(grasp)
    planner.move_screw(reach)
    planner.move_screw(grasp)
    planner.set_gripper(False)
    planner.move_screw(lift)
    offset = base.agent.tcp.pose.sp.p - cube_a.pose.sp.p  # measured after the grasp
    above = sapien.Pose(goal_centre + offset + np.array([0, 0, 0.05]), lift.q)
    align = sapien.Pose(goal_centre + offset, lift.q)
    if not planner.check_chain([above, align]):
        raise PlanningFailed("cannot reach the stacking pose")
    planner.move_screw(above)
    planner.move_screw(align)
    planner.set_gripper(True)


def _down_pose(xyz, yaw: float):
    """TCP pose pointing down (``z`` axis to the floor) with closing axis at ``yaw`` + 90 deg."""
    import sapien

    return sapien.Pose(list(xyz), [0.0, np.cos(yaw / 2), np.sin(yaw / 2), 0.0])


def solve_push_cube_to_target(env, planner: ChainPlanner) -> None:
    base = env.unwrapped
    cube = base.cube.pose.sp.p
    goal = base.target_disc.pose.sp.p
    d = (goal - cube)[:2]
    d = d / np.linalg.norm(d)
    yaw = float(np.arctan2(d[1], d[0]))  # closing axis across the push direction: flat face pushes
    h = base.cube_half
    behind = np.r_[cube[:2] - d * (h + 0.035), h]
    end = np.r_[goal[:2] - d * (h + 0.012), h]
    chain = [_down_pose(behind + [0, 0, 0.06], yaw), _down_pose(behind, yaw), _down_pose(end, yaw)]
    planner.set_gripper(False)
    if not planner.check_chain(chain):
        raise PlanningFailed("push chain not plannable")
    for pose in chain:
        planner.move_screw(pose)


def solve_pull_color_cube(env, planner: ChainPlanner) -> None:
    base = env.unwrapped
    cube = base.obj.pose.sp.p
    h = base.cube_half
    q = base.agent.tcp.pose.sp.q
    import sapien

    front = cube + np.array([h + 0.035, 0, 0])
    chain = [
        sapien.Pose(front + [0, 0, 0.06], q),
        sapien.Pose(np.r_[front[:2], h], q),
        sapien.Pose(np.r_[front[0] - base.PULL_DISTANCE - 0.03, front[1], h], q),
    ]
    planner.set_gripper(False)
    if not planner.check_chain(chain):
        raise PlanningFailed("pull chain not plannable")
    for pose in chain:
        planner.move_screw(pose)


def solve_place_color_sphere(env, planner: ChainPlanner) -> None:
    import sapien

    base = env.unwrapped
    sphere = base.obj
    neighbours = [base.distractor.pose.sp.p, base.bin.pose.sp.p]
    grasp = _sp(_top_grasp(env, sphere))
    goal = base.bin.pose.sp.p + np.array([0, 0, base.block_half_size[0] + base.radius + 0.005])

    def chain(g):
        lift = _lift(g, 0.1)
        offset = g.p - sphere.pose.sp.p
        return [g * _sp_offset(-0.05), g, lift, sapien.Pose(goal + offset + [0, 0, 0.03], lift.q), sapien.Pose(goal + offset, lift.q)]

    yaws = tuple(np.pi / 4 + a for a in (0.0, np.pi / 2, -np.pi / 2, np.pi))
    grasp = _choose_grasp(planner, grasp, neighbours, chain, yaws=yaws)
    reach, _, lift, _, _ = chain(grasp)
    planner.move_screw(reach)
    planner.move_screw(grasp)
    planner.set_gripper(False)
    planner.move_screw(lift)
    offset = base.agent.tcp.pose.sp.p - sphere.pose.sp.p
    above, place = sapien.Pose(goal + offset + [0, 0, 0.03], lift.q), sapien.Pose(goal + offset, lift.q)
    if not planner.check_chain([above, place]):
        raise PlanningFailed("cannot reach the bin")
    planner.move_screw(above)
    planner.move_screw(place)
    planner.set_gripper(True)


def solve_lift_peg_upright(env, planner: ChainPlanner) -> None:
    """ManiSkill's LiftPegUpright solution with chain checks."""
    import sapien

    base = env.unwrapped
    grasp = _sp(_top_grasp(env, base.peg)) * sapien.Pose([0.10, 0, 0])
    reach = grasp * _sp_offset(-0.05)
    lift = sapien.Pose([0, 0, 0.30]) * grasp
    theta = np.pi / 10
    upright = lift * sapien.Pose(q=[np.cos(theta), 0, np.sin(theta), 0])
    lower = sapien.Pose([0, 0, -0.10]) * upright
    if not planner.check_chain([reach, grasp, lift, upright, lower]):
        raise PlanningFailed("lift-peg chain not plannable")
    planner.move_screw(reach)
    planner.move_screw(grasp)
    planner.set_gripper(False)
    for pose in (lift, upright, lower):
        planner.move_screw(pose)
    planner.set_gripper(True)


def solve_peg_insertion_side(env, planner: ChainPlanner) -> None:
    """ManiSkill's PegInsertionSide solution (grasp, align, 3 refinements, insert), chain-checked."""
    import sapien

    base = env.unwrapped
    half_len = base.peg_half_sizes[0, 0].item()
    grasp = _sp(_top_grasp(env, base.peg)) * sapien.Pose([-max(0.05, half_len / 2 + 0.01), 0, 0])
    reach = grasp * _sp_offset(-0.05)
    peg_init = base.peg.pose.sp
    goal = _sp(base.goal_pose)
    insert = goal * peg_init.inv() * grasp
    offset = sapien.Pose([-0.01 - half_len, 0, 0])
    pre_insert = insert * offset
    if not planner.check_chain([reach, grasp, pre_insert, insert * sapien.Pose([0.05, 0, 0])]):
        raise PlanningFailed("peg-insertion chain not plannable")
    planner.move_screw(reach)
    planner.move_screw(grasp)
    planner.set_gripper(False)
    planner.move_screw(pre_insert)
    for _ in range(3):
        delta = goal * offset * base.peg.pose.sp.inv()
        pre_insert = delta * pre_insert
        planner.move_screw(pre_insert)
    planner.move_screw(insert * sapien.Pose([0.05, 0, 0]))


def solve_plug_charger(env, planner: ChainPlanner) -> None:
    """ManiSkill's PlugCharger solution (angled grasp, align, refine, insert), chain-checked."""
    import sapien
    import trimesh
    from mani_skill.examples.motionplanning.base_motionplanner.utils import compute_grasp_info_by_obb
    from transforms3d.euler import euler2quat

    base = env.unwrapped
    obb = trimesh.primitives.Box(
        extents=np.array(base._base_size) * 2, transform=base.charger_base_pose.sp.to_transformation_matrix()
    )
    approaching = np.array([0, 0, -1])
    target_closing = base.agent.tcp.pose.sp.to_transformation_matrix()[:3, 1]
    info = compute_grasp_info_by_obb(obb, approaching=approaching, target_closing=target_closing, depth=FINGER_LENGTH)
    grasp = base.agent.build_grasp_pose(approaching, info["closing"], info["center"])
    grasp = _sp(grasp) * sapien.Pose(q=euler2quat(0, np.deg2rad(15), 0))
    reach = grasp * _sp_offset(-0.05)
    if not planner.check_chain([reach, grasp]):
        raise PlanningFailed("charger grasp not plannable")
    planner.move_screw(reach)
    planner.move_screw(grasp)
    planner.set_gripper(False)
    goal = _sp(base.goal_pose)
    rel = base.charger.pose.sp.inv() * base.agent.tcp.pose.sp
    pre_insert = goal * sapien.Pose([-0.05, 0.0, 0.0]) * rel
    insert = goal * rel
    if not planner.check_chain([pre_insert, insert]):
        raise PlanningFailed("charger insertion not plannable")
    planner.move_screw(pre_insert)
    planner.move_screw(pre_insert, refine_steps=5)
    planner.move_screw(insert)


def _sp_offset(dz: float):
    import sapien

    return sapien.Pose([0, 0, dz])


SOLUTIONS: dict[str, Callable] = {
    "SA-PickColorCube-v1": solve_pick_color_cube,
    "SA-StackColorCube-v1": solve_stack_color_cube,
    "SA-PushCubeToTarget-v1": solve_push_cube_to_target,
    "SA-PullColorCube-v1": solve_pull_color_cube,
    "SA-PlaceColorSphere-v1": solve_place_color_sphere,
    "SA-LiftPegUpright-v1": solve_lift_peg_upright,
    "SA-PegInsertionSide-v1": solve_peg_insertion_side,
    "SA-PlugCharger-v1": solve_plug_charger,
}


def solve(env, planner: ChainPlanner | None = None) -> None:
    """Run the motion-planning solution of ``env``'s task from its current (reset) state.

    Raises:
        PlanningFailed: when some motion cannot be planned.
        KeyError: when the task has no solution.
    """
    task_id = env.unwrapped.spec.id
    if task_id not in SOLUTIONS:
        raise KeyError(f"no motion-planning solution for {task_id}; have {sorted(SOLUTIONS)}")
    planner = planner or ChainPlanner(env, **_PLANNER_KWARGS.get(task_id, {}))
    SOLUTIONS[task_id](env, planner)


_PLANNER_KWARGS: dict[str, dict] = {
    # the bundled solutions slow the arm down for these tasks
    "SA-LiftPegUpright-v1": {"joint_vel_limits": 0.75, "joint_acc_limits": 0.75},
    "SA-PegInsertionSide-v1": {"joint_vel_limits": 0.75, "joint_acc_limits": 0.75},
    "SA-PlugCharger-v1": {"joint_vel_limits": 0.5, "joint_acc_limits": 0.5},
}
