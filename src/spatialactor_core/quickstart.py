"""``spatialactor quickstart``: README's main job, end to end on the embedded default.

Generates a small demonstration set locally with the motion planner, trains the tiny preset of
``spatialactor`` briefly on the CPU, evaluates it against the random policy in ManiSkill, prints
the table, writes it (with a plot) under the output directory and logs it to the local mlflow
store.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import time
from concurrent.futures import ProcessPoolExecutor
from functools import partial
from pathlib import Path
from typing import Any

from .catalog import Catalog
from .cli_args import catalog_from_args
from .hookspecs import hookimpl

__all__ = ["cmd_quickstart", "run_quickstart", "spatialactor_add_commands"]

ENTRY = "spatialactor"
# The quickstart's image size, below the tiny preset's 128 px: on 2 idle cores (AMD EPYC) 96 px ran
# the whole quickstart in 11 minutes (a training step ~0.6 s) against 16.6 for 128 px (~1.1 s), and
# scored 75 % of 40 episodes against 72.5 % (benchmarks/results/quickstart_data.md). The cpu-scale
# tables keep 128 px.
IMAGE_SIZE = 96


def run_quickstart(
    out: Path,
    *,
    suite: str = "smoke",
    per_variation: int = 32,
    steps: int = 600,
    image_size: int = IMAGE_SIZE,
    episodes: int = 20,
    seeds: tuple[int, ...] = (0,),
    workers: int = 2,
    sets: tuple[str, ...] = (),
    catalog: Catalog | None = None,
) -> dict[str, Any]:
    """Run demos -> train -> evaluate (learned and random); return the summary table rows.

    ``image_size`` is the model's (and the demos') image side in pixels. ``sets`` are ``path=value``
    overrides of the entry's config (``--set``), applied after the quickstart's own; the demos are
    rendered with the resolved model's cameras and image size.
    """
    from .policy_io import LearnedPolicy, camera_rig_for, camera_rig_of
    from .sim.demos import generate_demos
    from .sim.evaluate import checkpoint_identity, evaluate
    from .tracking import Tracker, default_tracking_uri
    from .training.trainer import train

    cat = catalog or Catalog.discover()
    out = Path(out)
    resolved = _checked_arguments(cat, out, suite, per_variation, steps, episodes, seeds, workers,
                                  (f"model.image_size={image_size}", *sets))
    rig = camera_rig_for(resolved.config.pipeline.model)  # the demos are rendered as the model sees
    t0 = time.monotonic()
    print(f"[1/3] demonstrations: suite {suite!r}, {per_variation} per variation -> {out / 'demos'}")
    demos = generate_demos(suite, per_variation, out / "demos", workers=workers, camera_rig=rig)
    print(f"      {demos['episodes']} episodes on disk ({demos['failed_attempts']} failed attempts this run)")

    print(f"[2/3] training {ENTRY} (preset tiny, {resolved.config.pipeline.model.image_size} px, {resolved.hash}) "
          f"for {steps} steps")
    result = train(cat, resolved, data_dir=out / "demos", runs_dir=out / "runs", resume=True)
    first, last = result.losses[0]["total"], result.losses[-1]["total"]
    print(f"      loss {first:.3f} -> {last:.3f}; checkpoint {result.checkpoint}")

    print(f"[3/3] evaluating on {suite!r}: {episodes} episodes x seeds {list(seeds)}")
    def learned() -> LearnedPolicy:
        return LearnedPolicy.load(result.checkpoint, cat, device="cpu")

    # the random policy's episodes run in a second process meanwhile (each evaluation is serial, so
    # its episodes are those of a run alone)
    with ProcessPoolExecutor(max_workers=1, mp_context=multiprocessing.get_context("spawn")) as pool:
        baseline = pool.submit(_evaluate_random, suite, episodes, seeds, out / "eval" / "random")
        trained = evaluate(learned, suite, episodes, seeds, out_dir=out / "eval" / "learned",
                           policy_name=f"checkpoint:{result.checkpoint}", videos=1,
                           policy_id=checkpoint_identity(result.checkpoint),
                           camera_rig=camera_rig_of(result.checkpoint))  # fmt: skip
        summaries = {"spatialactor (tiny, trained)": trained, "random": baseline.result()}
    table = _table(summaries)
    (out / "results.md").write_text(table + "\n")
    (out / "results.json").write_text(json.dumps(summaries, indent=2, sort_keys=True))
    _plot(summaries, out / "results.png")
    tracker = Tracker(
        experiment="spatialactor", run_name="quickstart", tracking_uri=default_tracking_uri(out / "runs"),
        tags={"config_name": ENTRY, "config_hash": resolved.hash, "kind": "quickstart"}, run_id=result.mlflow_run_id,
    )  # fmt: skip
    for name, summary in summaries.items():
        tracker.log_metrics({f"eval/{_slug(name)}/success": summary["mean"]}, result.steps)
    tracker.log_artifact(out / "results.md")
    tracker.log_artifact(out / "results.png")
    print(table)
    print(f"done in {time.monotonic() - t0:.0f} s; results in {out}; mlflow: {tracker.tracking_uri} (run {tracker.run_id})")
    return summaries


def _checked_arguments(
    cat: Catalog, out: Path, suite: str, per_variation: int, steps: int, episodes: int, seeds: tuple[int, ...],
    workers: int, extra_sets: tuple[str, ...] = (),
) -> Any:
    """Every argument checked, and the training config resolved, before any demo is generated.

    Raises:
        ConfigError: naming the option at fault (``--out`` a file or read-only, an unknown suite or
            task, a count below 1, a config that does not resolve).
    """
    from .errors import ConfigError
    from .outdirs import check_output_dir
    from .suites import suite_task_ids

    for flag, value in (("--per-variation", per_variation), ("--steps", steps), ("--episodes", episodes),
                        ("--workers", workers)):  # fmt: skip
        if value < 1:
            raise ConfigError(f"quickstart: {flag} must be >= 1, got {value}")
    if not seeds:
        raise ConfigError("quickstart: --seeds needs at least one seed")
    check_output_dir(out, "quickstart --out")
    try:
        task_ids = suite_task_ids(suite)
        from .sim.demos import demos_per_task, require_tasks

        require_tasks(task_ids, suite)
    except ValueError as exc:
        raise ConfigError(f"quickstart: {exc}") from None

    warmup = min(cat.config(ENTRY, preset="tiny").train.warmup_steps, steps)  # the preset's, within the budget
    # train on every demo generated (the preset's demos_per_task would drop some of them)
    per_task = max(demos_per_task(t, per_variation) for t in task_ids)
    sets = [f"data.suite={suite}", f"data.demos_per_task={per_task}", f"train.steps={steps}",
            f"train.warmup_steps={warmup}", f"train.checkpoint_every={max(steps // 3, 1)}", f"eval.suite={suite}",
            f"eval.episodes={episodes}", f"eval.seeds={list(seeds)}", *extra_sets]  # fmt: skip
    return cat.resolve(ENTRY, preset="tiny", sets=sets)


def _evaluate_random(suite: str, episodes: int, seeds: tuple[int, ...], out: Path) -> dict[str, Any]:
    """The random policy's evaluation (run in a worker process, single-threaded, without a progress bar)."""
    import torch

    from .sim.evaluate import evaluate
    from .sim.policies import RandomPolicy

    torch.set_num_threads(1)
    return evaluate(partial(RandomPolicy, seed=0), suite, episodes, seeds, out_dir=out, policy_name="random",
                    progress=False)  # fmt: skip


