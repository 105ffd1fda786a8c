"""Shared machinery of the language-conditioned tasks: variations, instructions, camera rig, state.

Every task of the suite mixes :class:`LanguageTaskMixin` into a ManiSkill ``BaseEnv`` subclass
(its own, or one of ManiSkill's bundled tasks). The mixin provides

* the camera rig of :mod:`spatialactor_core.sim.cameras` as the task's sensors;
* ``instruction``, ``variation_id`` and ``num_variations`` attributes (reach them through
  ``env.unwrapped``; gymnasium 1.x wrappers do not forward attributes), also returned in the reset
  info under ``"instruction"`` and ``"variation"``;
* a variation forced through ``reset(options={"variation": k})``; otherwise drawn from the episode
  RNG. The variation is always drawn first, so a forced variation that equals the drawn one gives
  the same episode as no forcing;
* task variables (slot assignment, colour ids, camera offsets) in ``get_state_dict()["task"]``, so
  a restored state renders with the right colours (colours are not part of ManiSkill's sim state);
* the ``perturb`` option (:mod:`spatialactor_core.sim.perturb`).

Actors are named by slot (``cube_0``, ``cube_1``, ...), never by role: which slot is the target
is re-drawn every episode, or the name and segmentation id would give the answer away.
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np
import sapien
import torch

from ..cameras import CameraRig
from ...seeds import camera_jitter_seed
from ...workspace import ROBOT_BASE_IN_WORLD
from ..perturb import PerturbSpec

__all__ = ["MAX_EPISODE_STEPS", "LanguageTaskMixin", "set_actor_colour"]

MAX_EPISODE_STEPS = 2000
"""Registered step limit; keyframe execution is bounded by the executor's keyframe limit instead."""

ROBOT_BASE = sapien.Pose(p=list(ROBOT_BASE_IN_WORLD))
"""Panda root pose in ManiSkill's table scenes (``TableSceneBuilder``); not the world origin."""


def set_actor_colour(actor, rgba: list[float]) -> None:
    """Set the base colour of every render part of ``actor`` (visible at the next render)."""
    for obj in actor._objs:
        body = obj.find_component_by_type(sapien.render.RenderBodyComponent)
        if body is None:
            continue
        for shape in body.render_shapes:
            for part in shape.parts:
                part.material.set_base_color(list(rgba))


