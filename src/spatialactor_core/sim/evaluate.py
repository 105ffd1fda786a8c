"""Closed-loop evaluation of keyframe policies on a task suite, resumable, with videos.

For every task of the suite, every seed ``s`` of ``seeds`` and episode ``e < episodes``, the env is
reset with seed :func:`~spatialactor_core.seeds.episode_seed` ``(s, e)`` (disjoint from demo seeds) and variation
``e mod num_variations`` (balanced coverage). Each keyframe step renders the camera rig,
optionally applies the evaluation depth noise, asks the policy for an action and executes it
with :class:`~.executor.KeyframeExecutor` (at most ``max_keyframes``). An episode succeeds if the
task's success holds at **any** env step (ManiSkill's ``success_once``); it ends at the first
success, a planning failure or the keyframe limit. Every episode record keeps its executed
keyframes (``actions``: pose, gripper and collision flags, and the executor's status), which
``spatialactor trace`` compares with the demonstration of the same scene (:mod:`.trace`).

Results go to ``<out_dir>/results.json``, rewritten atomically after every episode and keyed by
``task|seed|episode``: a killed evaluation resumes where it stopped, without duplicates, provided
it is re-run with the same configuration (otherwise it refuses, naming the differing field). The
scene is rebuilt at every reset (``exact``, the default, as for the demos), so a resumed
evaluation's episodes are those of an uninterrupted one, and the same on any number of processes. A
checkpoint policy is identified by its config hash and the sha256 of its weights
(:func:`checkpoint_identity`), not by its path: another checkpoint written to the same path is
refused, naming both, instead of merging two models' episodes into one table.
``results.md`` holds the table: per task, the mean and std over seeds of the per-seed success
rate, and per-variation success pooled over seeds.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from ..seeds import episode_seed
from ..suites import suite_task_ids
from .episode_store import atomic_write_json, read_json

__all__ = ["checkpoint_identity", "evaluate", "read_results", "summarize"]


def checkpoint_identity(checkpoint: str | Path) -> dict[str, str]:
    """What an evaluation of a checkpoint is keyed by: ``config_hash`` (of its resolved pipeline
    config) and ``weights_sha256`` (of its weights file, as its ``config.json`` records it; computed
    for checkpoints older than that record).

    Raises:
        WeightsError: the config or the weights file cannot be read (the path is named).
    """
    from ..checkpoints import CONFIG_FILE, WEIGHTS_FILE, file_sha256, read_checkpoint_config
    from ..checkpoints.integrity import recorded_sha256
    from ..errors import WeightsError

    directory = Path(checkpoint)
    _, config_hash = read_checkpoint_config(directory)
    digest = recorded_sha256(directory / CONFIG_FILE).get(WEIGHTS_FILE)
    if digest is None:
        try:
            digest = file_sha256(directory / WEIGHTS_FILE)
        except OSError as exc:
            raise WeightsError(f"{directory / WEIGHTS_FILE}: cannot read weights: {exc.strerror}") from None
    return {"config_hash": str(config_hash), "weights_sha256": str(digest)}


def _describe(name: Any, identity: Any) -> str:
    if not isinstance(identity, dict):
        return f"{name!r} (no checkpoint identity recorded)"
    return (f"{name!r} (config hash {identity.get('config_hash')}, weights sha256 "
            f"{str(identity.get('weights_sha256'))[:16]}...)")  # fmt: skip


def read_results(rpath: Path) -> dict[str, Any]:
    """A previous run's ``results.json``.

    Raises:
        ValueError: it is truncated, empty or not a results file; names it.
    """
    old = read_json(rpath, "delete it to evaluate from scratch, or use another --out")
    if not (isinstance(old.get("config"), dict) and isinstance(old.get("episodes"), dict)):
        raise ValueError(f"{rpath} is not an evaluation results file (no 'config' and 'episodes' objects); "
                         "delete it, or use another --out")  # fmt: skip
    return old


def _check_resumable(rpath: Path, old: dict[str, Any], config: dict[str, Any]) -> None:
    """Refuse to add this run's episodes to ``old`` (a previous run's results) unless both evaluate
    the same policy under the same settings (more episodes or seeds are allowed)."""
    was, now = old["config"].get("policy_id"), config["policy_id"]
    legacy = "policy_id" not in old["config"]  # written before identities were recorded: known by name only
    if not legacy and json.dumps(was, sort_keys=True) != json.dumps(now, sort_keys=True):
        raise ValueError(
            f"{rpath} holds episodes of {_describe(old['config'].get('policy'), was)}, but this run evaluates "
            f"{_describe(config['policy'], now)}: the two would be merged into one table; use another --out"
        )
    for k, v in config.items():
        if k in ("episodes", "seeds", "policy_id") or (k == "policy" and now is not None and not legacy):
            continue  # growing the evaluation is allowed; a checkpoint is known by its identity, not its path
        if json.dumps(old["config"].get(k)) != json.dumps(v):
            raise ValueError(f"{rpath} has config {k}={old['config'].get(k)!r}, this run has {v!r}; use another --out")


def _noise_fn(noise):
    if noise is None:
        return None
    from ..data.noise import NoiseSpec, apply_depth_noise

    spec = NoiseSpec.named(noise) if isinstance(noise, str) else noise
    return spec, apply_depth_noise


def _run_episode(env, executor, policy, task, seed, env_seed, ep, variation, env_kwargs, noise, max_keyframes, gen, frames,
                 exact):
    from .demos import reset_options
    from .observation import capture
    from .placement import PlacementError

    import torch

    if hasattr(policy, "prepare_episode"):
        policy.prepare_episode(task, env_seed, variation, env_kwargs)
    t0 = time.perf_counter()
    try:
        env.reset(seed=env_seed, options=reset_options(variation, exact))
    except PlacementError as e:  # a demo's seed may be skipped, an episode's not: it would change the average
        raise PlacementError(f"{task} evaluation seed {seed}, episode {ep} (scene seed {env_seed}, variation "
                             f"{variation}): the scene cannot be placed: {e}") from None  # fmt: skip
    executor.reset()
    instruction = env.unwrapped.instruction
    policy.reset(task, instruction)
    policy_s, status, k = 0.0, "keyframe_limit", 0
    faces0 = getattr(policy, "on_faces", 0)
    gripper_open = True
    actions: list[dict[str, Any]] = []
    if frames is not None:
        frames.append(env.unwrapped.render()[0].cpu().numpy())
    for k in range(max_keyframes):
        obs = capture(env, gripper_open=gripper_open)
        if noise is not None:
            spec, fn = noise
            obs = fn(obs, spec, generator=gen)
        tp = time.perf_counter()
        with torch.no_grad():
            action = policy.act(obs)
        policy_s += time.perf_counter() - tp
        res = executor.execute(action)
        actions.append(_action_record(action, res))
        gripper_open = bool(action.gripper_open[0])
        if env.success_once:
            status = "success"
            break
        if not res.ok:
            status = res.status
            break
    return {
        "task": task,
        "seed": seed,
        "episode": ep,
        "env_seed": env_seed,
        "variation": variation,
        "instruction": instruction,
        "success": bool(env.success_once),
        "status": status,
        "keyframes": k + 1,
        "steps": len(env.log) - 1,
        "seconds": time.perf_counter() - t0,
        "policy_seconds": policy_s,
        "predictions_on_box_faces": getattr(policy, "on_faces", 0) - faces0,
        "actions": actions,
    }


def _action_record(action, res) -> dict[str, Any]:
    """One executed keyframe as the episode record keeps it (robot-base frame, quaternion wxyz)."""
    return {
        "xyz": [round(float(x), 5) for x in action.xyz[0]],
        "quat": [round(float(q), 5) for q in action.quat[0]],
        "gripper_open": bool(action.gripper_open[0]),
        "ignore_collision": bool(action.ignore_collision[0]),
        "status": res.status,
        "planner": res.planner,
    }


def summarize(records: list[dict[str, Any]], seeds: list[int]) -> dict[str, Any]:
    """Per task: success per seed, mean/std over seeds, per-variation success; plus the suite mean."""
    tasks = sorted({r["task"] for r in records})
    out: dict[str, Any] = {"tasks": {}}
    for task in tasks:
        rs = [r for r in records if r["task"] == task]
        per_seed = {s: float(np.mean([r["success"] for r in rs if r["seed"] == s])) for s in seeds if any(r["seed"] == s for r in rs)}
        per_var: dict[int, float] = {}
        for v in sorted({r["variation"] for r in rs}):
            per_var[v] = float(np.mean([r["success"] for r in rs if r["variation"] == v]))
        vals = list(per_seed.values())
        out["tasks"][task] = {
            "episodes": len(rs),
            "per_seed": per_seed,
            "mean": float(np.mean(vals)),
            "std": float(np.std(vals)),
            "per_variation": per_var,
            "seconds_per_episode": float(np.median([r["seconds"] - r["policy_seconds"] for r in rs])),
            "predictions_on_box_faces": int(sum(r.get("predictions_on_box_faces", 0) for r in rs)),
        }
    if tasks:
        out["mean"] = float(np.mean([out["tasks"][t]["mean"] for t in tasks]))
        # suite success per seed (task-averaged), its spread over seeds, and the episode count
        per_seed = {
            s: float(np.mean([t["per_seed"][s] for t in out["tasks"].values() if s in t["per_seed"]]))
            for s in seeds
            if any(s in t["per_seed"] for t in out["tasks"].values())
        }
        out["per_seed"] = per_seed
        out["std"] = float(np.std(list(per_seed.values())))
        out["episodes"] = len(records)
    return out


def _markdown(summary: dict[str, Any], config: dict[str, Any]) -> str:
    lines = [
        f"# Evaluation: policy `{config['policy']}`, suite `{config['suite']}`",
        "",
        f"noise: {config['noise']}, perturb: {config['perturb']}, seeds: {config['seeds']}, "
        f"episodes per seed: {config['episodes']}, success = success at any step",
        "",
        "| task | success (mean ± std over seeds) | per seed | per variation | s/episode (excl. policy) |",
        "| --- | --- | --- | --- | --- |",
    ]
    for task, t in summary["tasks"].items():
        per_seed = ", ".join(f"{v:.2f}" for v in t["per_seed"].values())
        per_var = ", ".join(f"v{k}:{v:.2f}" for k, v in t["per_variation"].items())
        lines.append(f"| {task} | {100 * t['mean']:.1f} ± {100 * t['std']:.1f} | {per_seed} | {per_var} | {t['seconds_per_episode']:.2f} |")
    if "mean" in summary:
        lines.append(f"| **mean** | {100 * summary['mean']:.1f} | | | |")
    return "\n".join(lines) + "\n"


def evaluate(
    policy_factory: Callable[[], Any],
    suite: str,
    episodes: int = 25,
    seeds: list[int] | tuple[int, ...] = (0, 1, 2),
    noise: Any = None,
    perturb: str | dict | None = None,
    out_dir: str | Path | None = None,
    videos: int = 0,
    *,
    policy_name: str = "custom",
    policy_id: dict[str, str] | None = None,
    max_keyframes: int = 25,
    camera_rig: dict | None = None,
    progress: bool = True,
    stop_after: int | None = None,
    exact: bool = True,
) -> dict[str, Any]:
    """Evaluate a policy on ``suite``; returns the summary (also in ``results.json``/``.md``).

    Args:
        policy_factory: ``() -> policy`` (see :mod:`.policies`), called once per task.
        suite: suite name or task id.
        episodes: episodes per task and seed.
        seeds: evaluation seeds; mean and std are over these.
        noise: eval-time depth noise, a name (``light``/``middle``/``heavy``/sensor models) or a
            :class:`~spatialactor_core.data.noise.NoiseSpec`; None (or ``"none"``) for clean depth.
        perturb: a perturbation name of :data:`~.perturb.PERTURBATIONS` or a dict of fields.
        out_dir: where results, table and videos go (required: nothing is written to the working
            directory by default).
        videos: record mp4s of the first ``videos`` episodes of the first seed of every task.
        policy_name: recorded in the config (resuming requires the same name, unless ``policy_id``
            identifies the policy).
        policy_id: a checkpoint's :func:`checkpoint_identity`; resuming requires the same one.
        max_keyframes: keyframe steps per episode.
        camera_rig: camera rig fields.
        progress: tqdm progress bar.
        stop_after: stop after this many *new* episodes (tests of resuming).
        exact: rebuild the scene at every reset, so that an episode depends on its task, seed and
            index alone, not on the episodes the process ran before it: a resumed evaluation gives
            what an uninterrupted one gives (~0.2 s per episode). False keeps the scene between
            episodes (PhysX's hidden state then moves final poses by up to ~1 cm).

    Raises:
        ValueError: an unknown suite or task id, or an ``out_dir`` whose ``results.json`` is corrupt
            or holds another policy's or configuration's episodes; before any episode is run.
        ConfigError: ``out_dir`` is a file or not writable.
    """
    import torch
    from tqdm import tqdm

    from .demos import make_env
    from .executor import KeyframeExecutor
    from .perturb import PerturbSpec
    from .recording import StepLog

    from ..outdirs import check_output_dir
    from .demos import require_tasks

    if out_dir is None:
        raise TypeError("evaluate() needs out_dir: the directory its results, table and videos go to")
    task_ids = suite_task_ids(suite)
    require_tasks(task_ids, suite)
    out = check_output_dir(out_dir, "evaluation directory")
    seeds = [int(s) for s in seeds]
    noise = None if noise == "none" else noise  # as the configs' eval.noise spells clean depth
    noise_fn = _noise_fn(noise)
    PerturbSpec.coerce(perturb)  # validate early
    config = {
        "policy": policy_name,
        "policy_id": dict(policy_id) if policy_id is not None else None,
        "suite": suite,
        "episodes": episodes,
        "seeds": seeds,
        "noise": noise if isinstance(noise, (str, type(None))) else repr(noise),
        "perturb": perturb,
        "max_keyframes": max_keyframes,
        "camera_rig": camera_rig,
        "exact": exact,
    }
    rpath = out / "results.json"
    records: dict[str, dict[str, Any]] = {}
    if rpath.exists():
        old = read_results(rpath)
        _check_resumable(rpath, old, config)
        records = old["episodes"]
    out.mkdir(parents=True, exist_ok=True)
    todo = [(t, s, e) for t in task_ids for s in seeds for e in range(episodes) if f"{t}|{s}|{e}" not in records]
    bar = tqdm(total=len(todo), desc=f"eval {policy_name}", disable=not progress, unit="ep")
    new = 0
    env_kwargs: dict[str, Any] = {}
    if camera_rig is not None:
        env_kwargs["camera_rig"] = camera_rig
    if perturb is not None:
        env_kwargs["perturb"] = perturb
    for task in task_ids:
        task_todo = [(s, e) for t, s, e in todo if t == task]
        if not task_todo:
            continue
        env = StepLog(make_env(task, **env_kwargs))
        executor = KeyframeExecutor(env, max_keyframes=max_keyframes)
        policy = policy_factory()
        nvar = env.unwrapped.num_variations
        for seed, ep in task_todo:
            frames = [] if (ep < videos and seed == seeds[0]) else None
            if frames is not None:
                env.frame_hook = lambda e, fr=frames: fr.append(e.unwrapped.render()[0].cpu().numpy()) if len(e.log) % 3 == 0 else None
            gen = torch.Generator().manual_seed(episode_seed(seed, ep))
            rec = _run_episode(
                env, executor, policy, task, seed, episode_seed(seed, ep), ep, ep % nvar, env_kwargs, noise_fn, max_keyframes, gen, frames,
                exact,
            )
            env.frame_hook = None
            if frames:
                import imageio

                vdir = out / "videos"
                vdir.mkdir(exist_ok=True)
                imageio.mimwrite(vdir / f"{task}_s{seed}_e{ep:03d}_{'ok' if rec['success'] else 'fail'}.mp4", frames, fps=10)
            records[f"{task}|{seed}|{ep}"] = rec
            atomic_write_json(rpath, {"config": config, "episodes": records})
            bar.update(1)
            new += 1
            if stop_after is not None and new >= stop_after:
                break
        if hasattr(policy, "close"):
            policy.close()
        env.close()
        if stop_after is not None and new >= stop_after:
            break
    bar.close()
    summary = summarize(list(records.values()), seeds)
    atomic_write_json(rpath, {"config": config, "episodes": records, "summary": summary})
    (out / "results.md").write_text(_markdown(summary, config))
    return summary
