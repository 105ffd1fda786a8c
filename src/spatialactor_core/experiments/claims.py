"""The paper's claims (``registry.yaml`` tables' ``claims``) judged against the measured rows."""

from __future__ import annotations

import math
from typing import Any

from ..config.registry_specs import ClaimSpec
from ..errors import ConfigError
from .rows import RowResult

__all__ = ["MIN_TRAINING_SEEDS", "episode_spread", "format_claims", "judge_claim"]

#: Training seeds a verdict needs: the paper's three. With two, the ddof-0 spread is half their
#: difference, so a gap of one seed's noise already reads as a verdict.
MIN_TRAINING_SEEDS = 3


def episode_spread(row: RowResult, noise: str) -> float:
    """The binomial standard deviation sqrt(p (1 - p) / n) of one evaluation of ``row`` at ``noise``.

    ``p`` is the row's mean success rate and ``n`` the episodes of one seed's evaluation (the
    row's episodes over its seeds); 0 when the row does not say how many episodes it ran.
    """
    episodes = row.episodes.get(noise, 0)
    if not episodes:
        return 0.0
    p, n = row.success[noise][0], episodes / max(1, len(row.per_seed.get(noise, {})))
    return math.sqrt(p * (1 - p) / n)


def judge_claim(
    claim: ClaimSpec | dict[str, Any],
    rows: list[RowResult],
    reference_cm: float | None = None,
    training_seeds: int | None = None,
) -> dict[str, Any]:
    """A paper claim ``{text, better, than, noise}`` checked against the measured rows.

    Success rates decide: the claim reproduces when ``better`` beats ``than`` by more than the
    seeds' combined spread (sqrt(std_a^2 + std_b^2)), is contradicted when it loses by more, and
    is inconclusive otherwise; when both rows score 0 % it is untested. A row's spread is at least
    the sampling error of one seed's evaluation (:func:`episode_spread`): three seeds that happen to
    score alike on 30 episodes each do not make the rate exact. The held-out translation
    errors, when measured, are judged the same way (lower is better) as supporting evidence. When
    neither row beats ``reference_cm`` (the task-mean predictor's error) both verdicts are
    untested: models that have not learned to localise say nothing about the paper's claim. So
    are both when the rows come from fewer than :data:`MIN_TRAINING_SEEDS` training seeds: one seed
    has no spread to judge by, and two give a spread of half their difference.

    Raises:
        ConfigError: the claim names a row the table does not have.
    """
    claim = ClaimSpec.model_validate(claim).model_dump()
    by_name = {r.name: r for r in rows}
    missing = [n for n in (claim["better"], claim["than"]) if n not in by_name]
    if missing:
        raise ConfigError(f"claim {claim['text']!r} names row(s) {', '.join(missing)} that the table does not have")
    a, b, noise = by_name[claim["better"]], by_name[claim["than"]], claim["noise"]

    def verdict(diff: float, spread: float) -> str:
        if diff > spread:
            return "reproduces"
        if diff < -spread:
            return "contradicted"
        return "inconclusive"

    (ma, sa), (mb, sb) = a.success[noise], b.success[noise]
    sa, sb = max(sa, episode_spread(a, noise)), max(sb, episode_spread(b, noise))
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
    if training_seeds is not None and training_seeds < MIN_TRAINING_SEEDS:
        few = f"untested ({training_seeds} training seed{'s' * (training_seeds > 1)}; {MIN_TRAINING_SEEDS} needed)"
        out["verdict"] = few
        if "offline_verdict" in out:
            out["offline_verdict"] = few
    return out


def format_claims(judged: list[dict[str, Any]]) -> str:
    """The judged claims as a markdown table."""
    lines = ["| paper's claim | noise | success (%), ours | verdict | held-out translation error (cm) | verdict |",
             "| --- | --- | --- | --- | --- | --- |"]  # fmt: skip
    for c in judged:
        success = " vs ".join(f"{100 * v:.1f}" for v in c["success"])
        trans = " vs ".join(f"{v:.1f}" for v in c["trans_cm"]) if "trans_cm" in c else "-"
        lines.append(f"| {c['text']} | {c['noise']} | {success} | {c['verdict']} | {trans} | {c.get('offline_verdict', '-')} |")
    return "\n".join(lines)
