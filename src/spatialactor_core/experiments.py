"""Experiments: train + evaluate registry entries side by side, and reproduce the paper's tables.

A run is identified by its resolved config hash (without the ``eval`` section) and its dataset's
fingerprint (``<runs>/<entry>-<hash>-d<fingerprint>``): an ablation or a table row whose config was
already trained on the same data re-uses the finished run. Its evaluations live in
``eval-<noise>-<eval hash>`` beside it, so other evaluation settings re-use the training; they are
resumable, so re-running a table after an interruption only does what is missing.
"""

from __future__ import annotations

import argparse
import json
import math
import os
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from .atomic import atomic_write_text
from .catalog import Catalog, Resolved
from .errors import ConfigError

OFFLINE_METRICS = ("trans_cm", "within_5cm", "rot_deg", "gripper_acc")

__all__ = [
    "Job", "RowResult", "aggregate_rows", "eval_dir", "evaluate_run", "judge_claim", "parse_shard", "plan_jobs",
    "reproduce_table", "run_ablation", "run_row",
]  # fmt: skip


@dataclass(frozen=True)
class RowResult:
    """One table row (a config, trained once per seed) and its success rates per noise level."""

    name: str
    hash: str
    toggles: tuple[str, ...]
    success: dict[str, tuple[float, float]]  # noise -> (mean, std over seeds)
    run_dir: str
    per_seed: dict[str, dict[int, float]] = field(default_factory=dict)  # noise -> seed -> success
    run_dirs: tuple[str, ...] = ()
    episodes: dict[str, int] = field(default_factory=dict)  # noise -> episodes behind the mean
    # noise -> held-out keyframe errors (``spatialactor_core.offline``): metric -> (mean, std over seeds)
    offline: dict[str, dict[str, tuple[float, float]]] = field(default_factory=dict)


@dataclass(frozen=True)
class Job:
    """One (row, seed) of a table, or (row, seed, noise) when the table trains under its
    evaluation noise: a resolved config that is trained once and evaluated."""

    row: str
    seed: int | None
    resolved: Resolved
    noise: str | None = None  # the one noise level this run is trained and evaluated at; None: every level


HELDOUT_SEED0 = 20_000_000  # held-out demos: above the training seeds and the evaluation episodes' seeds


def ensure_demos(suite: str, per_variation: int, data_root: Path, workers: int, *, heldout: bool = False) -> Path:
    """The demonstration set of ``suite`` under ``data_root``, generated (or completed) if needed;
    ``heldout`` gives a set from seeds no training demo or evaluation episode uses."""
    from .sim.demos import generate_demos

    out = Path(data_root) / f"{suite}-pv{per_variation}{'-heldout' if heldout else ''}"
    generate_demos(suite, per_variation, out, workers=workers, seed0=HELDOUT_SEED0 if heldout else 0)
    return out


def eval_dir(run_dir: Path, resolved: Resolved, noise: str) -> Path:
    """``<run_dir>/eval-<noise>-<eval hash>``: the run is keyed by the training settings only, each of
    its evaluations by the evaluation settings (:attr:`~spatialactor_core.catalog.Resolved.eval_hash`)."""
    return Path(run_dir) / f"eval-{noise}-{resolved.eval_hash[:8]}"


def evaluate_run(catalog: Catalog, resolved: Resolved, checkpoint: Path, run_dir: Path, noise: str) -> dict[str, Any]:
    """Evaluate a checkpoint on the config's eval protocol at one noise level (resumable)."""
    from .checkpoint import load_policy
    from .policy_io import LearnedPolicy, camera_rig_of
    from .sim.evaluate import evaluate

    ecfg = resolved.config.eval

    def factory() -> LearnedPolicy:
        return LearnedPolicy(load_policy(checkpoint, catalog.components, catalog.resolve_weights))

    return evaluate(
        factory, ecfg.suite, ecfg.episodes, list(ecfg.seeds), noise=None if noise == "none" else noise,
        out_dir=eval_dir(run_dir, resolved, noise), policy_name=f"checkpoint:{checkpoint.name}", max_keyframes=ecfg.max_keyframes,
        camera_rig=camera_rig_of(checkpoint),
    )  # fmt: skip


