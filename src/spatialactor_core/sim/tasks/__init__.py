"""The language-conditioned ManiSkill task suite; importing this module registers the tasks.

Registration with ``mani_skill.utils.registration.register_env`` happens at import, which is
ManiSkill's mechanism; :mod:`spatialactor_core.sim` itself does not import this module.
"""

from __future__ import annotations

from .base import LanguageTaskMixin
from .cubes import PickColorCubeEnv, StackColorCubeEnv

TASKS: dict[str, type] = {
    "SA-PickColorCube-v1": PickColorCubeEnv,
    "SA-StackColorCube-v1": StackColorCubeEnv,
}
"""Every registered task id of the suite, with its class."""

__all__ = ["TASKS", "LanguageTaskMixin", "PickColorCubeEnv", "StackColorCubeEnv"]