class LanguageTaskMixin:
    """Mixin for a ManiSkill ``BaseEnv`` subclass; put it first in the bases.

    Subclasses set the class variables and implement :meth:`_initialize_task`,
    :meth:`_apply_task_vars` and :meth:`_make_instruction`.
    """

    TASK_NAME: ClassVar[str]
    """Short task name, e.g. ``"pick_color_cube"``."""
    NUM_VARIATIONS: ClassVar[int] = 1
    INSTRUCTION_TEMPLATE: ClassVar[str]
    VARIATION_DOC: ClassVar[str] = ""
    """Human-readable description of what varies (docs/tasks.md)."""
    GRIPPER_CLOSED: ClassVar[float] = -1.0
    """Gripper command used to close (the solution and the keyframe executor both use it)."""

    def __init__(
        self,
        *args: Any,
        robot_uids: str = "panda",
        camera_rig: CameraRig | dict[str, Any] | None = None,
        perturb: PerturbSpec | dict[str, Any] | str | None = None,
        **kwargs: Any,
    ) -> None:
        self.camera_rig = CameraRig.coerce(camera_rig)
        self.perturb = PerturbSpec.coerce(perturb)
        if self.perturb.camera_pose > 0:
            self.camera_rig = CameraRig(
                views=self.camera_rig.views,
                width=self.camera_rig.width,
                height=self.camera_rig.height,
                specs=self.camera_rig.specs,
                pose_jitter=self.perturb.camera_pose,
            )
        if self.perturb.needs_reconfigure and kwargs.get("reconfiguration_freq") is None:
            kwargs["reconfiguration_freq"] = 1
        self._task_vars: dict[str, np.ndarray] = {"variation": np.zeros(1)}
        self.instruction: str = ""
        super().__init__(*args, robot_uids=robot_uids, **kwargs)

    # ------------------------------------------------------------------ sensors
    @property
    def _default_sensor_configs(self):
        return self.camera_rig.camera_configs(self.agent)

    @property
    def _default_human_render_camera_configs(self):
        from mani_skill.sensors.camera import CameraConfig
        from mani_skill.utils import sapien_utils

        pose = sapien_utils.look_at([0.6, 0.55, 0.55], [-0.05, 0.0, 0.05])
        return CameraConfig("render_camera", pose, 256, 256, 1.0, 0.01, 10.0)

    def _load_agent(self, options: dict, *args: Any, **kwargs: Any) -> None:
        from mani_skill.envs.sapien_env import BaseEnv

        BaseEnv._load_agent(self, options, ROBOT_BASE)

    # ------------------------------------------------------------------ episodes
    @property
    def num_variations(self) -> int:
        return self.NUM_VARIATIONS

    @property
    def variation_id(self) -> int:
        return int(self._task_vars["variation"][0])

    def reset(self, seed: int | list[int] | None = None, options: dict | None = None):  # ManiSkill: one seed per sub-scene
        options = {} if options is None else options
        variation = options.get("variation")
        if variation is not None and (
            isinstance(variation, bool)
            or not isinstance(variation, (int, np.integer))
            or not 0 <= int(variation) < self.NUM_VARIATIONS
        ):
            raise ValueError(
                f"reset option 'variation' must be an int in [0, {self.NUM_VARIATIONS}) for "
                f"{type(self).__name__}, got {variation!r}"
            )
        obs, info = super().reset(seed=seed, options=options)
        info["instruction"] = self.instruction
        info["variation"] = self.variation_id
        return obs, info

    def _initialize_episode(self, env_idx: torch.Tensor, options: dict) -> None:
        super()._initialize_episode(env_idx, options)
        rng = self._batched_episode_rng[0]
        variation = int(rng.randint(self.NUM_VARIATIONS))
        if options.get("variation") is not None:
            variation = int(options["variation"])
        self._task_vars = {"variation": np.array([variation], dtype=np.float64)}
        with torch.device(self.device):
            self._initialize_task(rng, variation)
        if self.camera_rig.pose_jitter > 0:
            self._jitter_cameras()
        self._apply_all_task_vars()

    def _initialize_task(self, rng: np.random.RandomState, variation: int) -> None:
        """Place objects and draw task variables (into ``self._task_vars``) for ``variation``."""
        raise NotImplementedError

    def _apply_task_vars(self) -> None:
        """Apply ``self._task_vars`` to the scene (colours, role assignment)."""

    def _make_instruction(self) -> str:
        """The instruction of the current episode, from ``self._task_vars``."""
        return self.INSTRUCTION_TEMPLATE

    def _apply_all_task_vars(self) -> None:
        self._apply_task_vars()
        if "camera_poses" in self._task_vars:
            poses = self._task_vars["camera_poses"].reshape(-1, 7)
            static = [v for v in self.camera_rig.views if self.camera_rig.specs[v].mount_link is None]
            for name, raw in zip(static, poses):
                self._sensors[name].camera.set_local_pose(sapien.Pose(raw[:3], raw[3:]))
        self.instruction = self._make_instruction()

    def _jitter_cameras(self) -> None:
        # A separate stream, so that jitter does not change the layout of the episode.
        rng = np.random.RandomState(camera_jitter_seed(int(self._episode_seed[0])))
        raw = []
        for name in self.camera_rig.views:
            if self.camera_rig.specs[name].mount_link is None:
                pose = self.camera_rig.static_pose(name, rng)
                raw.append(np.concatenate([pose.p, pose.q]))
        self._task_vars["camera_poses"] = np.concatenate(raw)

    # ------------------------------------------------------------------ state
    def get_state_dict(self) -> dict:
        state = super().get_state_dict()
        state["task"] = {
            k: torch.as_tensor(v, dtype=torch.float64)[None] for k, v in self._task_vars.items()
        }
        return state

    def set_state_dict(self, state: dict, env_idx: torch.Tensor | None = None) -> None:
        state = dict(state)
        task = state.pop("task", None)
        super().set_state_dict(state, env_idx)
        if task is not None:
            self._task_vars = {
                k: np.asarray(v.cpu() if isinstance(v, torch.Tensor) else v, dtype=np.float64).reshape(-1)
                for k, v in task.items()
            }
            self._apply_all_task_vars()

    # ------------------------------------------------------------------ helpers
    def scene_actors(self) -> list:
        """Dynamic task objects, fixed order and number per env (keyframe contact rule, planner collisions)."""
        raise NotImplementedError

    def _ints(self, key: str) -> list[int]:
        return [int(x) for x in self._task_vars[key]]
