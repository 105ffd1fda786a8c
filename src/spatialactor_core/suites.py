"""Named task suites: lists of task ids, which :mod:`spatialactor_core.sim.tasks` registers.

A suite names the tasks a run trains on (``data.suite``) and is evaluated on (``eval.suite``), so the
names live below both the datasets and the simulation."""

from __future__ import annotations

__all__ = ["SUITES", "suite_task_ids"]

SUITES: dict[str, list[str]] = {
    "core": [
        "SA-PickColorCube-v1",
        "SA-StackColorCube-v1",
        "SA-PushCubeToTarget-v1",
        "SA-PullColorCube-v1",
        "SA-PlaceColorSphere-v1",
        "SA-LiftPegUpright-v1",
        "SA-PegInsertionSide-v1",
        "SA-PlugCharger-v1",
    ],
    "smoke": ["SA-PickColorCube-v1"],
}
# The core tasks whose demo keyframes replay successfully through the keyframe executor (the
# oracle's open-loop replay of PegInsertionSide and PlugCharger scores 0 %, docs/tasks.md).
SUITES["replayable"] = [t for t in SUITES["core"] if t not in ("SA-PegInsertionSide-v1", "SA-PlugCharger-v1")]
# The few-shot table's novel tasks (pick-and-place compositions); its pre-training uses the other six.
SUITES["fewshot_novel"] = ["SA-StackColorCube-v1", "SA-PlaceColorSphere-v1"]


def suite_task_ids(suite: str) -> list[str]:
    """Task ids of ``suite``, or of the single task when ``suite`` is a task id itself.

    Raises:
        ValueError: naming the known suites when ``suite`` is neither.
    """
    if suite in SUITES:
        return list(SUITES[suite])
    if suite.startswith("SA-"):
        return [suite]
    raise ValueError(f"unknown suite {suite!r}; known suites: {sorted(SUITES)} (or a task id 'SA-...-v1')")
