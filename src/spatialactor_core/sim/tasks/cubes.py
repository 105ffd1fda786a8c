"""Colour-conditioned cube tasks: pick the [colour] cube, stack [colour] on [colour]."""

from __future__ import annotations

import numpy as np
import torch
from mani_skill.utils.registration import register_env

from ..palette import COLOUR_NAMES
from ..placement import PlacementSampler
from .base import MAX_EPISODE_STEPS
from .table import TableTask

__all__ = ["PickColorCubeEnv", "StackColorCubeEnv"]

CUBE_HALF = 0.02
REGION_LOW, REGION_HIGH = (-0.1, -0.2), (0.1, 0.2)
"""Where cubes are placed (world xy); in reach of the Panda at ``x = -0.615``."""


@register_env("SA-PickColorCube-v1", max_episode_steps=MAX_EPISODE_STEPS)
class PickColorCubeEnv(TableTask):
    """Pick up the cube of the instructed colour among 1-3 distractor cubes and lift it.

    **Variations:** the target colour (8). Per episode: the number of cubes (2-4), distractor
    colours (distinct), positions and yaws, which slot is the target.

    **Success:** the target cube is grasped and its bottom is at least 5 cm above the table.
    """

    TASK_NAME = "pick_color_cube"
    NUM_VARIATIONS = len(COLOUR_NAMES)
    INSTRUCTION_TEMPLATE = "pick up the {colour} cube"
    VARIATION_DOC = "target colour (8); per episode 2-4 cubes, distractor colours, placement, yaw"
    NUM_SLOTS = 4
    LIFT_HEIGHT = 0.05

    def _load_scene(self, options: dict) -> None:
        self._build_table()
        scale = self.perturb.scale("mo", self._batched_episode_rng[0])
        self.cube_half_sizes = [CUBE_HALF * scale] * self.NUM_SLOTS
        self.cubes = self._build_cubes("cube", self.cube_half_sizes)

    def _initialize_task(self, rng: np.random.RandomState, variation: int) -> None:
        self.table_scene.initialize(torch.arange(1))
        n = int(rng.randint(2, self.NUM_SLOTS + 1))
        slots = [int(s) for s in rng.permutation(self.NUM_SLOTS)]
        colours = self._draw_colours(rng, variation, n)
        sampler = PlacementSampler(REGION_LOW, REGION_HIGH, rng)
        for k, slot in enumerate(slots):
            h = self.cube_half_sizes[slot]
            if k < n:
                xy = sampler.sample(radius=h * np.sqrt(2), min_gap=0.03)
                self._set_pose(self.cubes[slot], np.array([xy[0], xy[1], h]), yaw=rng.uniform(0, np.pi / 2))
            else:
                self._park(self.cubes[slot], slot, h)
        # Fixed-size task state (ManiSkill's recorder stacks states over time): all slots in role
        # order (target first), the number in use, and their colours (-1 for parked slots).
        self._task_vars["slots"] = np.array(slots, dtype=np.float64)
        self._task_vars["num_active"] = np.array([n], dtype=np.float64)
        self._task_vars["colours"] = np.array(colours + [-1] * (self.NUM_SLOTS - n), dtype=np.float64)

    def _active(self) -> list[int]:
        return self._ints("slots")[: self._ints("num_active")[0]]

    def _apply_task_vars(self) -> None:
        n = self._ints("num_active")[0]
        self._colour_actors([self.cubes[s] for s in self._active()], self._ints("colours")[:n])

    def _make_instruction(self) -> str:
        return self.INSTRUCTION_TEMPLATE.format(colour=COLOUR_NAMES[self._ints("colours")[0]])

    @property
    def target_cube(self):
        return self.cubes[self._active()[0]]

    @property
    def distractor_cubes(self) -> list:
        return [self.cubes[s] for s in self._active()[1:]]

    def scene_actors(self) -> list:
        return list(self.cubes)  # fixed order and count: parked slots included

    def evaluate(self) -> dict:
        cube = self.target_cube
        h = self.cube_half_sizes[self._active()[0]]
        lifted = cube.pose.p[:, 2] - h >= self.LIFT_HEIGHT
        grasped = self.agent.is_grasping(cube)
        return {"success": lifted & grasped, "is_lifted": lifted, "is_grasped": grasped}


