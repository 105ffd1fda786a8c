"""A table row's results: per run, and over the training seeds of a row (mean and std)."""

from __future__ import annotations

from dataclasses import dataclass, field

from ..offline import OFFLINE_METRICS
from .jobs import Job

__all__ = ["OFFLINE_METRICS", "RowResult", "aggregate_rows"]


@dataclass(frozen=True)
class RowResult:
    """One table row (a config, trained once per seed) and its success rates per noise level."""

    name: str
    hash: str
    toggles: tuple[str, ...]
    success: dict[str, tuple[float, float]]  # noise -> (mean, std over seeds)
    run_dir: str
    per_seed: dict[str, dict[int | None, float]] = field(default_factory=dict)  # noise -> seed -> success
    run_dirs: tuple[str, ...] = ()
    episodes: dict[str, int] = field(default_factory=dict)  # noise -> episodes behind the mean
    # noise -> held-out keyframe errors (``spatialactor_core.offline``): metric -> (mean, std over seeds)
    offline: dict[str, dict[str, tuple[float, float]]] = field(default_factory=dict)
    # the noise levels whose evaluation was re-used from run records (``experiments.records``), per run
    recorded: tuple[str, ...] = ()
    # where those recorded evaluations were measured: "<commit> on <machine>", one per distinct pair
    sources: tuple[str, ...] = ()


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
                # a metric every run has (records older than a metric lack it)
                values = {k: [r.offline[n][k][0] for _, r in at[n]] for k in OFFLINE_METRICS
                          if all(k in r.offline[n] for _, r in at[n])}  # fmt: skip
                offline[n] = {k: (float(np.mean(v)), float(np.std(v))) for k, v in values.items()}
        out.append(RowResult(
            name, first.hash, first.toggles, success, first.run_dir, per_seed=per_seed,
            run_dirs=tuple(r.run_dir for _, r in mine),
            episodes={n: sum(r.episodes.get(n, 0) for _, r in at[n]) for n in noises}, offline=offline,
            recorded=tuple(n for _, r in mine for n in r.recorded),
            sources=tuple(sorted({src for _, r in mine for src in r.sources})),
        ))  # fmt: skip
    return out