def run_row(
    catalog: Catalog,
    resolved: Resolved,
    *,
    data_dir: Path,
    runs_dir: Path,
    noises: tuple[str, ...] | None = None,
    tracking_uri: str | None = None,
    offline_data: Path | None = None,
) -> RowResult:
    """Train (or re-use) one resolved config, then evaluate it at each noise level: success rates
    in simulation, and with ``offline_data`` also keyframe errors on those held-out demos."""
    from .offline import offline_eval_run
    from .tracking import Tracker, default_tracking_uri
    from .training.trainer import train

    result = train(catalog, resolved, data_dir=data_dir, runs_dir=runs_dir, resume=True, tracking_uri=tracking_uri)
    noises = noises or (resolved.config.eval.noise,)
    success: dict[str, tuple[float, float]] = {}
    summaries: dict[str, dict[str, Any]] = {}
    for noise in noises:
        summaries[noise] = summary = evaluate_run(catalog, resolved, result.checkpoint, result.run_dir, noise)
        success[noise] = (summary["mean"], summary["std"])
    offline: dict[str, dict[str, tuple[float, float]]] = {}
    if offline_data is not None:
        for noise in noises:
            errors = offline_eval_run(result.checkpoint, result.run_dir, offline_data, noise, catalog)
            offline[noise] = {k: (float(errors[k]), 0.0) for k in OFFLINE_METRICS}
    tracker = Tracker(
        experiment="spatialactor", run_name=result.run_dir.name,
        tracking_uri=tracking_uri or default_tracking_uri(runs_dir), tags={}, run_id=result.mlflow_run_id,
    )  # fmt: skip
    tracker.log_metrics({f"eval/success_{n}": m for n, (m, _) in success.items()}, result.steps)
    tracker.log_metrics({f"offline/{k}_{n}": v for n, d in offline.items() for k, (v, _) in d.items()}, result.steps)
    for noise in noises:
        table = eval_dir(result.run_dir, resolved, noise) / "results.md"
        if table.is_file():
            tracker.log_artifact(table, f"eval-{noise}")
    return RowResult(
        resolved.name, resolved.hash, resolved.toggles, success, str(result.run_dir),
        per_seed={n: dict(summaries[n].get("per_seed", {})) for n in noises},
        run_dirs=(str(result.run_dir),), episodes={n: int(summaries[n].get("episodes", 0)) for n in noises},
        offline=offline,
    )  # fmt: skip


def _format_rows(rows: list[RowResult], noises: tuple[str, ...], paper: dict[str, list[float]] | None = None) -> str:
    head = "| config | hash | toggles off | " + " | ".join(f"success @ {n} noise (%)" for n in noises)
    head += " | paper (%) |" if paper else " |"
    lines = [head, "|" + " --- |" * (3 + len(noises) + (1 if paper else 0))]
    for r in rows:
        cells = [f"{100 * r.success[n][0]:.1f} ± {100 * r.success[n][1]:.1f}" for n in noises]
        line = f"| {r.name} | {r.hash} | {', '.join(r.toggles) or '-'} | " + " | ".join(cells) + " |"
        if paper:
            line += f" {' / '.join(str(v) for v in paper.get(r.name, [])) or '-'} |"
        lines.append(line)
    return "\n".join(lines)


def judge_claim(claim: dict[str, Any], rows: list[RowResult], reference_cm: float | None = None) -> dict[str, Any]:
    """A paper claim ``{text, better, than, noise}`` checked against the measured rows.

    Success rates decide: the claim reproduces when ``better`` beats ``than`` by more than the
    seeds' combined spread (sqrt(std_a^2 + std_b^2)), is contradicted when it loses by more, and
    is inconclusive otherwise; when both rows score 0 % it is untested. The held-out translation
    errors, when measured, are judged the same way (lower is better) as supporting evidence. When
    neither row beats ``reference_cm`` (the task-mean predictor's error) both verdicts are
    untested: models that have not learned to localise say nothing about the paper's claim.
    """
    by_name = {r.name: r for r in rows}
    missing = [n for n in (claim["better"], claim["than"]) if n not in by_name]
    if missing:
        raise ConfigError(f"claim {claim.get('text')!r} names row(s) {', '.join(missing)} that the table does not have")
    a, b, noise = by_name[claim["better"]], by_name[claim["than"]], claim.get("noise", "none")

    def verdict(diff: float, spread: float) -> str:
        if diff > spread:
            return "reproduces"
        if diff < -spread:
            return "contradicted"
        return "inconclusive"

    (ma, sa), (mb, sb) = a.success[noise], b.success[noise]
    out: dict[str, Any] = {**claim, "success": [ma, mb]}
    out["verdict"] = "untested (both 0 %)" if ma == mb == 0 else verdict(ma - mb, math.hypot(sa, sb))
    if noise in a.offline and noise in b.offline:
        (ta, tsa), (tb, tsb) = a.offline[noise]["trans_cm"], b.offline[noise]["trans_cm"]
        out["trans_cm"] = [ta, tb]
        if reference_cm is not None and min(ta, tb) >= reference_cm:
            # neither model localises better than knowing the task: no verdict on either measure
            out["offline_verdict"] = "untested (both worse than the task-mean reference)"
            out["verdict"] = "untested (held-out error worse than the task-mean reference)"
        else:
            out["offline_verdict"] = verdict(tb - ta, math.hypot(tsa, tsb))
    return out