def _slug(text: str) -> str:
    return "".join(c if c.isalnum() else "_" for c in text).strip("_")


def _table(summaries: dict[str, dict[str, Any]]) -> str:
    lines = ["| policy | success (mean ± std over seeds) | episodes |", "| --- | --- | --- |"]
    for name, s in summaries.items():
        lines.append(f"| {name} | {100 * s['mean']:.1f} ± {100 * s['std']:.1f} % | {s['episodes']} |")
    return "\n".join(lines)


def _plot(summaries: dict[str, dict[str, Any]], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(4, 3))
    names = list(summaries)
    ax.bar(names, [100 * summaries[n]["mean"] for n in names], yerr=[100 * summaries[n]["std"] for n in names])
    ax.set_ylabel("success rate (%)")
    ax.set_ylim(0, 100)
    ax.set_title("quickstart")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def cmd_quickstart(args: argparse.Namespace) -> int:
    """Handler of ``spatialactor quickstart``; the simulation's refusals (a corrupt manifest, ...)
    become one-line errors."""
    from .errors import ConfigError

    try:
        run_quickstart(
            args.out, suite=args.suite, per_variation=args.per_variation, steps=args.steps,
            image_size=args.image_size, episodes=args.episodes,
            seeds=tuple(args.seeds), workers=args.workers, sets=tuple(args.set), catalog=catalog_from_args(args),
        )  # fmt: skip
    except ValueError as exc:
        raise ConfigError(f"quickstart: {exc}") from None
    return 0


@hookimpl
def spatialactor_add_commands(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("quickstart", help="Demos -> train the tiny preset -> evaluate against random, on the CPU.")
    p.add_argument("--out", type=Path, default=Path("runs/quickstart"), help="Output directory (resumable).")
    p.add_argument("--suite", default="smoke", help="Task suite.")
    p.add_argument("--per-variation", type=int, default=32, help="Demonstrations per task variation.")
    p.add_argument("--steps", type=int, default=600, help="Training steps.")
    p.add_argument("--image-size", type=int, default=IMAGE_SIZE,
                   help=f"Image side of the model and its demos, pixels (default {IMAGE_SIZE}; the tiny preset's is 128).")
    p.add_argument("--episodes", type=int, default=20, help="Evaluation episodes per task and seed.")
    p.add_argument("--seeds", type=int, nargs="+", default=[0], help="Evaluation seeds.")
    p.add_argument("--workers", type=int, default=2, help="Demo-generation processes.")
    p.add_argument("--set", action="append", default=[], metavar="PATH=VALUE",
                   help="Override a config field of the trained entry (repeatable), e.g. model.token_stride=16.")
    p.set_defaults(func=cmd_quickstart)
