"""``spatialactor trace``: an evaluation's episodes, keyframe by keyframe, against the demonstration
of the same scene.

An evaluation records, per episode, every keyframe it executed (``actions`` in ``results.json``,
robot-base frame). For each such episode the task's motion-planning solution is planned again in a
fresh env reset with the episode's seed, variation and perturbation (the scene the policy saw; no
camera is rendered) and its keyframes are compared index by index with the executed ones:
translation distance, rotation angle (the smaller of the two angles a parallel gripper and its
half turn about the approach axis make with the demonstrated one) and gripper state. The re-planned
scene is the evaluated one to within about a centimetre (the state a ManiSkill env resets to
depends slightly on what it ran before), well inside the tolerances.

An episode **leaves the demonstration** at the first keyframe that is further than the translation
tolerance from the demo's, further than the rotation tolerance, or has another gripper state; the
reason is the first of the three that holds. After that keyframe the scene differs from the demo's
and later comparisons mean little, so the summary counts, among failed episodes, where they left
and why: a first keyframe far from the demo's picks another object or place (for the colour tasks:
the wrong cube), a later one misses a grasp or a placement. A failed episode that never leaves the
demonstration ran out of keyframes after following all of it, or lost what it held.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

__all__ = ["compare_keyframes", "trace_evaluation", "trace_markdown"]

TRANSLATION_TOLERANCE = 0.05
"""Metres from the demo's keyframe beyond which an executed keyframe has left the demonstration."""
ROTATION_TOLERANCE_DEG = 45.0
"""Degrees (modulo the gripper's half turn) beyond which an executed keyframe has left it."""


def _gripper_angle_deg(q: ArrayLike, q_demo: ArrayLike) -> float:
    """Rotation angle between two TCP orientations (wxyz), modulo a half turn about the TCP's
    approach axis (``z``), under which a parallel gripper grasps the same way."""
    from transforms3d.quaternions import qmult

    q, q_demo = np.asarray(q, float), np.asarray(q_demo, float)
    q, q_demo = q / np.linalg.norm(q), q_demo / np.linalg.norm(q_demo)
    flipped = qmult(q, [0.0, 0.0, 0.0, 1.0])  # q followed by a half turn about its own z axis
    dots = [abs(float(np.dot(c, q_demo))) for c in (q, flipped)]
    return float(np.degrees(2 * np.arccos(np.clip(max(dots), 0.0, 1.0))))


def compare_keyframes(
    actions: list[dict[str, Any]],
    demo: list,
    translation_tolerance: float = TRANSLATION_TOLERANCE,
    rotation_tolerance_deg: float = ROTATION_TOLERANCE_DEG,
) -> dict[str, Any]:
    """Compare executed keyframes (an episode record's ``actions``) with the demo's keyframes.

    Args:
        actions: dicts with ``xyz`` (3,), ``quat`` (4,) wxyz, ``gripper_open``, ``status``.
        demo: :class:`~.keyframes.Keyframe` list of the same scene (robot-base frame).

    Returns:
        ``keyframes``: per compared index, ``translation_cm``, ``rotation_deg``, ``gripper_match``;
        ``left_at``: first index outside a tolerance (None: none was); ``reason``: ``translation``,
        ``rotation`` or ``gripper`` (the first that holds at ``left_at``), or None.
    """
    rows, left_at, reason = [], None, None
    for k, (a, kf) in enumerate(zip(actions, demo)):
        row = {
            "translation_cm": round(100 * float(np.linalg.norm(np.asarray(a["xyz"]) - kf.xyz)), 2),
            "rotation_deg": round(_gripper_angle_deg(a["quat"], kf.quat), 1),
            "gripper_match": bool(a["gripper_open"]) == bool(kf.gripper_open),
        }
        rows.append(row)
        if left_at is None:
            for name, outside in (("translation", row["translation_cm"] > 100 * translation_tolerance),
                                  ("rotation", row["rotation_deg"] > rotation_tolerance_deg),
                                  ("gripper", not row["gripper_match"])):  # fmt: skip
                if outside:
                    left_at, reason = k, name
                    break
    return {"keyframes": rows, "left_at": left_at, "reason": reason}


