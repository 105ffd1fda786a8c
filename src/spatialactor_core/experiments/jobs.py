"""Planning a table: every (row, seed) job, or (row, seed, noise) when rows train under their
evaluation noise, and the shards that split them."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace

from ..catalog import Catalog, Resolved
from ..config.registry_specs import ScaleSpec, TableSpec
from ..errors import ConfigError

__all__ = ["Job", "parse_shard", "plan_jobs"]


@dataclass(frozen=True)
class Job:
    """One (row, seed) of a table, or (row, seed, noise) when the table trains under its
    evaluation noise: a resolved config that is trained once and evaluated."""

    row: str
    seed: int | None
    resolved: Resolved
    noise: str | None = None  # the one noise level this run is trained and evaluated at; None: every level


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


def plan_jobs(
    catalog: Catalog, table: str, scale: str, seeds: Sequence[int] | None = None
) -> tuple[list[Job], TableSpec, ScaleSpec]:
    """Every (row, seed) job of ``table`` at ``scale``, seed-major (all rows of seed 0 come first);
    with ``seeds``, only those of the scale's training seeds (an interim table, or a campaign that
    finishes one seed of every table before the next).

    A scale with ``seeds: [s, ...]`` trains every row once per seed (``train.seed=s``) and
    evaluates that run on evaluation seed ``s``; the table reports mean and std over seeds. A
    scale without ``seeds`` trains each row once and the spread is over the evaluation seeds. A
    table's ``set`` applies after the scale's; its ``row_set`` (the few-shot data budget) applies
    last and to the rows only: a row's ``train.init_from: entry:NAME`` run is resolved without it.

    A table with ``train_noise: matched`` trains every row once per evaluation noise level, under
    that noise, and evaluates each run at its own level only, as the reference code does (it adds
    the configured noise in its training update and reads it back from the checkpoint to evaluate).
    Otherwise one clean-trained run per row is evaluated at every level.

    Raises:
        ConfigError: an unknown table or scale (the known ones are listed), or ``seeds`` that are
            not training seeds of the scale.
    """
    rf = catalog.registry_file
    spec = rf.tables.get(table)
    if spec is None:
        raise ConfigError(f"unknown table {table!r}; tables: {', '.join(sorted(rf.tables))}")
    scale_spec = rf.scales.get(scale)
    if scale_spec is None:
        raise ConfigError(f"unknown scale {scale!r}; scales: {', '.join(sorted(rf.scales))}")
    sets = [*scale_spec.set, *spec.set]  # the table's after the scale's
    planned: list[int | None] = list(scale_spec.seeds or [None])
    if seeds is not None:
        unknown = sorted(set(seeds) - set(scale_spec.seeds or []))
        if unknown:
            raise ConfigError(
                f"--seeds {' '.join(map(str, unknown))}: scale {scale!r} trains with seeds {list(scale_spec.seeds or [])}"
            )
        planned = [s for s in planned if s in set(seeds)]
    levels: list[str | None] = list(spec.eval_noise) if spec.train_noise == "matched" else [None]
    row_scale_sets = spec.scale_sets.get(scale, {})
    jobs = []
    for seed in planned:
        seed_sets = [] if seed is None else [f"train.seed={seed}", f"eval.seeds=[{seed}]"]
        for name in spec.rows:
            for level in levels:
                noise_sets = [] if level is None else [f"train.noise={level}", f"eval.noise={level}"]
                resolved = catalog.resolve(name, preset=scale_spec.preset,
                                           sets=[*sets, *seed_sets, *noise_sets, *spec.row_set, *row_scale_sets.get(name, ())])
                jobs.append(Job(name, seed, replace(resolved, init_sets=tuple(sets + seed_sets)), level))
    seen: dict[tuple[str, str | None], str] = {}
    for job in jobs:
        if (other := seen.setdefault((job.resolved.hash, job.noise), job.row)) != job.row:
            raise ConfigError(
                f"table {table!r} at scale {scale!r}: rows {other!r} and {job.row!r} are the same run (config hash "
                f"{job.resolved.hash}): the scale's set overwrites what tells them apart; give the rows their settings "
                f"under scale_sets.{scale} of the table"
            )
    return jobs, spec, scale_spec