def _format_claims(judged: list[dict[str, Any]]) -> str:
    lines = ["| paper's claim | noise | success (%), ours | verdict | held-out translation error (cm) | verdict |",
             "| --- | --- | --- | --- | --- | --- |"]  # fmt: skip
    for c in judged:
        success = " vs ".join(f"{100 * v:.1f}" for v in c["success"])
        trans = " vs ".join(f"{v:.1f}" for v in c["trans_cm"]) if "trans_cm" in c else "-"
        lines.append(f"| {c['text']} | {c.get('noise', 'none')} | {success} | {c['verdict']} | {trans} | {c.get('offline_verdict', '-')} |")
    return "\n".join(lines)


def _task_mean_reference(resolved: Resolved, data_dir: Path, heldout_dir: Path) -> dict[str, Any]:
    from .data.dataset import KeyframeDataset
    from .offline import task_mean_errors

    return task_mean_errors(KeyframeDataset.for_data(data_dir, resolved.config.data), KeyframeDataset(heldout_dir))


def _format_offline(rows: list[RowResult], noises: tuple[str, ...]) -> str:
    head = "| config | noise | translation (cm) | within 5 cm (%) | rotation (deg) | gripper (%) |"
    lines = [head, "| --- | --- | --- | --- | --- | --- |"]
    for r in rows:
        for n in noises:
            if n not in r.offline:
                continue
            m = r.offline[n]
            lines.append(
                f"| {r.name} | {n} | {m['trans_cm'][0]:.1f} ± {m['trans_cm'][1]:.1f} "
                f"| {100 * m['within_5cm'][0]:.1f} ± {100 * m['within_5cm'][1]:.1f} "
                f"| {m['rot_deg'][0]:.1f} ± {m['rot_deg'][1]:.1f} "
                f"| {100 * m['gripper_acc'][0]:.1f} ± {100 * m['gripper_acc'][1]:.1f} |"
            )
    return "\n".join(lines)


def run_ablation(catalog: Catalog, base: Resolved, ablated: Resolved, args: argparse.Namespace) -> int:
    """``spatialactor ablate`` without ``--dry-run``: train and evaluate both, print one table."""
    if args.data is None:
        raise ConfigError("ablate: --data DIR (demonstrations from `spatialactor demos`) is needed to train")
    noises = tuple(args.noise) if args.noise else (base.config.eval.noise,)
    rows = [
        run_row(catalog, r, data_dir=args.data, runs_dir=args.runs, noises=noises, tracking_uri=args.tracking_uri)
        for r in (base, ablated)
    ]
    print(_format_rows(rows, noises))
    return 0


# -- reproduce -----------------------------------------------------------------------------------


def parse_shard(text: str | None) -> tuple[int, int]:
    """``"I/N"`` -> ``(I, N)`` with ``0 <= I < N``; ``None`` -> ``(0, 1)`` (everything)."""
    if text is None:
        return 0, 1
    try:
        index, count = (int(v) for v in text.split("/"))
    except ValueError:
        raise ConfigError(f"--shard {text!r}: expected I/N, e.g. 0/2") from None
    if count < 1 or not 0 <= index < count:
        raise ConfigError(f"--shard {text!r}: need 0 <= I < N")
    return index, count


