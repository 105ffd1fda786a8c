"""Learning curves: keyframe errors on the training and held-out demos, beside the task-mean
reference, and closed-loop success, at several points of one training run per variant.

Held-out errors and success, not the training loss, decide the budgets (demos per variation,
augmentation, steps). Every variant trains on the same demos with the same steps and seed; the
default variants compare the paper's SE(3) augmentation (translation and yaw), translation only,
and none.

    .venv/bin/python benchmarks/learning.py --suite smoke --per-variation 16 --steps 800 \\
        --milestones 200 400 600 800 --episodes 10 --out benchmarks/results/learning

Resumable: runs, checkpoints and evaluations are re-used from ``--runs``.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

VARIANTS: dict[str, list[str]] = {
    "translation + yaw": ["train.aug_translation=0.125", "train.aug_yaw_deg=45"],  # the paper's
    "translation only": ["train.aug_translation=0.125", "train.aug_yaw_deg=0"],
    "none": ["train.aug_translation=0", "train.aug_yaw_deg=0"],
    # the tiny preset trains its randomly initialised text tower; frozen, as RVT-2 freezes CLIP's
    "translation only, text tower frozen": [
        "train.aug_translation=0.125", "train.aug_yaw_deg=0", "pipeline.semantic.freeze_text=true"
    ],
    "virtual views, translation + yaw": [
        "model.virtual_views={stages: 1}", "train.aug_translation=0.125", "train.aug_yaw_deg=45"
    ],
    "virtual two-stage, translation + yaw": [
        "model.virtual_views={stages: 2}", "train.aug_translation=0.125", "train.aug_yaw_deg=45"
    ],
    # the second stage's training centre jittered by 3 cm (the default before RVT-2's 5 cm)
    "virtual two-stage, translation + yaw, jitter 3 cm": [
        "model.virtual_views={stages: 2, jitter: 0.03}", "train.aug_translation=0.125", "train.aug_yaw_deg=45"
    ],
    # the proprio's TCP pose moved with the scene (train.aug_moves_tcp), against the variants above
    "translation only, TCP moved": ["train.aug_translation=0.125", "train.aug_yaw_deg=0", "train.aug_moves_tcp=true"],
    "virtual two-stage, translation + yaw, TCP moved": [
        "model.virtual_views={stages: 2}", "train.aug_translation=0.125", "train.aug_yaw_deg=45",
        "train.aug_moves_tcp=true",
    ],
}
"""SE(3) augmentation and view variants. With real cameras a world-frame yaw changes the rotation
target but not the images, so the image content no longer determines the label; virtual views
render the moved cloud again (``spatialactor_core.render``)."""


def curve(cat: Any, name: str, sets: list[str], args: argparse.Namespace, data: Path, heldout: Path) -> list[dict[str, Any]]:
    """Train one variant and evaluate it at every milestone."""
    from spatialactor_core.checkpoints import load_policy
    from spatialactor_core.data.dataset import KeyframeDataset
    from spatialactor_core.experiments import evaluate_run
    from spatialactor_core.offline import keyframe_errors
    from spatialactor_core.training.trainer import train

    resolved = cat.resolve(args.entry, preset=args.preset, sets=[*_budget(args), *sets])
    t0 = time.monotonic()
    result = train(cat, resolved, data_dir=data, runs_dir=args.runs, resume=True, milestones=tuple(args.milestones))
    train_seconds = time.monotonic() - t0
    train_set = KeyframeDataset.for_data(data, resolved.config.data)
    held_set = KeyframeDataset(heldout)
    points = []
    for step in args.milestones:
        ckpt = result.run_dir / "checkpoints" / f"step-{step:07d}"
        if not ckpt.is_dir():
            raise SystemExit(f"{ckpt} is missing: the run was trained without this milestone; remove {result.run_dir}")
        policy = load_policy(ckpt, cat.components, cat.resolve_weights)
        success = evaluate_run(cat, resolved, ckpt, result.run_dir / "curve" / ckpt.name, "none")
        points.append({
            "variant": name, "step": step, "train": keyframe_errors(policy, train_set, None),
            "heldout": keyframe_errors(policy, held_set, None), "success": success["mean"],
            "episodes": success["episodes"], "run_dir": str(result.run_dir), "config_hash": resolved.hash,
        })  # fmt: skip
        print(f"{name} step {step}: train {points[-1]['train']['trans_cm']:.1f} cm, held-out "
              f"{points[-1]['heldout']['trans_cm']:.1f} cm / {points[-1]['heldout']['rot_deg']:.0f} deg, "
              f"success {100 * success['mean']:.0f} %", flush=True)  # fmt: skip
    if not result.reused:
        points[-1]["train_seconds"] = train_seconds
    return points


def _budget(args: argparse.Namespace) -> list[str]:
    return [f"data.suite={args.suite}", f"data.demos_per_task={args.demos_per_task}", f"train.steps={args.steps}",
            f"train.checkpoint_every={args.milestones[0]}", f"train.seed={args.seed}", f"eval.suite={args.suite}",
            f"eval.episodes={args.episodes}", "eval.seeds=[0]", *args.set]  # fmt: skip


def table(points: list[dict[str, Any]], reference: dict[str, Any]) -> str:
    lines = [
        "| variant | step | train trans (cm) | train rot (deg) | held-out trans (cm) | held-out within 5 cm | "
        "held-out rot (deg) | held-out gripper | success | episodes |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for p in points:
        tr, ho = p["train"], p["heldout"]
        lines.append(
            f"| {p['variant']} | {p['step']} | {tr['trans_cm']:.1f} | {tr['rot_deg']:.0f} | {ho['trans_cm']:.1f} | "
            f"{100 * ho['within_5cm']:.0f} % | {ho['rot_deg']:.0f} | {100 * ho['gripper_acc']:.0f} % | "
            f"{100 * p['success']:.0f} % | {p['episodes']} |"
        )
    lines.append(
        f"| task-mean reference | - | - | - | {reference['trans_cm']:.1f} | {100 * reference['within_5cm']:.0f} % | - | - | - | - |"
    )
    return "\n".join(lines)


def plot(points: list[dict[str, Any]], reference: dict[str, Any], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(12, 3.4))
    for variant in dict.fromkeys(p["variant"] for p in points):
        mine = [p for p in points if p["variant"] == variant]
        steps = [p["step"] for p in mine]
        (line,) = axes[0].plot(steps, [p["heldout"]["trans_cm"] for p in mine], marker="o", label=f"{variant}, held-out")
        axes[0].plot(steps, [p["train"]["trans_cm"] for p in mine], ls="--", color=line.get_color(), label=f"{variant}, train")
        axes[1].plot(steps, [p["heldout"]["rot_deg"] for p in mine], marker="o", color=line.get_color())
        axes[1].plot(steps, [p["train"]["rot_deg"] for p in mine], ls="--", color=line.get_color())
        axes[2].plot(steps, [100 * p["success"] for p in mine], marker="o", color=line.get_color(), label=variant)
    axes[0].axhline(reference["trans_cm"], color="grey", ls=":", label="task-mean reference (held-out)")
    axes[0].set(xlabel="step", ylabel="translation error (cm)", yscale="log", title="keyframe translation")
    axes[1].set(xlabel="step", ylabel="rotation error (deg)", title="keyframe rotation")
    axes[2].set(xlabel="step", ylabel="success (%)", ylim=(0, 100), title="closed-loop success")
    axes[0].legend(fontsize=7)
    axes[2].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--entry", default="spatialactor")
    p.add_argument("--preset", default="tiny")
    p.add_argument("--suite", default="smoke")
    p.add_argument("--per-variation", type=int, default=16, help="Training demos per variation.")
    p.add_argument("--demos-per-task", type=int, default=None, help="Default: all the training demos.")
    p.add_argument("--min-per-task", type=int, default=None,
                   help="Generate at least this many training demos per task (tasks with few variations get more).")
    p.add_argument("--heldout-per-variation", type=int, default=2)
    p.add_argument("--steps", type=int, default=800)
    p.add_argument("--milestones", type=int, nargs="+", default=[200, 400, 600, 800])
    p.add_argument("--episodes", type=int, default=10, help="Closed-loop episodes per task at each milestone.")
    p.add_argument("--seed", type=int, default=0, help="Training seed.")
    p.add_argument("--variants", nargs="+", default=list(VARIANTS), choices=list(VARIANTS))
    p.add_argument("--set", action="append", default=[], help="Extra PATH=VALUE for every variant.")
    p.add_argument("--data-root", type=Path, default=Path("data"))
    p.add_argument("--runs", type=Path, default=Path("runs/learning"))
    p.add_argument("--out", type=Path, default=Path("benchmarks/results/learning"))
    p.add_argument("--workers", type=int, default=1)
    args = p.parse_args(argv)
    if sorted(args.milestones) != args.milestones or args.milestones[-1] != args.steps:
        p.error("--milestones must be increasing and end at --steps")

    from spatialactor_core import Catalog
    from spatialactor_core.data.dataset import KeyframeDataset
    from spatialactor_core.experiments import ensure_demos
    from spatialactor_core.experiments.report import command_line, write_report
    from spatialactor_core.experiments.report import machine as _machine
    from spatialactor_core.offline import task_mean_errors
    from spatialactor_core.suites import suite_task_ids

    cat = Catalog.discover()
    data = ensure_demos(args.suite, args.per_variation, args.data_root, args.workers, min_per_task=args.min_per_task)
    heldout = ensure_demos(args.suite, args.heldout_per_variation, args.data_root, args.workers, heldout=True)
    if args.demos_per_task is None:
        counts = json.loads((data / "index.json").read_text())["episodes"]
        args.demos_per_task = max(1, len(counts) // len(suite_task_ids(args.suite)))
    points = [pt for name in args.variants for pt in curve(cat, name, VARIANTS[name], args, data, heldout)]
    resolved = cat.resolve(args.entry, preset=args.preset, sets=_budget(args))
    reference = task_mean_errors(KeyframeDataset.for_data(data, resolved.config.data), KeyframeDataset(heldout))
    command = command_line("benchmarks/learning.py", argv)
    report = {"command": command, "machine": _machine(), "entry": args.entry, "preset": args.preset,
              "suite": args.suite, "training_demos": str(data), "heldout_demos": str(heldout),
              "task_mean_reference": reference, "points": points}  # fmt: skip
    md = (
        f"# Learning curves: {args.entry} ({args.preset}) on {args.suite}\n\n"
        f"`{command}` on {report['machine']}. Training demos: {args.demos_per_task} per task; held-out demos: "
        f"{args.heldout_per_variation} per variation from seeds no training demo or evaluation episode uses; "
        f"success over {points[0]['episodes']} closed-loop episodes at each step.\n\n"
        + table(points, reference) + "\n"
    )
    write_report(args.out, report, md)
    plot(points, reference, args.out.with_suffix(".png"))
    print(md)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
