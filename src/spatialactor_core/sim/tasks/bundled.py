"""Tasks built on ManiSkill's bundled table-top tasks, with instructions and the camera rig.

``SA-LiftPegUpright-v1``, ``SA-PegInsertionSide-v1`` and ``SA-PlugCharger-v1`` subclass
ManiSkill's ``LiftPegUprightEnv``, ``PegInsertionSideEnv`` and ``PlugChargerEnv`` unchanged apart
from the mixin (their randomisation uses ManiSkill's seeded torch RNG; PegInsertionSide draws new
peg and hole sizes at every reset, reconfiguring the scene). Their variation is continuous
(placement, and sizes for PegInsertionSide), so each has a single discrete variation.
``SA-PlaceColorSphere-v1`` re-uses ``PlaceSphereEnv``'s bin and success test and adds a second,
differently coloured sphere.
"""

from __future__ import annotations

import numpy as np
import torch
from mani_skill.envs.tasks import LiftPegUprightEnv, PegInsertionSideEnv, PlaceSphereEnv, PlugChargerEnv
from mani_skill.utils.building import actors
from mani_skill.utils.registration import register_env

from ..palette import COLOUR_NAMES
from ..placement import PlacementSampler
from .base import MAX_EPISODE_STEPS, LanguageTaskMixin
from .table import TableTask

__all__ = ["LiftPegUprightTask", "PegInsertionSideTask", "PlaceColorSphereEnv", "PlugChargerTask"]


class _BundledMixin(LanguageTaskMixin):
    """Mixin for bundled tasks with one discrete variation and no extra task variables."""

    def __init__(self, *args, perturb=None, **kwargs) -> None:
        from ..perturb import PerturbSpec

        if PerturbSpec.coerce(perturb).needs_reconfigure:
            raise ValueError(f"{type(self).__name__} does not support size perturbations (mo_size/ro_size)")
        super().__init__(*args, perturb=perturb, **kwargs)

    def _initialize_task(self, rng: np.random.RandomState, variation: int) -> None:
        pass


@register_env("SA-LiftPegUpright-v1", max_episode_steps=MAX_EPISODE_STEPS)
class LiftPegUprightTask(_BundledMixin, LiftPegUprightEnv):
    """ManiSkill LiftPegUpright: lift a peg lying on the table and stand it upright."""

    TASK_NAME = "lift_peg_upright"
    INSTRUCTION_TEMPLATE = "lift the peg and stand it upright"
    GRIPPER_CLOSED = -0.6  # as ManiSkill's solution: a full squeeze lets the peg slip
    VARIATION_DOC = "continuous: peg position on the table"

    def scene_actors(self) -> list:
        return [self.peg]


@register_env("SA-PegInsertionSide-v1", max_episode_steps=MAX_EPISODE_STEPS)
class PegInsertionSideTask(_BundledMixin, PegInsertionSideEnv):
    """ManiSkill PegInsertionSide: insert a peg into the hole in the side of a box (~mm clearance)."""

    TASK_NAME = "peg_insertion_side"
    INSTRUCTION_TEMPLATE = "insert the peg into the hole on the side of the box"
    VARIATION_DOC = "continuous: peg length/radius, hole clearance, peg and box placement"

    def scene_actors(self) -> list:
        return [self.peg, self.box]


@register_env("SA-PlugCharger-v1", max_episode_steps=MAX_EPISODE_STEPS)
class PlugChargerTask(_BundledMixin, PlugChargerEnv):
    """ManiSkill PlugCharger: plug a charger into a wall receptacle (mm tolerance)."""

    TASK_NAME = "plug_charger"
    INSTRUCTION_TEMPLATE = "plug the charger into the receptacle"
    VARIATION_DOC = "continuous: charger and receptacle placement and orientation"

    def scene_actors(self) -> list:
        return [self.charger, self.receptacle]


@register_env("SA-PlaceColorSphere-v1", max_episode_steps=MAX_EPISODE_STEPS)
class PlaceColorSphereEnv(TableTask):
    """Place the sphere of the instructed colour into the bin (ManiSkill ``PlaceSphere`` bin).

    **Variations:** the sphere colour (8). Per episode: the other sphere's colour, sphere and bin
    positions, slot roles.

    **Success:** ManiSkill ``PlaceSphere``: the sphere rests on the bin floor (xy within 5 mm of
    the bin centre), static and released.
    """

    TASK_NAME = "place_color_sphere"
    NUM_VARIATIONS = len(COLOUR_NAMES)
    INSTRUCTION_TEMPLATE = "put the {colour} ball in the bin"
    VARIATION_DOC = "sphere colour (8); per episode other sphere colour, placement, slot roles"
    radius = PlaceSphereEnv.radius
    inner_side_half_len = PlaceSphereEnv.inner_side_half_len
    short_side_half_size = PlaceSphereEnv.short_side_half_size
    block_half_size = PlaceSphereEnv.block_half_size
    edge_block_half_size = PlaceSphereEnv.edge_block_half_size

    def __init__(self, *args, perturb=None, **kwargs) -> None:
        from ..perturb import PerturbSpec

        if PerturbSpec.coerce(perturb).needs_reconfigure:
            raise ValueError("SA-PlaceColorSphere-v1 does not support size perturbations (mo_size/ro_size)")
        super().__init__(*args, perturb=perturb, **kwargs)

    def _load_scene(self, options: dict) -> None:
        self._build_table()
        self.spheres = [
            actors.build_sphere(self.scene, radius=self.radius, color=[0.5, 0.5, 0.5, 1], name=f"sphere_{i}")
            for i in range(2)
        ]
        self.bin = PlaceSphereEnv._build_bin(self, self.radius)

    def _initialize_task(self, rng: np.random.RandomState, variation: int) -> None:
        self.table_scene.initialize(torch.arange(1))
        slots = [int(s) for s in rng.permutation(2)]
        colours = self._draw_colours(rng, variation, 2)
        bin_xy = np.array([rng.uniform(0.0, 0.1), rng.uniform(-0.1, 0.1)])
        self._set_pose(self.bin, np.array([bin_xy[0], bin_xy[1], self.block_half_size[0]]))
        sampler = PlacementSampler((-0.12, -0.15), (-0.04, 0.15), rng)
        sampler.add_obstacle(bin_xy, 0.05)
        for slot in slots:
            xy = sampler.sample(self.radius, min_gap=0.06)
            self._set_pose(self.spheres[slot], np.array([xy[0], xy[1], self.radius]))
        self._task_vars["slots"] = np.array(slots, dtype=np.float64)
        self._task_vars["colours"] = np.array(colours, dtype=np.float64)

    def _apply_task_vars(self) -> None:
        self._colour_actors([self.spheres[s] for s in self._ints("slots")], self._ints("colours"))

    def _make_instruction(self) -> str:
        return self.INSTRUCTION_TEMPLATE.format(colour=COLOUR_NAMES[self._ints("colours")[0]])

    @property
    def obj(self):
        """The sphere to place (ManiSkill ``PlaceSphere`` naming)."""
        return self.spheres[self._ints("slots")[0]]

    @property
    def distractor(self):
        return self.spheres[self._ints("slots")[1]]

    def scene_actors(self) -> list:
        return list(self.spheres)

    def evaluate(self) -> dict:
        return PlaceSphereEnv.evaluate(self)
