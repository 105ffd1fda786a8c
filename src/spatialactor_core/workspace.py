"""The workspace box: stated once, where the scene defines it, and converted to the policy's frame.

Observations and targets are in the **robot-base frame** (:mod:`spatialactor_core.sim.observation`).
The suite's scenes are ManiSkill table scenes: the table top is centred on the world origin and the
Panda root stands at :data:`ROBOT_BASE_IN_WORLD`, behind the table. The workspace is naturally
described over the table, in world coordinates (:data:`TABLE_WORKSPACE_WORLD`); every box the
policy uses is that box seen from the robot base (:func:`box_in_frame`). The default
``model.workspace_bounds`` is derived here, the simulation records the box of each episode's
actual robot placement in its metadata, and training refuses targets outside the configured box
(:func:`check_targets_inside`), so a scene with another robot placement cannot fall outside
silently.
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np
from jaxtyping import Float

from .errors import ConfigError

__all__ = [
    "DEFAULT_WORKSPACE_BOUNDS",
    "ROBOT_BASE_IN_WORLD",
    "TABLE_WORKSPACE_WORLD",
    "Bounds",
    "WorkspaceError",
    "box_in_frame",
    "check_targets_inside",
    "format_bounds",
    "on_faces",
]

Bounds = tuple[tuple[float, float, float], tuple[float, float, float]]
"""Axis-aligned ``(min xyz, max xyz)`` in metres."""

TABLE_WORKSPACE_WORLD: Bounds = ((-0.4, -0.5, -0.05), (0.4, 0.5, 0.6))
"""The space above the table that tasks use, in the world frame of the table scenes."""

ROBOT_BASE_IN_WORLD: tuple[float, float, float] = (-0.615, 0.0, 0.0)
"""Panda root position in ManiSkill's table scenes (``TableSceneBuilder``), unrotated."""


class WorkspaceError(ConfigError, ValueError):
    """Training targets lie outside the workspace box the policy searches, or are not finite."""


def box_in_frame(bounds: Bounds, frame_from_world: Float[np.ndarray, "4 4"]) -> Bounds:
    """The axis-aligned box containing ``bounds`` after the rigid transform ``frame_from_world``."""
    lo, hi = np.asarray(bounds[0], dtype=np.float64), np.asarray(bounds[1], dtype=np.float64)
    corners = np.array([[(lo, hi)[i][0], (lo, hi)[j][1], (lo, hi)[k][2]] for i in (0, 1) for j in (0, 1) for k in (0, 1)])
    moved = corners @ frame_from_world[:3, :3].T + frame_from_world[:3, 3]  # (8, 3)
    return _rounded(moved.min(axis=0)), _rounded(moved.max(axis=0))


def _rounded(v: np.ndarray) -> tuple[float, float, float]:
    x, y, z = (round(float(a), 6) + 0.0 for a in v)  # + 0.0 turns -0.0 into 0.0
    return x, y, z


def _base_from_world(base_xyz: tuple[float, float, float]) -> np.ndarray:
    t = np.eye(4)
    t[:3, 3] = -np.asarray(base_xyz, dtype=np.float64)
    return t


DEFAULT_WORKSPACE_BOUNDS: Bounds = box_in_frame(TABLE_WORKSPACE_WORLD, _base_from_world(ROBOT_BASE_IN_WORLD))
""":data:`TABLE_WORKSPACE_WORLD` in the robot-base frame: x 0.215 to 1.015, y -0.5 to 0.5, z -0.05 to 0.6."""


def format_bounds(bounds: Bounds) -> str:
    """``[[x0,y0,z0],[x1,y1,z1]]``: the form ``--set model.workspace_bounds=...`` accepts."""
    return "[" + ",".join("[" + ",".join(f"{v:g}" for v in corner) + "]" for corner in bounds) + "]"


def on_faces(xyz: Float[np.ndarray, "*B 3"], bounds: Bounds, tol: float = 1e-3) -> np.ndarray:
    """Whether each point lies on (within ``tol`` of) a face of the box or outside it."""
    lo, hi = np.asarray(bounds[0]), np.asarray(bounds[1])
    xyz = np.asarray(xyz, dtype=np.float64)
    return ((xyz <= lo + tol) | (xyz >= hi - tol)).any(axis=-1)


def check_targets_inside(
    targets: Iterable[tuple[str, Float[np.ndarray, "3"]]],
    bounds: Bounds,
    *,
    recorded: dict[str, Bounds] | None = None,
    field: str = "model.workspace_bounds",
) -> None:
    """Refuse keyframe targets outside ``bounds``; the error names each task at fault.

    Args:
        targets: ``(task, target xyz)`` of every keyframe, in the frame of ``bounds``.
        bounds: the box the policy lifts its heatmaps into.
        recorded: the box each task's episodes recorded for their robot placement, if known; the
            error then suggests it.
        field: the config field ``bounds`` came from, for the message.

    Raises:
        WorkspaceError: naming each task with targets outside, how many, their range, and the box.
    """
    lo, hi = np.asarray(bounds[0]), np.asarray(bounds[1])
    by_task: dict[str, list[np.ndarray]] = {}
    for task, xyz in targets:
        by_task.setdefault(task, []).append(np.asarray(xyz, dtype=np.float64))
    problems = []
    for task, pts in sorted(by_task.items()):
        arr = np.stack(pts)  # (N, 3)
        finite = np.isfinite(arr).all(axis=1)
        if not finite.all():
            problems.append(f"{task}: {int((~finite).sum())} of {len(arr)} keyframe targets are not finite")
            arr = arr[finite]
            if not len(arr):
                continue
        outside = ~((arr >= lo - 1e-6) & (arr <= hi + 1e-6)).all(axis=1)
        if not outside.any():
            continue
        span = ", ".join(f"{a} {arr[:, i].min():.3f} to {arr[:, i].max():.3f}" for i, a in enumerate("xyz"))
        line = f"{task}: {int(outside.sum())} of {len(arr)} keyframe targets lie outside (targets span {span} m)"
        if recorded and task in recorded:
            line += f"; its episodes record the workspace {format_bounds(recorded[task])} in the robot-base frame"
        problems.append(line)
    if problems:
        raise WorkspaceError(
            f"{field}={format_bounds(bounds)} (robot-base frame, metres) does not contain the training targets:\n  "
            + "\n  ".join(problems)
            + f"\nSet a box that contains them, e.g. --set {field}=<[[min xyz],[max xyz]]>."
        )
