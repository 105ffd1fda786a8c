"""Non-prehensile colour tasks: push the cube onto the [colour] target, pull the [colour] cube."""

from __future__ import annotations

import numpy as np
import sapien
import torch
from mani_skill.utils.registration import register_env

from ..palette import COLOUR_NAMES, colour_rgba
from ..placement import PlacementSampler
from .base import MAX_EPISODE_STEPS, set_actor_colour
from .table import TableTask

__all__ = ["PullColorCubeEnv", "PushCubeToTargetEnv"]

CUBE_HALF = 0.02


@register_env("SA-PushCubeToTarget-v1", max_episode_steps=MAX_EPISODE_STEPS)
class PushCubeToTargetEnv(TableTask):
    """Push the cube across the table onto the disc of the instructed colour (3 discs).

    The discs are visual only (kinematic, no collision; SAPIEN's cylinder axis is x, so they are
    rotated to lie flat). **Variations:** the target disc colour (8). Per episode: the other disc
    colours, the cube colour (none of the disc colours), cube and disc positions, cube yaw.

    **Success:** the cube centre is within 3 cm (xy) of the target disc centre: 1 cm inside the
    disc's 4 cm radius, a precision task.
    """

    TASK_NAME = "push_cube_to_target"
    NUM_VARIATIONS = len(COLOUR_NAMES)
    INSTRUCTION_TEMPLATE = "push the cube onto the {colour} target"
    VARIATION_DOC = "target disc colour (8); per episode other disc and cube colours, placement"
    NUM_DISCS = 3
    DISC_RADIUS = 0.04
    SUCCESS_RADIUS = 0.03

    def _load_scene(self, options: dict) -> None:
        self._build_table()
        rng = self._batched_episode_rng[0]
        self.cube_half = CUBE_HALF * self.perturb.scale("mo", rng)
        self.disc_radius = self.DISC_RADIUS * self.perturb.scale("ro", rng)
        self.cube = self._build_cubes("cube", [self.cube_half])[0]
        self.discs = []
        for i in range(self.NUM_DISCS):
            builder = self.scene.create_actor_builder()
            builder.add_cylinder_visual(
                radius=self.disc_radius,
                half_length=0.001,
                material=sapien.render.RenderMaterial(base_color=[0.5, 0.5, 0.5, 1]),
            )
            builder.initial_pose = sapien.Pose(p=[3.0, -3.0 + 0.2 * i, 0.001], q=[0.7071068, 0, 0.7071068, 0])
            self.discs.append(builder.build_kinematic(name=f"disc_{i}"))

    def _initialize_task(self, rng: np.random.RandomState, variation: int) -> None:
        self.table_scene.initialize(torch.arange(1))
        slots = [int(s) for s in rng.permutation(self.NUM_DISCS)]
        colours = self._draw_colours(rng, variation, self.NUM_DISCS + 1)  # discs..., cube
        sampler = PlacementSampler((0.02, -0.18), (0.14, 0.18), rng)
        for slot in slots:
            xy = sampler.sample(self.disc_radius, min_gap=0.02)
            self.discs[slot].set_pose(sapien.Pose(p=[xy[0], xy[1], 0.001], q=[0.7071068, 0, 0.7071068, 0]))
        target_xy = self.discs[slots[0]].pose.sp.p[:2]
        cube_xy = PlacementSampler((-0.13, -0.1), (-0.07, 0.1), rng).sample(self.cube_half)
        d = target_xy - cube_xy
        self._set_pose(self.cube, np.array([cube_xy[0], cube_xy[1], self.cube_half]), yaw=float(np.arctan2(d[1], d[0])))
        self._task_vars["slots"] = np.array(slots, dtype=np.float64)
        self._task_vars["colours"] = np.array(colours, dtype=np.float64)

    def _apply_task_vars(self) -> None:
        colours = self._ints("colours")
        for slot, c in zip(self._ints("slots"), colours[: self.NUM_DISCS]):
            set_actor_colour(self.discs[slot], colour_rgba(c))
        set_actor_colour(self.cube, colour_rgba(colours[-1]))

    def _make_instruction(self) -> str:
        return self.INSTRUCTION_TEMPLATE.format(colour=COLOUR_NAMES[self._ints("colours")[0]])

    @property
    def target_disc(self):
        return self.discs[self._ints("slots")[0]]

    def scene_actors(self) -> list:
        return [self.cube]

    def evaluate(self) -> dict:
        dist = torch.linalg.norm(self.cube.pose.p[:, :2] - self.target_disc.pose.p[:, :2], axis=1)
        return {"success": dist <= self.SUCCESS_RADIUS, "distance": dist}