def trace_evaluation(
    results_dir: str | Path,
    *,
    translation_tolerance: float = TRANSLATION_TOLERANCE,
    rotation_tolerance_deg: float = ROTATION_TOLERANCE_DEG,
    limit: int | None = None,
    progress: bool = True,
) -> dict[str, Any]:
    """Trace the episodes of the evaluation in ``results_dir`` (its ``results.json``).

    Args:
        limit: trace only the first this many episodes (in the file's order).

    Returns:
        ``episodes`` (per episode: key, success, status, demo keyframe count, the comparison) and
        ``summary`` (see :func:`_summarize`).

    Raises:
        ValueError: the results file is missing, corrupt, or holds episodes without recorded
            keyframes (evaluated by an older version); names the file.
    """
    from tqdm import tqdm

    from .demos import make_env, plan_keyframes
    from .evaluate import read_results
    from .recording import StepLog

    rpath = Path(results_dir) / "results.json"
    if not rpath.is_file():
        raise ValueError(f"{rpath}: no evaluation results here (run `spatialactor eval --out {results_dir}` first)")
    results = read_results(rpath)
    records = results["episodes"]
    if not records:
        raise ValueError(f"{rpath}: no episodes recorded")
    items = list(records.items())[:limit]
    missing = [key for key, r in items if "actions" not in r]
    if missing:
        raise ValueError(
            f"{rpath}: {len(missing)} episode(s) without recorded keyframes (e.g. {missing[0]!r}), written by an "
            "older version; evaluate again into a new --out to trace them"
        )
    perturb = results["config"].get("perturb")
    kwargs = {} if perturb is None else {"perturb": perturb}
    envs: dict[str, Any] = {}
    traced = []
    try:
        for key, r in tqdm(items, desc="trace", unit="ep", disable=not progress):
            if r["task"] not in envs:
                envs[r["task"]] = StepLog(make_env(r["task"], **kwargs))
            demo = plan_keyframes(envs[r["task"]], int(r["env_seed"]), r["variation"])
            cmp = (compare_keyframes(r["actions"], demo, translation_tolerance, rotation_tolerance_deg)
                   if demo else {"keyframes": [], "left_at": None, "reason": None})  # fmt: skip
            traced.append({"key": key, "task": r["task"], "success": bool(r["success"]), "status": r["status"],
                           "executed": len(r["actions"]), "demo_keyframes": len(demo), **cmp})  # fmt: skip
    finally:
        for env in envs.values():
            env.close()
    return {
        "results": str(rpath),
        "tolerances": {"translation_cm": 100 * translation_tolerance, "rotation_deg": rotation_tolerance_deg},
        "episodes": traced,
        "summary": _summarize(traced),
    }


def _summarize(traced: list[dict[str, Any]]) -> dict[str, Any]:
    """Per task: episodes, successes, episodes without a demo; among failures, where they left the
    demonstration (``"k0"``, ``"k1"``, ... or ``"never"``) and why; median errors per keyframe index
    for successes and failures."""
    out: dict[str, Any] = {}
    for task in sorted({t["task"] for t in traced}):
        ts = [t for t in traced if t["task"] == task]
        failed = [t for t in ts if not t["success"] and t["demo_keyframes"]]
        left: dict[str, int] = {}
        for t in failed:
            where = "never" if t["left_at"] is None else f"k{t['left_at']} {t['reason']}"
            left[where] = left.get(where, 0) + 1
        medians = {}
        for label, group in (("success", [t for t in ts if t["success"]]), ("failure", failed)):
            depth = max((len(t["keyframes"]) for t in group), default=0)
            medians[label] = [
                {m: float(np.median([t["keyframes"][k][m] for t in group if len(t["keyframes"]) > k]))
                 for m in ("translation_cm", "rotation_deg")}
                for k in range(depth)
            ]  # fmt: skip
        out[task] = {
            "episodes": len(ts),
            "successes": sum(t["success"] for t in ts),
            "without_demo": sum(not t["demo_keyframes"] for t in ts),
            "failures_left_at": dict(sorted(left.items())),
            "median_error_per_keyframe": medians,
        }
    return out


def trace_markdown(trace: dict[str, Any]) -> str:
    """The summary as markdown: where failed episodes left the demonstration, and median errors."""
    tol = trace["tolerances"]
    lines = [
        f"# Trace of `{trace['results']}`",
        "",
        f"An episode leaves the demonstration of its scene at the first keyframe more than "
        f"{tol['translation_cm']:g} cm or {tol['rotation_deg']:g} deg (modulo the gripper's half turn) from the "
        "demo's, or with another gripper state.",
        "",
        "| task | episodes | successes | failures: left the demo at (keyframe, reason) | no demo |",
        "| --- | --- | --- | --- | --- |",
    ]
    for task, s in trace["summary"].items():
        left = ", ".join(f"{k}: {n}" for k, n in s["failures_left_at"].items()) or "-"
        lines.append(f"| {task} | {s['episodes']} | {s['successes']} | {left} | {s['without_demo']} |")
    lines += ["", "Median error against the demo's keyframe of the same index (translation cm / rotation deg):", "",
              "| task | episodes | " + " | ".join(f"k{k}" for k in range(4)) + " |",
              "| --- | --- | " + " | ".join("---" for _ in range(4)) + " |"]  # fmt: skip
    for task, s in trace["summary"].items():
        for label, rows in s["median_error_per_keyframe"].items():
            cells = [f"{r['translation_cm']:.1f} / {r['rotation_deg']:.0f}" for r in rows[:4]]
            cells += ["-"] * (4 - len(cells))
            lines.append(f"| {task} | {label} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"