@register_env("SA-StackColorCube-v1", max_episode_steps=MAX_EPISODE_STEPS)
class StackColorCubeEnv(TableTask):
    """Stack the cube of one colour on the cube of another, with a distractor cube.

    **Variations:** the colour of the cube to move (8). Per episode: the base and distractor
    colours, positions, yaws, slot roles.

    **Success:** the moved cube rests on the base cube (xy within the half diagonal + 5 mm, z
    within 5 mm), is static and released (ManiSkill ``StackCube`` criteria).
    """

    TASK_NAME = "stack_color_cube"
    NUM_VARIATIONS = len(COLOUR_NAMES)
    INSTRUCTION_TEMPLATE = "stack the {top} cube on top of the {base} cube"
    VARIATION_DOC = "colour of the cube to move (8); per episode base/distractor colours, placement, yaw"
    NUM_SLOTS = 3

    def _load_scene(self, options: dict) -> None:
        self._build_table()
        rng = self._batched_episode_rng[0]
        mo, ro = self.perturb.scale("mo", rng), self.perturb.scale("ro", rng)
        # Slot sizes are fixed at build time; with size perturbations every slot gets both
        # candidate sizes' roles by construction: slot 0 is scaled by mo, slot 1 by ro.
        self._slot_scale = [mo, ro, 1.0]
        self.cube_half_sizes = [CUBE_HALF * s for s in self._slot_scale]
        self.cubes = self._build_cubes("cube", self.cube_half_sizes)

    def _initialize_task(self, rng: np.random.RandomState, variation: int) -> None:
        self.table_scene.initialize(torch.arange(1))
        if self.perturb.needs_reconfigure:
            slots = [0, 1, 2]  # roles follow the perturbed sizes
            rng.permutation(self.NUM_SLOTS)
        else:
            slots = [int(s) for s in rng.permutation(self.NUM_SLOTS)]
        colours = self._draw_colours(rng, variation, 3)
        sampler = PlacementSampler(REGION_LOW, REGION_HIGH, rng)
        for slot in slots:
            h = self.cube_half_sizes[slot]
            xy = sampler.sample(radius=h * np.sqrt(2), min_gap=0.03)
            self._set_pose(self.cubes[slot], np.array([xy[0], xy[1], h]), yaw=rng.uniform(0, np.pi / 2))
        self._task_vars["slots"] = np.array(slots, dtype=np.float64)  # (top, base, distractor)
        self._task_vars["colours"] = np.array(colours, dtype=np.float64)

    def _apply_task_vars(self) -> None:
        self._colour_actors([self.cubes[s] for s in self._ints("slots")], self._ints("colours"))

    def _make_instruction(self) -> str:
        top, base = self._ints("colours")[:2]
        return self.INSTRUCTION_TEMPLATE.format(top=COLOUR_NAMES[top], base=COLOUR_NAMES[base])

    @property
    def cubeA(self):
        """The cube to move (ManiSkill ``StackCube`` naming, read by its solution)."""
        return self.cubes[self._ints("slots")[0]]

    @property
    def cubeB(self):
        """The base cube."""
        return self.cubes[self._ints("slots")[1]]

    @property
    def half_a(self) -> float:
        return self.cube_half_sizes[self._ints("slots")[0]]

    @property
    def half_b(self) -> float:
        return self.cube_half_sizes[self._ints("slots")[1]]

    def scene_actors(self) -> list:
        return list(self.cubes)

    def evaluate(self) -> dict:
        offset = self.cubeA.pose.p - self.cubeB.pose.p
        xy_ok = torch.linalg.norm(offset[..., :2], axis=1) <= self.half_b * np.sqrt(2) + 0.005
        z_ok = torch.abs(offset[..., 2] - (self.half_a + self.half_b)) <= 0.005
        on_top = xy_ok & z_ok
        static = self.cubeA.is_static(lin_thresh=1e-2, ang_thresh=0.5)
        grasped = self.agent.is_grasping(self.cubeA)
        return {"success": on_top & static & ~grasped, "is_cubeA_on_cubeB": on_top, "is_cubeA_grasped": grasped}
