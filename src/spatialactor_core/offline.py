"""Keyframe prediction error on held-out demonstrations: the offline companion of the success rate.

Every keyframe of every held-out demo is predicted from its recorded observation (with the
evaluation's depth noise) and compared with the demonstrated target: translation error, rotation
error (geodesic angle) and gripper-state accuracy. A policy far from solving a task in closed loop
can already be nearer to or further from the demonstrated keyframes, so at budgets where every
success rate is zero these errors are what tells the rows of a table apart.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import torch
from jaxtyping import Float
from torch import Tensor

from .atomic import atomic_write_text
from .seeds import OFFLINE_SEED

__all__ = ["OFFLINE_METRICS", "keyframe_errors", "offline_eval_run", "quat_angle_deg", "task_mean_errors"]

# the suite-level metrics of :func:`keyframe_errors` (``first_within_5cm`` is absent from records
# made before it existed: readers treat it as optional)
OFFLINE_METRICS = ("trans_cm", "within_5cm", "rot_deg", "gripper_acc", "first_within_5cm")


def quat_angle_deg(q1: Float[Tensor, "B 4"], q2: Float[Tensor, "B 4"]) -> Float[Tensor, " B"]:
    """Geodesic angle between two unit quaternions (either sign), in degrees."""
    dot = (torch.nn.functional.normalize(q1, dim=-1) * torch.nn.functional.normalize(q2, dim=-1)).sum(-1).abs()
    return torch.rad2deg(2 * torch.acos(dot.clamp(max=1.0)))


@torch.no_grad()
def keyframe_errors(policy: Any, dataset: Any, noise: str | None, *, batch_size: int = 8, seed: int = OFFLINE_SEED) -> dict[str, Any]:
    """Per task and over the suite: mean translation error (cm), mean rotation error (degrees),
    gripper accuracy, the share of keyframes within 5 cm, and the share of demos whose *first*
    keyframe is within 5 cm (``first_within_5cm``). ``policy.predict(obs)`` gives the action;
    ``dataset`` is a :class:`~spatialactor_core.data.dataset.KeyframeDataset`.

    The first keyframe is predicted from the scene as the episode starts, the gripper away from
    every object; each later one from the scene with the gripper where the demo put it, usually at
    the object the instruction names. So the mean over all keyframes can look good while the policy
    reaches for the wrong object, which ends the episode in closed loop: ``first_within_5cm`` is the
    share of scenes in which it reaches for the right one."""
    from .data.dataset import collate
    from .data.noise import apply_depth_noise

    if len(dataset) == 0:
        raise ValueError("offline evaluation: the held-out dataset has no keyframes")
    gen = torch.Generator().manual_seed(seed)
    first = [k == 0 for _, _, k in dataset.keyframe_index()]
    rows: list[tuple[str, float, float, bool, bool]] = []  # task, translation (m), rotation (deg), gripper right, first
    for start in range(0, len(dataset), batch_size):
        obs, tgt = collate([dataset[i] for i in range(start, min(start + batch_size, len(dataset)))])
        if noise is not None and noise != "none":
            obs = apply_depth_noise(obs, noise, gen)
        action = policy.predict(obs)
        trans = (action.xyz.cpu() - tgt["xyz"]).norm(dim=-1)
        rot = quat_angle_deg(action.quat.cpu(), tgt["quat"])
        grip = action.gripper_open.cpu().bool() == tgt["gripper_open"]
        rows += [(t, float(a), float(b), bool(c), f)
                 for t, a, b, c, f in zip(tgt["task"], trans, rot, grip, first[start : start + len(trans)], strict=True)]  # fmt: skip
    tasks: dict[str, dict[str, float]] = {}
    for task in sorted({r[0] for r in rows}):
        mine = [r for r in rows if r[0] == task]
        tasks[task] = {
            "keyframes": len(mine),
            "trans_cm": 100 * float(np.mean([r[1] for r in mine])),
            "within_5cm": float(np.mean([r[1] <= 0.05 for r in mine])),
            "rot_deg": float(np.mean([r[2] for r in mine])),
            "gripper_acc": float(np.mean([r[3] for r in mine])),
            "first_within_5cm": float(np.mean([r[1] <= 0.05 for r in mine if r[4]])),
        }
    suite = {k: float(np.mean([t[k] for t in tasks.values()])) for k in OFFLINE_METRICS}
    return {"noise": noise or "none", "keyframes": len(rows), "tasks": tasks, **suite}


def offline_eval_run(checkpoint: Path, run_dir: Path, data_dir: Path, noise: str, catalog: Any) -> dict[str, Any]:
    """:func:`keyframe_errors` of a checkpoint on ``data_dir``, cached in ``<run_dir>/offline-<noise>.json``
    (keyed by checkpoint and dataset, so a re-run re-uses it and a new checkpoint recomputes it)."""
    from .checkpoints import load_policy
    from .data.dataset import KeyframeDataset

    out = Path(run_dir) / f"offline-{noise}.json"
    key = {"checkpoint": Path(checkpoint).name, "data": str(Path(data_dir).resolve())}
    if out.is_file():
        cached = json.loads(out.read_text())
        if cached.get("key") == key and all(k in cached for k in OFFLINE_METRICS):  # older caches lack metrics
            return cached
    policy = load_policy(checkpoint, catalog.components, catalog.resolve_weights)
    dataset = KeyframeDataset(data_dir, views=policy.config.model.views)  # the cameras it was trained on
    result = {"key": key, **keyframe_errors(policy, dataset, None if noise == "none" else noise)}
    atomic_write_text(out, json.dumps(result, indent=2, sort_keys=True))
    return result


def task_mean_errors(train: Any, heldout: Any) -> dict[str, Any]:
    """The reference a learned policy has to beat: predict, for every held-out keyframe, the mean
    target position of its task's training keyframes (it knows the task, not the scene). Returns
    the suite's mean translation error (cm), share within 5 cm and share of first keyframes within
    5 cm, per task and averaged."""
    def targets(dataset: Any) -> dict[str, list[np.ndarray]]:
        out: dict[str, list[np.ndarray]] = {}
        for task, xyz in dataset.target_positions():
            out.setdefault(task, []).append(xyz)
        return out

    train_xyz, held_xyz = targets(train), targets(heldout)
    missing = sorted(set(held_xyz) - set(train_xyz))
    if missing:
        raise ValueError(f"task-mean reference: no training keyframes of {', '.join(missing)}")
    first: dict[str, list[bool]] = {}  # per task, in target_positions' (item) order
    for task, _, k in heldout.keyframe_index():
        first.setdefault(task, []).append(k == 0)
    tasks = {}
    for task, xyz in sorted(held_xyz.items()):
        err = np.linalg.norm(np.stack(xyz) - np.mean(train_xyz[task], axis=0), axis=-1)
        near = err <= 0.05
        tasks[task] = {"keyframes": len(xyz), "trans_cm": 100 * float(err.mean()), "within_5cm": float(near.mean()),
                       "first_within_5cm": float(near[np.asarray(first[task])].mean())}  # fmt: skip
    suite = {k: float(np.mean([t[k] for t in tasks.values()])) for k in ("trans_cm", "within_5cm", "first_within_5cm")}
    return {"tasks": tasks, **suite}