def plan_jobs(catalog: Catalog, table: str, scale: str) -> tuple[list[Job], dict[str, Any], dict[str, Any]]:
    """Every (row, seed) job of ``table`` at ``scale``, seed-major (all rows of seed 0 come first).

    A scale with ``seeds: [s, ...]`` trains every row once per seed (``train.seed=s``) and
    evaluates that run on evaluation seed ``s``; the table reports mean and std over seeds. A
    scale without ``seeds`` trains each row once and the spread is over the evaluation seeds. A
    table's ``set`` applies after the scale's; its ``row_set`` (the few-shot data budget) applies
    last and to the rows only: a row's ``train.init_from: entry:NAME`` run is resolved without it.

    A table with ``train_noise: matched`` trains every row once per evaluation noise level, under
    that noise, and evaluates each run at its own level only, as the reference code does (it adds
    the configured noise in its training update and reads it back from the checkpoint to evaluate).
    Otherwise one clean-trained run per row is evaluated at every level.
    """
    spec = catalog.registry_file.tables.get(table)
    if spec is None:
        raise ConfigError(f"unknown table {table!r}; tables: {', '.join(sorted(catalog.registry_file.tables))}")
    scale_spec = catalog.registry_file.scales.get(scale)
    if scale_spec is None:
        raise ConfigError(f"unknown scale {scale!r}; scales: {', '.join(sorted(catalog.registry_file.scales))}")
    sets = list(scale_spec.get("set", [])) + list(spec.get("set", []))  # the table's after the scale's
    table_sets = list(spec.get("row_set", []))  # the rows only, not the runs they start from
    preset = scale_spec.get("preset", "paper")
    seeds: list[int | None] = list(scale_spec.get("seeds") or [None])
    matched = spec.get("train_noise", "none") == "matched"
    levels: list[str | None] = list(spec.get("eval_noise", ["none"])) if matched else [None]
    jobs = []
    for seed in seeds:
        seed_sets = [] if seed is None else [f"train.seed={seed}", f"eval.seeds=[{seed}]"]
        for name in spec["rows"]:
            for level in levels:
                noise_sets = [] if level is None else [f"train.noise={level}", f"eval.noise={level}"]
                resolved = catalog.resolve(name, preset=preset, sets=sets + seed_sets + noise_sets + table_sets)
                jobs.append(Job(name, seed, replace(resolved, init_sets=tuple(sets + seed_sets)), level))
    return jobs, spec, scale_spec


def aggregate_rows(rows: list[str], results: list[tuple[Job, RowResult]], noises: tuple[str, ...]) -> list[RowResult]:
    """One :class:`RowResult` per table row from its per-seed results (mean and std over seeds)."""
    import numpy as np

    out = []
    for name in rows:
        mine = [(job, r) for job, r in results if job.row == name]
        if len(mine) == 1 and mine[0][0].seed is None:
            out.append(mine[0][1])
            continue
        # the runs behind each noise level: every run, or the one trained under that level
        at = {n: [(job, r) for job, r in mine if job.noise in (None, n)] for n in noises}
        unseeded = all(job.seed is None for job, _ in mine)
        per_seed = {n: {job.seed: r.success[n][0] for job, r in at[n]} for n in noises}
        if unseeded:  # one run per level: its spread over evaluation seeds
            success = {n: at[n][0][1].success[n] for n in noises}
        else:
            success = {n: (float(np.mean(list(v.values()))), float(np.std(list(v.values())))) for n, v in per_seed.items()}
        first = mine[0][1]
        offline: dict[str, dict[str, tuple[float, float]]] = {}
        for n in noises:
            if all(n in r.offline for _, r in at[n]):
                values = {k: [r.offline[n][k][0] for _, r in at[n]] for k in OFFLINE_METRICS}
                offline[n] = {k: (float(np.mean(v)), float(np.std(v))) for k, v in values.items()}
        out.append(RowResult(
            name, first.hash, first.toggles, success, first.run_dir, per_seed=per_seed,
            run_dirs=tuple(r.run_dir for _, r in mine),
            episodes={n: sum(r.episodes.get(n, 0) for _, r in at[n]) for n in noises}, offline=offline,
        ))  # fmt: skip
    return out


