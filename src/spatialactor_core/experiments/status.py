"""What a table's campaign has done and what is left (``spatialactor reproduce TABLE --status``).

A cpu-scale table is tens of runs spread over machines: each finished evaluation lives in the run
records (committed), a run in training lives in this machine's runs directory. The status reads
both and nothing else: it generates no demos, trains nothing and takes no lock (probing a run's
lock would hold it for an instant, long enough for a worker to skip that run).

A row's pre-training run (``train.init_from: entry:NAME``, the few-shot table's) is trained with
its row, so it has no line of its own: a row not yet trained says how far its pre-training is.
Records are matched by entry, config hash, evaluation protocol, noise level and pretrained weights,
and on any training demos (their recipe is only known where the demos are): a run recorded on other
demos shows as recorded here, and ``reproduce`` itself says so and trains it again.
"""

from __future__ import annotations

import statistics
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..catalog import Catalog
from ..checkpoints import latest_checkpoint
from ..errors import WeightsError
from ..resolve import Resolved
from .jobs import plan_jobs
from .records import RunRecords, weights_digests

__all__ = ["EvalStatus", "format_status", "table_status"]


@dataclass(frozen=True)
class EvalStatus:
    """One evaluation a table needs: a row's run (seed, training noise) at one noise level."""

    row: str
    seed: int | None
    noise: str
    run: str  # <entry>-<config hash>: the run's name in the records and the runs directory
    steps: int  # the steps the run trains
    recorded: bool  # its evaluation is in the records
    success: float | None = None  # recorded mean success
    episodes: int | None = None
    trans_cm: float | None = None  # recorded held-out translation error
    step: int | None = None  # the newest checkpoint in the runs directory, if any
    train_seconds: float | None = None  # recorded training cost (records made since it is kept)
    weights_missing: str | None = None  # why its pretrained weights were not found: no record can match
    init_run: str | None = None  # the run it fine-tunes (``train.init_from: entry:NAME``), trained first
    init_step: int | None = None  # that run's newest checkpoint in the runs directory, if any
    init_steps: int | None = None  # the steps that run trains

    @property
    def state(self) -> str:
        if self.weights_missing is not None:
            return "pretrained weights not found"
        if self.recorded:
            return "recorded"
        if self.step is None and self.init_run is not None:
            if self.init_step is None:
                return "to train, after its pre-training"
            if self.init_step < (self.init_steps or 0):
                return f"to train; pre-training at step {self.init_step} of {self.init_steps}"
            return "to train (pre-trained)"
        if self.step is None:
            return "to train"
        if self.step >= self.steps:
            return "to evaluate"
        return f"at step {self.step} of {self.steps}"


def _checkpoint_step(runs_dir: Path | None, run: str) -> int | None:
    """The step of the newest complete checkpoint of ``run`` under ``runs_dir`` (any training demos)."""
    if runs_dir is None:
        return None
    steps = []
    for run_dir in Path(runs_dir).glob(f"{run}-d*"):
        if (ckpt := latest_checkpoint(run_dir)) is not None:
            steps.append(int(ckpt.name.removeprefix("step-")))
    return max(steps, default=None)


def table_status(
    catalog: Catalog,
    table: str,
    scale: str,
    *,
    seeds: Sequence[int] | None = None,
    records: Path | None = None,
    runs_dir: Path | None = None,
) -> list[EvalStatus]:
    """Every evaluation of ``table`` at ``scale`` (of ``seeds``), in the order ``reproduce`` runs
    them, with what the records and ``runs_dir`` hold of it."""
    jobs, spec, _ = plan_jobs(catalog, table, scale, seeds)
    book = None if records is None else RunRecords(Path(records))
    out = []
    for job in jobs:
        resolved = job.resolved
        run = f"{resolved.name}-{resolved.hash}"
        missing = None
        try:
            weights = weights_digests(catalog, resolved.config.pipeline.model_dump(mode="json")) if book else {}
        except WeightsError as e:
            weights, missing = {}, str(e)
        step = _checkpoint_step(runs_dir, run)
        init = _init_run(catalog, resolved, runs_dir)
        for noise in (job.noise,) if job.noise is not None else spec.eval_noise:
            found, offline = (None, None)
            if book is not None and missing is None:
                found, offline = book.load_on_any_demos(run, noise, resolved.eval_hash, weights)
            summary = (found or {}).get("summary", {})
            cost = (found or {}).get("provenance", {}).get("train_seconds")
            out.append(EvalStatus(
                job.row, job.seed, noise, run, resolved.config.train.steps, found is not None,
                success=summary.get("mean"), episodes=summary.get("episodes"),
                trans_cm=None if offline is None else offline.get("trans_cm"), step=step,
                train_seconds=cost or None,  # 0: a run that was only evaluated here
                weights_missing=missing, **init,
            ))  # fmt: skip
    return out


