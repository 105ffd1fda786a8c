"""``spatialactor pretrain-expert``: render randomised training scenes, pretrain and save a depth expert.

Added to the command line through the ``spatialactor_add_commands`` hook (see :mod:`.plugin`);
everything heavy (torch, transformers, ManiSkill) is imported inside :func:`run_pretrain`.
"""

from __future__ import annotations

import argparse
import platform
import time
from pathlib import Path
from typing import Any

from pydantic import ValidationError
from spatialactor_core.errors import ConfigError
from spatialactor_core.registry import format_validation_error
from spatialactor_core.sensors import CAMERA_NAMES

from .config import SceneConfig, TrainConfig

__all__ = ["add_pretrain_command", "run_pretrain"]

ARCHITECTURES = {
    "depth_anything_v2": "transformers DepthAnythingForDepthEstimation, depth_anything_config('v2', variant), metric head",
    "zoedepth": "transformers ZoeDepthForDepthEstimation, zoedepth_config(variant), metric bins up to max_depth",
}
"""What each ``--kind`` trains, as the card says it."""

VAL_FRACTION = 0.05
"""Last scenes of every task (by scene index) held out for the card's validation metrics."""


def add_pretrain_command(subparsers: argparse._SubParsersAction) -> None:
    """The ``pretrain-expert`` subcommand and its options."""
    p = subparsers.add_parser(
        "pretrain-expert",
        help="Pretrain a depth expert (Depth-Anything-V2 or ZoeDepth architecture) on simulated RGB-D (training seeds only).",
        description="Render randomised scenes of a suite's training seeds (jittered cameras, light, arm poses) "
        "once into a cache, train DepthAnythingForDepthEstimation (or ZoeDepthForDepthEstimation, --kind "
        "zoedepth) from RGB to clean depth (scale-invariant log + gradient-matching loss) and save it with "
        "save_pretrained plus a card. Resumable.",
    )
    p.add_argument("--suite", required=True, help="suite name (core, smoke) or a task id SA-...-v1")
    p.add_argument("--out", required=True, type=Path, help="output directory (keep it outside git)")
    p.add_argument("--kind", default="depth_anything_v2", choices=["depth_anything_v2", "zoedepth"],
                   help="expert kind whose architecture is trained (default depth_anything_v2)")
    p.add_argument("--variant", default="tiny", choices=["tiny", "vits", "nk"],
                   help="backbone size (default tiny): tiny or vits (DINOv2) for depth_anything_v2, tiny or nk "
                   "(BEiT) for zoedepth")
    p.add_argument("--steps", type=int, default=3000, help="optimizer steps (default 3000)")
    p.add_argument("--scenes", type=int, default=100, help="scenes per task (default 100)")
    p.add_argument("--arm-poses", type=int, default=2, help="captures per scene: reset pose + random arm poses")
    p.add_argument("--views", default=",".join(CAMERA_NAMES), help="comma-separated cameras")
    p.add_argument("--size", type=int, default=128, help="render size in pixels (default 128)")
    p.add_argument("--pose-jitter", type=float, default=0.04, help="camera pose jitter std in metres")
    p.add_argument("--batch-size", type=int, default=8, help="images per step (default 8)")
    p.add_argument("--lr", type=float, default=5e-4, help="peak learning rate (default 5e-4)")
    p.add_argument("--seed", type=int, default=0, help="training seed (init and batches)")
    p.add_argument("--threads", type=int, default=1, help="torch CPU threads (default 1: on a shared 2-core "
                   "machine the tiny model ran 0.2-1.7 steps/s with 2 threads and ~10 with 1); 0 = torch default")
    p.add_argument("--cache", type=Path, default=None, help="render cache directory (default OUT/cache)")
    p.add_argument("--resume", action="store_true", help="continue an interrupted run in OUT")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    p.set_defaults(func=run_pretrain)


def _summary(history: list[dict[str, Any]], n: int = 50) -> dict[str, float]:
    if not history:
        return {}
    first, last = history[:n], history[-n:]
    return {
        f"loss_first_{len(first)}_steps": sum(h["loss"] for h in first) / len(first),
        f"loss_last_{len(last)}_steps": sum(h["loss"] for h in last) / len(last),
        "si_log_last": sum(h["si_log"] for h in last) / len(last),
        "grad_last": sum(h["grad"] for h in last) / len(last),
    }