def reproduce_table(
    catalog: Catalog,
    table: str,
    scale: str,
    *,
    data_root: Path,
    runs_dir: Path,
    results_dir: Path,
    workers: int = 2,
    tracking_uri: str | None = None,
    shard: tuple[int, int] = (0, 1),
) -> Path | None:
    """Run every row of ``table`` at ``scale``; write ``<results>/<table>.json``, ``.md`` and ``.png``.

    With ``shard=(i, n)`` only every n-th job from the i-th is run and no table is written: n
    processes (or machines sharing ``runs_dir``) split the work, and a final call without a shard
    re-uses their finished runs and evaluations and writes the table.
    """
    jobs, spec, scale_spec = plan_jobs(catalog, table, scale)
    suites = {j.resolved.config.data.suite for j in jobs}
    if len(suites) != 1:
        raise ConfigError(f"table {table!r}: rows train on different suites {sorted(suites)}; a fair table needs one")
    demos_needed = max(j.resolved.config.data.demos_per_task for j in jobs)
    per_variation = int(scale_spec.get("demos_per_variation", max(1, math.ceil(demos_needed / 4))))
    data_dir = ensure_demos(suites.pop(), per_variation, data_root, workers)
    offline_data = None
    if scale_spec.get("heldout_per_variation"):
        eval_suites = {j.resolved.config.eval.suite for j in jobs}
        if len(eval_suites) != 1:
            raise ConfigError(f"table {table!r}: rows evaluate on different suites {sorted(eval_suites)}")
        offline_data = ensure_demos(eval_suites.pop(), int(scale_spec["heldout_per_variation"]), data_root, workers, heldout=True)
    noises = tuple(spec.get("eval_noise", ["none"]))
    index, count = shard
    results = [
        (job, run_row(catalog, job.resolved, data_dir=data_dir, runs_dir=runs_dir,
                      noises=noises if job.noise is None else (job.noise,), tracking_uri=tracking_uri,
                      offline_data=offline_data))
        for job in jobs[index::count]
    ]  # fmt: skip
    if count > 1:
        return None
    rows = aggregate_rows(list(spec["rows"]), results, noises)
    results_dir.mkdir(parents=True, exist_ok=True)
    command = f"spatialactor reproduce {table} --scale {scale}"
    seeds = [j.seed for j in jobs if j.seed is not None]
    spread = "std over training seeds" if seeds else "std over evaluation seeds"
    trained = ("each column from runs trained under that column's noise"
               if spec.get("train_noise", "none") == "matched" else "every column from the same clean-trained runs")  # fmt: skip
    payload = {
        "table": table, "paper_table": spec.get("paper"), "scale": scale, "command": command,
        "machine": _machine(), "spread": spread, "training_noise": trained, "scale_settings": scale_spec,
        "rows": [r.__dict__ for r in rows], "paper_numbers": spec.get("paper_numbers", {}),
    }  # fmt: skip
    shown = f"`{command}`"
    if scale_spec.get("script"):
        shown = f"`bash {scale_spec['script']}` (its shards, then `{command}`)"
    md = [f"# {table} ({spec.get('paper', '')}), scale `{scale}`", "", f"Command: {shown}", "",
          f"Machine: {_machine()}", "", f"Success rates in %, mean ± {spread}; {trained}.", "",
          _format_rows(rows, noises, spec.get("paper_numbers")), ""]  # fmt: skip
    if offline_data is not None:
        reference = _task_mean_reference(jobs[0].resolved, data_dir, offline_data)
        payload["offline_reference"] = reference
        md += [f"Keyframe errors on the held-out demos `{offline_data.name}` (every keyframe predicted from its "
               f"recorded observation, `spatialactor_core.offline`), mean ± {spread}: translation error in cm "
               "(lower is better), share of keyframes within 5 cm, rotation error in degrees, gripper-state accuracy.",
               "", _format_offline(rows, noises), "",
               f"Reference: predicting each held-out keyframe at the mean target of its task's training keyframes "
               f"gives {reference['trans_cm']:.1f} cm ({100 * reference['within_5cm']:.1f} % within 5 cm).", ""]  # fmt: skip
    reference_cm = payload.get("offline_reference", {}).get("trans_cm")
    if spec.get("claims"):
        judged = [judge_claim(c, rows, reference_cm) for c in spec["claims"]]
        payload["claims"] = judged
        md += ["## The paper's claims at this scale", "",
               "Each claim compares two rows (ours: first vs second). *reproduces*: the first is ahead by more than "
               "the seeds' combined spread; *contradicted*: behind by more; *inconclusive*: within it; *untested*: "
               "both rows 0 %. The translation-error verdict asks the same of the held-out keyframe errors "
               "(lower is better), and is untested when neither row beats the task-mean reference.", "",
               _format_claims(judged), ""]  # fmt: skip
    atomic_write_text(results_dir / f"{table}.json", json.dumps(payload, indent=2, sort_keys=True, default=str))
    atomic_write_text(results_dir / f"{table}.md", "\n".join(md))
    _plot_rows(rows, noises, results_dir / f"{table}.png", title=f"{table} ({scale})", reference_cm=reference_cm)
    return results_dir / f"{table}.md"


