"""Experiments: train + evaluate registry entries side by side, and reproduce the paper's tables.

A run is identified by its resolved config hash (``<runs>/<entry>-<hash>``): an ablation or a
table row whose config was already trained re-uses the finished run, and its evaluations are
resumable, so re-running a table after an interruption only does what is missing.
"""

from __future__ import annotations

import argparse
import json
import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from .atomic import atomic_write_text
from .catalog import Catalog, Resolved
from .errors import ConfigError

__all__ = ["RowResult", "evaluate_run", "reproduce_table", "run_ablation", "run_row"]


@dataclass(frozen=True)
class RowResult:
    """One trained config and its success rates per evaluation noise level."""

    name: str
    hash: str
    toggles: tuple[str, ...]
    success: dict[str, tuple[float, float]]  # noise -> (mean, std over seeds)
    run_dir: str


def ensure_demos(suite: str, per_variation: int, data_root: Path, workers: int) -> Path:
    """The demonstration set of ``suite`` under ``data_root``, generated (or completed) if needed."""
    from .sim.demos import generate_demos

    out = Path(data_root) / f"{suite}-pv{per_variation}"
    generate_demos(suite, per_variation, out, workers=workers)
    return out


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
        out_dir=run_dir / f"eval-{noise}", policy_name=f"checkpoint:{checkpoint.name}", max_keyframes=ecfg.max_keyframes,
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
) -> RowResult:
    """Train (or re-use) one resolved config, then evaluate it at each noise level."""
    from .tracking import Tracker, default_tracking_uri
    from .training.trainer import train

    result = train(catalog, resolved, data_dir=data_dir, runs_dir=runs_dir, resume=True, tracking_uri=tracking_uri)
    noises = noises or (resolved.config.eval.noise,)
    success: dict[str, tuple[float, float]] = {}
    for noise in noises:
        summary = evaluate_run(catalog, resolved, result.checkpoint, result.run_dir, noise)
        success[noise] = (summary["mean"], summary["std"])
    tracker = Tracker(
        experiment="spatialactor", run_name=result.run_dir.name,
        tracking_uri=tracking_uri or default_tracking_uri(runs_dir), tags={}, run_id=result.mlflow_run_id,
    )  # fmt: skip
    tracker.log_metrics({f"eval/success_{n}": m for n, (m, _) in success.items()}, result.steps)
    for noise in noises:
        table = result.run_dir / f"eval-{noise}" / "results.md"
        if table.is_file():
            tracker.log_artifact(table, f"eval-{noise}")
    return RowResult(resolved.name, resolved.hash, resolved.toggles, success, str(result.run_dir))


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
) -> Path:
    """Run every row of ``table`` at ``scale``; write ``<results>/<table>.json``, ``.md`` and ``.png``."""
    spec = catalog.registry_file.tables.get(table)
    if spec is None:
        raise ConfigError(f"unknown table {table!r}; tables: {', '.join(sorted(catalog.registry_file.tables))}")
    scale_spec = catalog.registry_file.scales.get(scale)
    if scale_spec is None:
        raise ConfigError(f"unknown scale {scale!r}; scales: {', '.join(sorted(catalog.registry_file.scales))}")
    sets = list(scale_spec.get("set", []))
    preset = scale_spec.get("preset", "paper")
    noises = tuple(spec.get("eval_noise", ["none"]))
    resolved_rows = [catalog.resolve(name, preset=preset, sets=sets) for name in spec["rows"]]
    suites = {r.config.data.suite for r in resolved_rows}
    if len(suites) != 1:
        raise ConfigError(f"table {table!r}: rows train on different suites {sorted(suites)}; a fair table needs one")
    demos_needed = max(r.config.data.demos_per_task for r in resolved_rows)
    per_variation = int(scale_spec.get("demos_per_variation", max(1, math.ceil(demos_needed / 4))))
    data_dir = ensure_demos(suites.pop(), per_variation, data_root, workers)
    rows = [
        run_row(catalog, r, data_dir=data_dir, runs_dir=runs_dir, noises=noises, tracking_uri=tracking_uri)
        for r in resolved_rows
    ]
    results_dir.mkdir(parents=True, exist_ok=True)
    command = f"spatialactor reproduce {table} --scale {scale}"
    payload = {
        "table": table, "paper_table": spec.get("paper"), "scale": scale, "command": command,
        "machine": _machine(), "rows": [r.__dict__ for r in rows], "paper_numbers": spec.get("paper_numbers", {}),
    }  # fmt: skip
    atomic_write_text(results_dir / f"{table}.json", json.dumps(payload, indent=2, sort_keys=True))
    md = [f"# {table} ({spec.get('paper', '')}), scale `{scale}`", "", f"Command: `{command}`", "",
          f"Machine: {_machine()}", "", _format_rows(rows, noises, spec.get("paper_numbers")), ""]  # fmt: skip
    atomic_write_text(results_dir / f"{table}.md", "\n".join(md))
    _plot_rows(rows, noises, results_dir / f"{table}.png", title=f"{table} ({scale})")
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


def _plot_rows(rows: list[RowResult], noises: tuple[str, ...], path: Path, *, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    x = np.arange(len(rows))
    width = 0.8 / len(noises)
    fig, ax = plt.subplots(figsize=(max(4, 1.6 * len(rows)), 3.2))
    for i, noise in enumerate(noises):
        ax.bar(x + i * width, [100 * r.success[noise][0] for r in rows], width,
               yerr=[100 * r.success[noise][1] for r in rows], label=f"{noise} noise")  # fmt: skip
    ax.set_xticks(x + width * (len(noises) - 1) / 2, [r.name for r in rows], rotation=20, ha="right", fontsize=7)
    ax.set_ylabel("success (%)")
    ax.set_ylim(0, 100)
    ax.set_title(title)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def cmd_reproduce(args: argparse.Namespace) -> int:
    from .cli import catalog_from_args

    path = reproduce_table(
        catalog_from_args(args), args.table, args.scale, data_root=args.data_root, runs_dir=args.runs,
        results_dir=args.results, workers=args.workers, tracking_uri=args.tracking_uri,
    )  # fmt: skip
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
    p.set_defaults(func=cmd_reproduce)
