"""Randomised RGB-D renders of a task suite for depth pretraining, cached once on disk.

**Seeds** (the layout of :mod:`spatialactor_core.seeds`). Expert-training scenes use only
*training* seeds: scene ``k`` of a task with ``V`` variations has variation ``v = k mod V``, slot
``i = k // V`` and seed ``100_000 * v + 1_000 * (i mod 100) + i // 100``, a seed of the demo
generator's own scheme (:func:`~spatialactor_core.seeds.expert_scene_seed`). Every such seed is
below ``EVAL_SEED_BASE = 10_000_000``, where evaluation seeds
(``episode_seed(s, e) = 10_000_000 + 100_000 s + e``) start; :func:`training_seeds` raises if one
were not. Held-out renders for benchmarks use :func:`heldout_seeds` (evaluation seeds).

**Randomisation** (per scene, from ``numpy.random.RandomState(seed)``; all deterministic):
object placements and variation come from the task's own episode RNG; the static cameras get a
Gaussian pose jitter (``CameraRig.pose_jitter``, metres, per episode); the ambient light and the
directional lights' colour are scaled; and after the capture at the reset pose, ``arm_poses - 1``
further captures follow with the Panda's joints moved to random configurations around the rest
pose (the render needs no physics step; the wrist camera follows the hand). Held-out renders use
the evaluation setting: no jitter, default light, reset pose.

**Cache.** One ``<task>.npz`` per task (``rgb (N,H,W,3) uint8``, ``depth_mm (N,H,W) int16``,
``intrinsics``, ``cam_to_world``, and per-image ``seed``, ``variation``, ``scene``, ``arm``,
``view``), each written atomically; ``manifest.json`` records the :class:`SceneConfig`. A rerun
skips tasks already rendered and refuses a cache of another configuration.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
from spatialactor_core.atomic import atomic_write, atomic_write_text
from spatialactor_core.seeds import episode_seed, expert_scene_seed

from .config import SceneConfig

__all__ = [
    "heldout_seeds",
    "load_cache",
    "render_cache",
    "render_task",
    "training_seeds",
]


def training_seeds(num_variations: int, scenes: int) -> list[tuple[int, int]]:
    """``(seed, variation)`` of scenes ``0..scenes-1`` (module docstring); all below ``EVAL_SEED_BASE``."""
    return [expert_scene_seed(k, num_variations) for k in range(scenes)]


def heldout_seeds(num_variations: int, scenes: int, eval_seed: int = 0) -> list[tuple[int, int]]:
    """``(seed, variation)`` of evaluation episodes ``0..scenes-1`` of evaluation seed ``eval_seed``."""
    return [(episode_seed(eval_seed, e), e % num_variations) for e in range(scenes)]


def _lights(env) -> tuple[Any, list]:
    import sapien

    sub = env.unwrapped.scene.sub_scenes[0]
    lights = []
    for entity in sub.entities:
        comp = entity.find_component_by_type(sapien.render.RenderDirectionalLightComponent)
        if comp is not None:
            lights.append((comp, np.asarray(comp.color, dtype=float)))
    return sub, lights


def render_task(task_id: str, cfg: SceneConfig, progress: Any = None) -> dict[str, np.ndarray]:
    """Render every scene of ``task_id`` under ``cfg``; returns the arrays of one cache file."""
    import torch

    from spatialactor_core.sim.demos import make_env
    from spatialactor_core.sim.observation import capture_raw, warm_renderer

    rig = {"views": list(cfg.views), "width": cfg.size, "height": cfg.size}
    if not cfg.heldout and cfg.pose_jitter > 0:
        rig["pose_jitter"] = cfg.pose_jitter
    env = make_env(task_id, camera_rig=rig)
    try:
        env.reset(seed=0)
        warm_renderer(env)
        base = env.unwrapped
        sub, lights = _lights(env)
        ambient0 = np.asarray(sub.ambient_light, dtype=float)
        robot = base.agent.robot
        low, high = (x.cpu().numpy() for x in robot.get_qlimits()[0].T)
        nvar = base.num_variations
        seeds = heldout_seeds(nvar, cfg.scenes) if cfg.heldout else training_seeds(nvar, cfg.scenes)
        out: dict[str, list] = {k: [] for k in ("rgb", "depth_mm", "intrinsics", "cam_to_world", "seed",
                                                "variation", "scene", "arm", "view")}  # fmt: skip
        for k, (seed, variation) in enumerate(seeds):
            env.reset(seed=seed, options={"variation": variation})
            rng = np.random.RandomState(seed % (2**32 - 1))
            if cfg.light_jitter and not cfg.heldout:
                sub.ambient_light = (ambient0 * rng.uniform(0.4, 1.8) * rng.uniform(0.85, 1.15, 3)).tolist()
                for comp, colour in lights:
                    comp.color = (colour * rng.uniform(0.3, 1.6) * rng.uniform(0.85, 1.15, 3)).tolist()
            else:
                sub.ambient_light = ambient0.tolist()
                for comp, colour in lights:
                    comp.color = colour.tolist()
            q0 = robot.get_qpos().clone()
            for a in range(cfg.arm_poses):
                if a > 0:
                    q = q0.clone()
                    arm = q0[0, :7].cpu().numpy() + rng.normal(0.0, cfg.arm_noise, 7)
                    q[0, :7] = torch.as_tensor(np.clip(arm, low[:7], high[:7]), dtype=q.dtype)
                    q[0, 7:9] = float(rng.uniform(0.0, 0.04))
                    robot.set_qpos(q)
                raw = capture_raw(env, tuple(cfg.views), gripper_open=True)
                for vi in range(len(cfg.views)):
                    out["rgb"].append(raw.rgb[vi])
                    out["depth_mm"].append(raw.depth_mm[vi])
                    out["intrinsics"].append(raw.intrinsics[vi])
                    out["cam_to_world"].append(raw.cam_to_base[vi])
                    for key, val in (("seed", seed), ("variation", variation), ("scene", k), ("arm", a), ("view", vi)):
                        out[key].append(val)
            robot.set_qpos(q0)
            if progress is not None:
                progress.update(1)
        return {k: np.stack(v) if k in ("rgb", "depth_mm", "intrinsics", "cam_to_world") else np.asarray(v, np.int64)
                for k, v in out.items()}  # fmt: skip
    finally:
        env.close()


def _atomic_savez(path: Path, arrays: dict[str, np.ndarray]) -> None:
    def write(tmp: Path) -> None:
        with tmp.open("wb") as f:  # a file object: np.savez would add ".npz" to a path
            np.savez_compressed(f, **arrays)

    atomic_write(path, write)


def render_cache(cache_dir: str | Path, cfg: SceneConfig, *, progress: bool = True) -> dict[str, Any]:
    """Render (or finish rendering) ``cfg`` into ``cache_dir``; returns the manifest.

    Raises:
        ValueError: the suite is unknown, or ``cache_dir`` holds renders of another configuration.
    """
    from spatialactor_core.suites import suite_task_ids
    from tqdm import tqdm

    tasks = suite_task_ids(cfg.suite)
    root = Path(cache_dir)
    root.mkdir(parents=True, exist_ok=True)
    mpath = root / "manifest.json"
    manifest = {"format": 1, "config": cfg.model_dump(mode="json"), "tasks": tasks}
    if mpath.exists():
        old = json.loads(mpath.read_text())
        if old.get("config") != manifest["config"]:
            raise ValueError(f"{root} holds renders of another configuration {old.get('config')}; use another cache")
    else:
        atomic_write_text(mpath, json.dumps(manifest, indent=1))
    for stale in root.glob(".*.npz.*.tmp"):  # a render killed while writing its file
        stale.unlink(missing_ok=True)
    todo = [t for t in tasks if not (root / f"{t}.npz").exists()]
    bar = tqdm(total=len(todo) * cfg.scenes, desc="render scenes", unit="scene", disable=not progress)
    for task in todo:
        _atomic_savez(root / f"{task}.npz", render_task(task, cfg, progress=bar))
    bar.close()
    return manifest


def load_cache(cache_dir: str | Path) -> dict[str, Any]:
    """All renders of a cache, concatenated over tasks, plus ``task (N,)`` indices and ``tasks`` names."""
    root = Path(cache_dir)
    manifest = json.loads((root / "manifest.json").read_text())
    parts: dict[str, list[np.ndarray]] = {}
    for ti, task in enumerate(manifest["tasks"]):
        with np.load(root / f"{task}.npz") as z:
            for k in z.files:
                parts.setdefault(k, []).append(z[k])
            parts.setdefault("task", []).append(np.full(len(z["seed"]), ti, np.int64))
    data: dict[str, Any] = {k: np.concatenate(v) for k, v in parts.items()}
    data["tasks"] = list(manifest["tasks"])
    data["manifest"] = manifest
    return data