@register_env("SA-PullColorCube-v1", max_episode_steps=MAX_EPISODE_STEPS)
class PullColorCubeEnv(TableTask):
    """Pull the cube of the instructed colour towards the robot, past a distractor cube.

    **Variations:** the target colour (8). Per episode: distractor colour, positions, which slot.

    **Success:** the target cube has moved at least 10 cm towards the robot (``-x``) from where it
    started and is still on the table; the distractor has moved less than 2 cm.
    """

    TASK_NAME = "pull_color_cube"
    NUM_VARIATIONS = len(COLOUR_NAMES)
    INSTRUCTION_TEMPLATE = "pull the {colour} cube towards you"
    VARIATION_DOC = "target colour (8); per episode distractor colour, placement, slot roles"
    PULL_DISTANCE = 0.1

    def _load_scene(self, options: dict) -> None:
        self._build_table()
        self.cube_half = CUBE_HALF * self.perturb.scale("mo", self._batched_episode_rng[0])
        self.cubes = self._build_cubes("cube", [self.cube_half] * 2)

    def _initialize_task(self, rng: np.random.RandomState, variation: int) -> None:
        self.table_scene.initialize(torch.arange(1))
        slots = [int(s) for s in rng.permutation(2)]
        colours = self._draw_colours(rng, variation, 2)
        # Keep the distractor out of the pulling lane: at least 8 cm apart in y.
        y_t = rng.uniform(-0.15, 0.15)
        y_d = y_t + rng.choice([-1, 1]) * rng.uniform(0.08, 0.14)
        if abs(y_d) > 0.22:
            y_d = y_t - np.sign(y_d - y_t) * rng.uniform(0.08, 0.14)
        starts = [np.array([rng.uniform(0.0, 0.1), y_t]), np.array([rng.uniform(-0.1, 0.1), y_d])]
        for slot, xy in zip(slots, starts):
            self._set_pose(self.cubes[slot], np.array([xy[0], xy[1], self.cube_half]), yaw=rng.uniform(-0.3, 0.3))
        self._task_vars["slots"] = np.array(slots, dtype=np.float64)
        self._task_vars["colours"] = np.array(colours, dtype=np.float64)
        self._task_vars["starts"] = np.concatenate(starts)

    def _apply_task_vars(self) -> None:
        self._colour_actors([self.cubes[s] for s in self._ints("slots")], self._ints("colours"))

    def _make_instruction(self) -> str:
        return self.INSTRUCTION_TEMPLATE.format(colour=COLOUR_NAMES[self._ints("colours")[0]])

    @property
    def obj(self):
        """The cube to pull (ManiSkill ``PullCube`` naming)."""
        return self.cubes[self._ints("slots")[0]]

    @property
    def distractor(self):
        return self.cubes[self._ints("slots")[1]]

    def scene_actors(self) -> list:
        return list(self.cubes)

    def evaluate(self) -> dict:
        starts = torch.as_tensor(self._task_vars["starts"].reshape(2, 2), dtype=torch.float32)
        pulled = self.obj.pose.p[:, 0] <= starts[0, 0] - self.PULL_DISTANCE
        on_table = self.obj.pose.p[:, 2] > 0
        still = torch.linalg.norm(self.distractor.pose.p[:, :2] - starts[1], axis=1) < 0.02
        return {"success": pulled & on_table & still, "is_pulled": pulled}
