"""A table-top task base built from ManiSkill parts, for the suite's own colour tasks."""

from __future__ import annotations

from typing import Any

import numpy as np
import sapien
import torch
from mani_skill.envs.sapien_env import BaseEnv
from mani_skill.utils.building import actors
from mani_skill.utils.scene_builder.table import TableSceneBuilder
from mani_skill.utils.structs.pose import Pose

from ..palette import COLOUR_NAMES, colour_rgba
from .base import LanguageTaskMixin, set_actor_colour

__all__ = ["TableTask", "PARK_XY"]

PARK_XY = (3.0, 0.0)
"""Unused slots rest on the floor here, 3 m in front of the table: behind the front camera and outside
the shoulder cameras' fields of view (their colours keep the last episode's, so no camera may see them)."""


class TableTask(LanguageTaskMixin, BaseEnv):
    """ManiSkill table scene, Panda at ``x = -0.615``, slot-named objects, palette colours."""

    SUPPORTED_ROBOTS = ["panda"]
    SUPPORTED_REWARD_MODES = ["sparse", "none"]

    def __init__(self, *args: Any, robot_init_qpos_noise: float = 0.02, **kwargs: Any) -> None:
        self.robot_init_qpos_noise = robot_init_qpos_noise
        super().__init__(*args, **kwargs)

    def _build_table(self) -> None:
        self.table_scene = TableSceneBuilder(env=self, robot_init_qpos_noise=self.robot_init_qpos_noise)
        self.table_scene.build()

    def _build_cubes(self, prefix: str, half_sizes: list[float]) -> list:
        return [
            actors.build_cube(
                self.scene,
                half_size=h,
                color=[0.5, 0.5, 0.5, 1],
                name=f"{prefix}_{i}",
                initial_pose=sapien.Pose(p=[PARK_XY[0], PARK_XY[1] + 0.2 * i, h]),
            )
            for i, h in enumerate(half_sizes)
        ]

    def _set_pose(self, actor, xyz: np.ndarray, yaw: float = 0.0) -> None:
        q = [np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)]
        actor.set_pose(Pose.create_from_pq(p=torch.as_tensor(xyz, dtype=torch.float32)[None], q=torch.tensor([q])))

    def _park(self, actor, index: int, half_height: float) -> None:
        floor = -self.table_scene.table_height
        self._set_pose(actor, np.array([PARK_XY[0], PARK_XY[1] + 0.2 * index, floor + half_height]))

    def _colour_actors(self, actor_list: list, colour_ids: list[int]) -> None:
        for actor, cid in zip(actor_list, colour_ids):
            set_actor_colour(actor, colour_rgba(cid))

    @staticmethod
    def _draw_colours(rng: np.random.RandomState, first: int, n: int) -> list[int]:
        """``first`` followed by ``n - 1`` distinct other palette colours."""
        others = [c for c in range(len(COLOUR_NAMES)) if c != first]
        return [first, *[int(c) for c in rng.choice(others, size=n - 1, replace=False)]]

    def evaluate(self) -> dict:
        raise NotImplementedError

    def _get_obs_extra(self, info: dict) -> dict:
        return dict(tcp_pose=self.agent.tcp.pose.raw_pose)