def run_pretrain(args: argparse.Namespace) -> int:
    """Handler of ``spatialactor pretrain-expert``; returns the exit status.

    Raises:
        ConfigError: unknown suite or camera, bad sizes, an existing run without ``--resume``, or a
            cache / checkpoint of another configuration.
    """
    from spatialactor_core.suites import suite_task_ids

    try:
        tasks = suite_task_ids(args.suite)
    except ValueError as exc:
        raise ConfigError(str(exc)) from None
    from .pretrain import STATE_FILE, refuse_pickled_state

    try:
        cfg = TrainConfig(kind=args.kind, variant=args.variant, steps=args.steps, batch_size=args.batch_size, lr=args.lr,
                          seed=args.seed)  # fmt: skip
    except ValidationError as exc:
        raise ConfigError(f"pretrain-expert: {format_validation_error(exc)}") from None
    out: Path = args.out
    refuse_pickled_state(out)
    if not args.resume and ((out / STATE_FILE).exists() or (out / "expert_card.json").exists()):
        raise ConfigError(f"{out} already holds a pretraining run: pass --resume to continue it, or use another --out")
    views = tuple(v for v in args.views.split(",") if v)
    unknown = [v for v in views if v not in CAMERA_NAMES]
    if unknown or not views:
        raise ConfigError(f"--views {args.views!r}: unknown cameras {unknown}; known: {sorted(CAMERA_NAMES)}")
    try:
        scene_cfg = SceneConfig(suite=args.suite, scenes=args.scenes, arm_poses=args.arm_poses, views=views,
                                size=args.size, pose_jitter=args.pose_jitter)  # fmt: skip
    except ValidationError as exc:
        raise ConfigError(f"pretrain-expert: {format_validation_error(exc)}") from None
    return _run(args, tasks, cfg, scene_cfg)


def _run(args: argparse.Namespace, tasks: list[str], cfg: TrainConfig, scene_cfg: SceneConfig) -> int:
    import numpy as np
    import torch

    from .pretrain import train_expert, write_card
    from .scenes import load_cache, render_cache

    if args.threads > 0:
        torch.set_num_threads(args.threads)
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    cache = args.cache or out / "cache"
    t0 = time.perf_counter()
    try:
        render_cache(cache, scene_cfg, progress=not args.no_progress)
    except ValueError as exc:
        raise ConfigError(str(exc)) from None
    render_s = time.perf_counter() - t0
    data = load_cache(cache)
    rgb = torch.from_numpy(data["rgb"])  # (N, H, W, 3) uint8
    depth = torch.from_numpy(data["depth_mm"].astype(np.float32) / 1000.0).clamp_min_(0.0)  # (N, H, W) metres
    n_val = int(round(VAL_FRACTION * scene_cfg.scenes))
    is_val = torch.from_numpy(data["scene"] >= scene_cfg.scenes - n_val)
    train_index, val_index = (~is_val).nonzero()[:, 0], is_val.nonzero()[:, 0]
    print(f"renders: {len(rgb)} ({len(train_index)} train, {len(val_index)} validation) in {cache}")
    result = train_expert(rgb, depth, out, cfg, train_index=train_index, val_index=val_index,
                          resume=args.resume, progress=not args.no_progress)  # fmt: skip
    seeds = {t: sorted({int(s) for s, ti in zip(data["seed"], data["task"]) if ti == i}) for i, t in enumerate(tasks)}
    card = {
        "kind": cfg.kind,
        "variant": cfg.variant,
        "architecture": ARCHITECTURES[cfg.kind],
        "data": {
            **scene_cfg.model_dump(mode="json"),
            "tasks": tasks,
            "scenes_per_task": scene_cfg.scenes,
            "renders": int(len(rgb)),
            "train_renders": int(len(train_index)),
            "validation_renders": int(len(val_index)),
            "validation_rule": f"last {n_val} scenes (by scene index) of every task; still training seeds",
            "seeds_rule": "training seeds only: scene k -> variation v = k mod V, slot i = k // V, seed "
            "100000 v + 1000 (i mod 100) + i // 100 (demo seed scheme, seed0 = 0); all < 10,000,000 = "
            "EVAL_SEED_BASE, where evaluation seeds start",
            "seeds": seeds,
            "cache": str(cache),
            "render_seconds_this_run": round(render_s, 1),
        },
        "training": {**cfg.model_dump(), "loss": "si_log(variance_focus) + grad_weight * "
                     "gradient_matching (MiDaS, 4 scales, log residual)", "optimizer": "AdamW, warm-up + cosine"},
        "metrics": {"steps_done": result["step"], "train_seconds": round(result["seconds"], 1),
                    **_summary(result["history"]), "validation": result["val"]},
        "machine": {"cpu": _cpu_model(), "python": platform.python_version(), "torch": torch.__version__,
                    "threads": torch.get_num_threads()},
        "command": "spatialactor pretrain-expert " + " ".join(_argv(args)),
    }  # fmt: skip
    if not result["done"]:
        print(f"stopped at step {result['step']} of {cfg.steps}; rerun with --resume")
        return 1
    write_card(out, card)
    print(f"expert saved to {out} (step {result['step']}); validation: {result['val']}")
    return 0


def _argv(args: argparse.Namespace) -> list[str]:
    out = []
    for key in ("suite", "out", "kind", "variant", "steps", "scenes", "arm_poses", "views", "size", "pose_jitter",
                "batch_size", "lr", "seed", "threads"):  # fmt: skip
        out += [f"--{key.replace('_', '-')}", str(getattr(args, key))]
    return out


def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"