def _machine() -> str:
    import platform

    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return f"{cpu}, {os.cpu_count()} cores"


def _plot_rows(rows: list[RowResult], noises: tuple[str, ...], path: Path, *, title: str, reference_cm: float | None = None) -> None:
    """Success per row and noise level; beside it the held-out translation error when measured,
    with the task-mean reference as a dashed line."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    panels = [("success (%)", lambda r, n: r.success.get(n), 100.0)]
    if all(r.offline for r in rows):
        panels.append(("held-out keyframe translation error (cm)", lambda r, n: r.offline.get(n, {}).get("trans_cm"), 1.0))
    x = np.arange(len(rows))
    width = 0.8 / len(noises)
    fig, axes = plt.subplots(1, len(panels), figsize=(len(panels) * max(4, 1.6 * len(rows)), 3.4), squeeze=False)
    for ax, (label, value, factor) in zip(axes[0], panels, strict=True):
        for i, noise in enumerate(noises):
            vals = [value(r, noise) or (float("nan"), 0.0) for r in rows]
            ax.bar(x + i * width, [factor * v[0] for v in vals], width, yerr=[factor * v[1] for v in vals],
                   label=f"{noise} noise")  # fmt: skip
        ax.set_xticks(x + width * (len(noises) - 1) / 2, [r.name for r in rows], rotation=20, ha="right", fontsize=7)
        ax.set_ylabel(label, fontsize=8)
        if factor == 100.0:
            ax.set_ylim(0, 100)
        elif reference_cm is not None:
            ax.axhline(reference_cm, color="k", linestyle="--", linewidth=1, label="task-mean reference")
        ax.legend(fontsize=7)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def cmd_reproduce(args: argparse.Namespace) -> int:
    from .cli import catalog_from_args

    shard = parse_shard(args.shard)
    if shard[1] > 1 and "OMP_NUM_THREADS" not in os.environ:
        # N shards side by side each taking every core run about 10x slower per step than one
        torch_threads = max(1, (os.cpu_count() or 1) // shard[1])
        import torch

        torch.set_num_threads(torch_threads)
        print(f"shard {shard[0]}/{shard[1]}: {torch_threads} torch thread(s) (set OMP_NUM_THREADS to choose)")
    path = reproduce_table(
        catalog_from_args(args), args.table, args.scale, data_root=args.data_root, runs_dir=args.runs,
        results_dir=args.results, workers=args.workers, tracking_uri=args.tracking_uri, shard=shard,
    )  # fmt: skip
    if path is None:
        print(f"shard {shard[0]}/{shard[1]} of {args.table} done; run without --shard to write the table")
    else:
        print(path.read_text())
    return 0


def add_subcommands(sub: Any) -> None:
    p = sub.add_parser("reproduce", help="Run every row of a paper table; write benchmarks/results/<table>.{json,md,png}.")
    p.add_argument("table", help="Table name from registry.yaml's `tables` (e.g. ablation, noise).")
    p.add_argument("--scale", default="smoke", help="smoke, cpu or paper (registry.yaml's `scales`).")
    p.add_argument("--data-root", type=Path, default=Path("data"), help="Where demonstration sets are generated.")
    p.add_argument("--runs", type=Path, default=Path("runs"), help="Runs directory (checkpoints, mlflow.db).")
    p.add_argument("--results", type=Path, default=Path("benchmarks/results"), help="Where the table is written.")
    p.add_argument("--workers", type=int, default=2, help="Demo-generation processes.")
    p.add_argument("--tracking-uri", default=None, help="mlflow tracking URI (default: sqlite in the runs directory).")
    p.add_argument("--shard", default=None, metavar="I/N",
                   help="Run only jobs I, I+N, ... (seed-major) and write no table; N processes split a table.")
    p.set_defaults(func=cmd_reproduce)
