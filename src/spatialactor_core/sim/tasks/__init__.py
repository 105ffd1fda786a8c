"""The language-conditioned ManiSkill task suite; importing this module registers the tasks.

Registration with ``mani_skill.utils.registration.register_env`` happens at import, which is
ManiSkill's mechanism; :mod:`spatialactor_core.sim` itself does not import this module.
"""

from __future__ import annotations

from .base import LanguageTaskMixin
from .bundled import LiftPegUprightTask, PegInsertionSideTask, PlaceColorSphereEnv, PlugChargerTask
from .cubes import PickColorCubeEnv, StackColorCubeEnv
from .push_pull import PullColorCubeEnv, PushCubeToTargetEnv

TASKS: dict[str, type] = {
    "SA-PickColorCube-v1": PickColorCubeEnv,
    "SA-StackColorCube-v1": StackColorCubeEnv,
    "SA-PushCubeToTarget-v1": PushCubeToTargetEnv,
    "SA-PullColorCube-v1": PullColorCubeEnv,
    "SA-PlaceColorSphere-v1": PlaceColorSphereEnv,
    "SA-LiftPegUpright-v1": LiftPegUprightTask,
    "SA-PegInsertionSide-v1": PegInsertionSideTask,
    "SA-PlugCharger-v1": PlugChargerTask,
}
"""Every registered task id of the suite, with its class."""

__all__ = [
    "TASKS",
    "LanguageTaskMixin",
    "LiftPegUprightTask",
    "PegInsertionSideTask",
    "PickColorCubeEnv",
    "PlaceColorSphereEnv",
    "PlugChargerTask",
    "PullColorCubeEnv",
    "PushCubeToTargetEnv",
    "StackColorCubeEnv",
]
