"""ManiSkill3 / SAPIEN simulation: language-conditioned tasks, demos, keyframes and evaluation.

Importing this package is cheap and does not import ManiSkill. The task suite registers its
environments with ManiSkill when :mod:`spatialactor_core.sim.tasks` is imported (ManiSkill's
registration mechanism); every other module imports ManiSkill lazily, inside functions.
"""

from __future__ import annotations

from ..suites import SUITES, suite_task_ids

__all__ = ["SUITES", "suite_task_ids"]