def _init_run(catalog: Catalog, resolved: Resolved, runs_dir: Path | None) -> dict[str, Any]:
    """The pre-training run ``resolved`` starts from (``train.init_from: entry:NAME``, resolved as
    training resolves it) and its newest checkpoint here; nothing for a row trained from scratch."""
    upstream = catalog.resolve_init(resolved)
    if upstream is None:
        return {}
    run = f"{upstream.name}-{upstream.hash}"
    return {"init_run": run, "init_step": _checkpoint_step(runs_dir, run), "init_steps": upstream.config.train.steps}


def format_status(table: str, scale: str, states: Sequence[EvalStatus]) -> str:
    """A markdown table of ``states`` and what is left: evaluations, runs to train (resumed or
    not) and, where records carry their training time, the runs' recorded cost."""
    lines = [f"# {table} at scale {scale}: status", "",
             "| row | seed | noise | run | state | success | held-out translation |",
             "| --- | --- | --- | --- | --- | --- | --- |"]  # fmt: skip
    for s in states:
        success = "" if s.success is None else f"{100 * s.success:.1f} % ({round(s.success * (s.episodes or 0))} / {s.episodes})"
        trans = "" if s.trans_cm is None else f"{s.trans_cm:.1f} cm"
        seed = "-" if s.seed is None else str(s.seed)
        lines.append(f"| {s.row} | {seed} | {s.noise} | {s.run} | {s.state} | {success} | {trans} |")
    runs: dict[str, list[EvalStatus]] = {}
    for s in states:
        runs.setdefault(s.run, []).append(s)
    unknown = [r for r, ss in runs.items() if ss[0].weights_missing is not None]
    open_runs = {r: ss for r, ss in runs.items() if r not in unknown and not all(s.recorded for s in ss)}
    to_train = [r for r, ss in open_runs.items() if ss[0].step is None]
    resumable = {r: ss[0].step for r, ss in open_runs.items() if ss[0].step is not None and ss[0].step < ss[0].steps}
    pretraining = {ss[0].init_run: ss[0].init_step for r, ss in open_runs.items()
                   if ss[0].step is None and ss[0].init_step is not None and ss[0].init_step < (ss[0].init_steps or 0)}
    recorded = sum(s.recorded for s in states)
    lines += ["", f"{recorded} of {len(states)} evaluations recorded; {len(runs)} runs, of which "
              f"{len(to_train)} to train from the start and {len(resumable)} part-trained here"
              + (f" (newest checkpoints at steps {', '.join(str(v) for v in resumable.values())})" if resumable else "")
              + (f"; {len(pretraining)} of their pre-training runs part-trained here (at steps "
                 f"{', '.join(str(v) for v in pretraining.values())})" if pretraining else "")
              + (f"; {len(unknown)} not known, their pretrained weights not being found" if unknown else "")
              + "."]  # fmt: skip
    for why in dict.fromkeys(s.weights_missing for s in states if s.weights_missing):
        lines.append(f"Not matched against the records: {why}.")
    costs = {s.run: s.train_seconds for s in states if s.train_seconds}
    if costs:
        hours = sum(costs.values()) / 3600
        median = statistics.median(costs.values()) / 60
        lines.append(f"Training time recorded for {len(costs)} of its runs: {hours:.1f} hours in all, a median of "
                     f"{median:.0f} minutes per run (the sum of its step times, on the machines the records name).")  # fmt: skip
    return "\n".join(lines) + "\n"
