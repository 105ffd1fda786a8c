"""``reproduce_table``: every row of a paper table at one scale, then its json, markdown and plot."""

from __future__ import annotations

import json
import math
import os
from collections.abc import Sequence
from dataclasses import asdict
from pathlib import Path
from typing import Any

from ..atomic import atomic_write_text
from ..catalog import Catalog, Resolved
from ..errors import ConfigError
from .claims import MIN_TRAINING_SEEDS, format_claims, judge_claim
from .jobs import plan_jobs
from .locks import run_lock
from .records import RunRecords
from .report import format_offline, format_rows, machine, plot_rows
from .rows import aggregate_rows
from .runs import ensure_demos, run_row

__all__ = ["reproduce_table"]


def _min_per_task(suite: str, per_variation: int, min_per_task: int | None, demos_needed: int) -> int | None:
    """The scale's ``min_demos_per_task``, raised to the most demos a row trains on per task where
    some task of the suite would otherwise have fewer (a data-scaling row beyond the scale's demos)."""
    from ..sim.demos import demos_per_task
    from ..suites import suite_task_ids

    short = [t for t in suite_task_ids(suite) if demos_per_task(t, per_variation, min_per_task) < demos_needed]
    return max(min_per_task or 0, demos_needed) if short else min_per_task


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
    seeds: Sequence[int] | None = None,
    records: Path | None = None,
    demos_only: bool = False,
    worker: bool = False,
) -> Path | None:
    """Run every row of ``table`` at ``scale``; write ``<results>/<table>.json``, ``.md`` and ``.png``.

    With ``shard=(i, n)`` only every n-th job from the i-th is run and no table is written: n
    processes (or machines sharing ``runs_dir``) split the work, and a final call without a shard
    re-uses their finished runs and evaluations and writes the table. With ``worker`` the process
    runs every job that no other process holds (:func:`~.locks.run_lock`) and writes no table: N
    workers split a table as they go, so that none waits idle while another trains a longer run;
    they may also run one after another over several tables. Either way a run is trained and
    evaluated under its lock, so that two processes never train one run. With ``seeds`` (a subset of
    the scale's training seeds) only those are run, and a table written from a single seed says so
    and judges no claim: one seed has no spread to judge by. With ``records`` (a directory of
    :class:`~.records.RunRecords`, e.g. committed by an earlier machine) recorded evaluations of the
    same runs are re-used and new ones are recorded there (the table says how many were re-used),
    and missing demos are generated from the seeds the records' demos were made of. With
    ``demos_only`` the table's demo sets are generated (or completed) and nothing else is done.

    Raises:
        ConfigError: an unknown table or scale, rows that train or evaluate on different suites, or
            ``worker`` with a shard.
    """
    if worker and shard[1] > 1:
        raise ConfigError("reproduce: --worker takes the jobs no other process holds; it cannot be given a --shard too")
    jobs, spec, scale_spec = plan_jobs(catalog, table, scale, seeds)
    suites = {j.resolved.config.data.suite for j in jobs}
    if len(suites) != 1:
        raise ConfigError(f"table {table!r}: rows train on different suites {sorted(suites)}; a fair table needs one")
    suite = suites.pop()
    demos_needed = max(j.resolved.config.data.demos_per_task for j in jobs)
    per_variation = scale_spec.demos_per_variation or max(1, math.ceil(demos_needed / 4))
    book = None if records is None else RunRecords(Path(records))
    data_dir = ensure_demos(suite, per_variation, data_root, workers, records=book,
                            min_per_task=_min_per_task(suite, per_variation, scale_spec.min_demos_per_task, demos_needed))
    offline_data = None
    if scale_spec.heldout_per_variation:
        eval_suites = {j.resolved.config.eval.suite for j in jobs}
        if len(eval_suites) != 1:
            raise ConfigError(f"table {table!r}: rows evaluate on different suites {sorted(eval_suites)}")
        offline_data = ensure_demos(eval_suites.pop(), scale_spec.heldout_per_variation, data_root, workers, heldout=True,
                                    records=book)  # fmt: skip
    if demos_only:
        return None
    noises = spec.eval_noise
    index, count = shard
    results = []
    for job in jobs if worker else jobs[index::count]:
        with run_lock(runs_dir, f"{job.resolved.name}-{job.resolved.hash}", wait=not worker) as held:
            if not held:  # another worker is on it
                continue
            results.append((job, run_row(catalog, job.resolved, data_dir=data_dir, runs_dir=runs_dir,
                                         noises=noises if job.noise is None else (job.noise,), tracking_uri=tracking_uri,
                                         offline_data=offline_data, records=book)))  # fmt: skip
    if count > 1 or worker:
        return None
    rows = aggregate_rows(list(spec.rows), results, noises)
    results_dir.mkdir(parents=True, exist_ok=True)
    chosen = "" if seeds is None else " --seeds " + " ".join(map(str, seeds))
    command = f"spatialactor reproduce {table} --scale {scale}{chosen}"
    trained_seeds = sorted({j.seed for j in jobs if j.seed is not None})
    spread = "std over training seeds" if trained_seeds else "std over evaluation seeds"
    spread_shown = "one training seed, no spread" if len(trained_seeds) == 1 else f"mean ± {spread}"
    trained = ("each column from runs trained under that column's noise"
               if spec.train_noise == "matched" else "every column from the same clean-trained runs")  # fmt: skip
    payload: dict[str, Any] = {
        "table": table, "paper_table": spec.paper, "scale": scale, "command": command,
        "machine": machine(), "spread": spread, "training_noise": trained,
        "scale_settings": scale_spec.model_dump(mode="json", exclude_unset=True),
        "rows": [_relative_run_dirs(asdict(r), results_dir) for r in rows], "paper_numbers": spec.paper_numbers,
    }  # fmt: skip
    shown = f"`{command}`"
    if scale_spec.script:
        shown = f"`bash {scale_spec.script}` (its workers, then `{command}`)"
    md = [f"# {table} ({spec.paper or ''}), scale `{scale}`", "", f"Command: {shown}", "",
          f"Machine: {machine()}", "", f"Success rates in %, {spread_shown}; {trained}.", ""]  # fmt: skip
    partial = seeds is not None and trained_seeds != list(scale_spec.seeds or [])
    if partial:
        payload["training_seeds"] = trained_seeds
        md += [f"**Interim**: training seeds {trained_seeds} of the scale's {list(scale_spec.seeds or [])}.", ""]
    md += [format_rows(rows, noises, spec.paper_numbers), ""]
    evaluations = sum(1 if job.noise is not None else len(noises) for job in jobs)
    reused = sum(len(r.recorded) for r in rows)
    if records is not None:
        sources = sorted({src for r in rows for src in r.sources})
        shown = _from_table(records, results_dir)
        payload["records"] = {"dir": shown, "evaluations": evaluations, "reused": reused, "sources": sources}
        md += [f"Run records: [{shown}]({shown}) ({reused} of the {evaluations} evaluations re-used from them, the "
               "others run here and recorded)" + (f"; recorded at {', '.join(sources)}." if sources else "."), ""]  # fmt: skip
    if offline_data is not None:
        reference = _task_mean_reference(jobs[0].resolved, data_dir, offline_data)
        payload["offline_reference"] = reference
        md += [f"Keyframe errors on the held-out demos `{offline_data.name}` (every keyframe predicted from its "
               f"recorded observation, `spatialactor_core.offline`), {spread_shown}: translation error in cm "
               "(lower is better), share of keyframes within 5 cm, share of demos whose first keyframe is within 5 cm "
               "(whether the policy reaches for the object the instruction names; every later keyframe starts from "
               "the gripper where the demo put it), rotation error in degrees, gripper-state accuracy.",
               "", format_offline(rows, noises), "",
               f"Reference: predicting each held-out keyframe at the mean target of its task's training keyframes "
               f"gives {reference['trans_cm']:.1f} cm ({100 * reference['within_5cm']:.1f} % within 5 cm, "
               f"{100 * reference['first_within_5cm']:.1f} % of first keyframes).", ""]  # fmt: skip
    reference_cm = payload.get("offline_reference", {}).get("trans_cm")
    if spec.claims:
        judged = [judge_claim(c, rows, reference_cm, len(trained_seeds) or None) for c in spec.claims]
        payload["claims"] = judged
        md += ["## The paper's claims at this scale", "",
               "Each claim compares two rows (ours: first vs second). *reproduces*: the first is ahead by more than "
               "the seeds' combined spread, each row's at least the sampling error of one seed's evaluation "
               "(sqrt(p (1 - p) / episodes)); *contradicted*: behind by more; *inconclusive*: within it; *untested*: "
               f"both rows 0 %, or fewer than {MIN_TRAINING_SEEDS} training seeds. The translation-error verdict asks "
               "the same of the held-out keyframe errors (lower is better), and is untested when neither row beats "
               "the task-mean reference.", "",
               format_claims(judged), ""]  # fmt: skip
    atomic_write_text(results_dir / f"{table}.json", json.dumps(payload, indent=2, sort_keys=True, default=str))
    atomic_write_text(results_dir / f"{table}.md", "\n".join(md))
    plot_rows(rows, noises, results_dir / f"{table}.png", title=f"{table} ({scale})", reference_cm=reference_cm)
    return results_dir / f"{table}.md"


def _from_table(path: str | Path, results_dir: Path) -> str:
    """``path`` relative to the table's directory, as the committed table and its records are laid
    out in a checkout on any machine (a campaign that passes absolute paths would write this machine's)."""
    return Path(os.path.relpath(Path(path).resolve(), Path(results_dir).resolve())).as_posix()


def _relative_run_dirs(row: dict[str, Any], results_dir: Path) -> dict[str, Any]:
    """``row`` with its run directories relative to the table's directory (:func:`_from_table`)."""
    def shown(path: str | None) -> str | None:
        return None if path is None else _from_table(path, results_dir)

    return {**row, "run_dir": shown(row["run_dir"]), "run_dirs": [shown(p) for p in row["run_dirs"]]}


def _task_mean_reference(resolved: Resolved, data_dir: Path, heldout_dir: Path) -> dict[str, Any]:
    from ..data.dataset import KeyframeDataset
    from ..offline import task_mean_errors

    return task_mean_errors(KeyframeDataset.for_data(data_dir, resolved.config.data), KeyframeDataset(heldout_dir))
