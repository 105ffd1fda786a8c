"""Running a table's rows: the demonstrations they train on, training (or re-using) each run, and
evaluating it in simulation and on held-out keyframes."""

from __future__ import annotations

import argparse
import warnings
from pathlib import Path
from typing import Any

from ..catalog import Catalog, Resolved
from ..errors import ConfigError
from ..seeds import HELDOUT_SEED0
from .records import RunRecords, weights_digests
from .rows import OFFLINE_METRICS, RowResult

__all__ = ["ensure_demos", "eval_dir", "evaluate_run", "run_ablation", "run_row"]

def ensure_demos(
    suite: str,
    per_variation: int,
    data_root: Path,
    workers: int,
    *,
    heldout: bool = False,
    min_per_task: int | None = None,
    records: RunRecords | None = None,
) -> Path:
    """The demonstration set of ``suite`` under ``data_root`` (``<suite>-pv<N>[-pt<M>][-heldout]``),
    generated (or completed) if needed; ``heldout`` gives a set from seeds no training demo or
    evaluation episode uses; ``min_per_task``: see :func:`~spatialactor_core.sim.demos.generate_demos`.
    With ``records``, the seeds of the demos those records were made on are tried first
    (:meth:`~.records.RunRecords.demo_seeds`). The other sets under ``data_root`` lend the demos
    they share with this one (``reuse_from``: a table's 320 demos per task start from the 64 of
    another table's set, the core suite from the replayable suite's common tasks)."""
    from ..sim.demos import demo_generation, generate_demos

    name = f"{suite}-pv{per_variation}{'' if min_per_task is None else f'-pt{min_per_task}'}{'-heldout' if heldout else ''}"
    out = Path(data_root) / name
    seed0 = HELDOUT_SEED0 if heldout else 0
    seeds_like = records.demo_seeds(demo_generation(seed0)) if records is not None else None
    others = sorted(p.parent for p in Path(data_root).glob("*/manifest.json") if p.parent != out)
    generate_demos(suite, per_variation, out, workers=workers, seed0=seed0, min_per_task=min_per_task,
                   seeds_like=seeds_like, reuse_from=others)  # fmt: skip
    return out


def eval_dir(run_dir: Path, resolved: Resolved, noise: str) -> Path:
    """``<run_dir>/eval-<noise>-<eval hash>``: the run is keyed by the training settings only, each of
    its evaluations by the evaluation settings (:attr:`~spatialactor_core.resolve.Resolved.eval_hash`)."""
    return Path(run_dir) / f"eval-{noise}-{resolved.eval_hash[:8]}"


def evaluate_run(catalog: Catalog, resolved: Resolved, checkpoint: Path, run_dir: Path, noise: str) -> dict[str, Any]:
    """Evaluate a checkpoint on the config's eval protocol at one noise level (resumable)."""
    from ..policy_io import LearnedPolicy, camera_rig_of
    from ..sim.evaluate import checkpoint_identity, evaluate

    ecfg = resolved.config.eval

    def factory() -> LearnedPolicy:
        return LearnedPolicy.load(checkpoint, catalog, device="cpu")

    return evaluate(
        factory, ecfg.suite, ecfg.episodes, list(ecfg.seeds), noise=None if noise == "none" else noise,
        out_dir=eval_dir(run_dir, resolved, noise), policy_name=f"checkpoint:{checkpoint.name}", max_keyframes=ecfg.max_keyframes,
        camera_rig=camera_rig_of(checkpoint), policy_id=checkpoint_identity(checkpoint), exact=ecfg.exact,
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
    device: str | None = None,
    records: RunRecords | None = None,
) -> RowResult:
    """Train (or re-use) one resolved config, then evaluate it at each noise level: success rates
    in simulation, and with ``offline_data`` also keyframe errors on those held-out demos.

    With ``records``, evaluations recorded there for this run are re-used (nothing is trained when
    every one the row needs is recorded), and those made here are recorded."""
    import torch

    from ..data.dataset import KeyframeDataset
    from ..offline import offline_eval_run
    from ..tracking import Tracker, default_tracking_uri
    from ..training.trainer import train

    noises = noises or (resolved.config.eval.noise,)
    cfg = resolved.config
    training_data = KeyframeDataset.for_data(data_dir, cfg.data, views=cfg.pipeline.model.views)
    run = f"{resolved.name}-{resolved.hash}-r{training_data.recipe[:8]}"  # its records' name, on any machine
    heldout_data = KeyframeDataset(offline_data) if offline_data is not None else None
    heldout = heldout_data.recipe if heldout_data is not None else None
    weights = weights_digests(catalog, cfg.pipeline.model_dump(mode="json")) if records is not None else {}
    evals: dict[str, dict[str, Any]] = {}
    errors: dict[str, dict[str, Any]] = {}
    if records is not None:
        for noise in noises:
            if (found := records.load_eval(run, noise, resolved.eval_hash, weights)) is not None:
                evals[noise] = found
            if heldout is not None and (found := records.load_offline(run, noise, heldout, weights)) is not None:
                errors[noise] = found
    complete = len(evals) == len(noises) and (heldout is None or len(errors) == len(noises))
    if records is not None:
        listing = training_data.recipe_listing()
        records.save_recipe(listing, training_data.recipe)
        if heldout_data is not None:
            records.save_recipe(heldout_data.recipe_listing(), heldout)
        if not complete and (note := records.recipe_mismatch(f"{resolved.name}-{resolved.hash}", listing,
                                                            training_data.recipe)):
            warnings.warn(note, stacklevel=2)
    run_dir = str(records.root / run) if complete and records is not None else None
    if not complete:
        result = train(catalog, resolved, data_dir=data_dir, runs_dir=runs_dir, resume=True, tracking_uri=tracking_uri,
                       device=device)  # fmt: skip
        run_dir = str(result.run_dir)
        tail = [float(r["total"]) for r in result.losses[-50:]]
        timed = [float(r["step_seconds"]) for r in result.losses if "step_seconds" in r]
        provenance = {"run_dir": result.run_dir.name, "steps": result.steps, "weights": weights,
                      "final_loss": sum(tail) / len(tail) if tail else None,  # mean of the last 50 steps
                      # the training's cost: the sum of its step times (steps of older checkpoints untimed)
                      "train_seconds": round(sum(timed), 3) if timed else None, "timed_steps": len(timed),
                      "torch_threads": torch.get_num_threads()}  # fmt: skip
        for noise in noises:
            if noise not in evals:
                summary = evaluate_run(catalog, resolved, result.checkpoint, result.run_dir, noise)
                evals[noise] = {"summary": summary}
                if records is not None:
                    results = eval_dir(result.run_dir, resolved, noise) / "results.json"
                    records.save_eval(run, noise, resolved.eval_hash, results, provenance)
            if heldout is not None and noise not in errors:
                errors[noise] = offline_eval_run(result.checkpoint, result.run_dir, offline_data, noise, catalog)
                if records is not None:
                    records.save_offline(run, noise, heldout, errors[noise], provenance)
        tracker = Tracker(
            experiment="spatialactor", run_name=result.run_dir.name,
            tracking_uri=tracking_uri or default_tracking_uri(runs_dir), tags={}, run_id=result.mlflow_run_id,
        )  # fmt: skip
        tracker.log_metrics({f"eval/success_{n}": e["summary"]["mean"] for n, e in evals.items()}, result.steps)
        tracker.log_metrics({f"offline/{k}_{n}": float(e[k]) for n, e in errors.items() for k in OFFLINE_METRICS
                             if k in e}, result.steps)  # fmt: skip
        for noise in noises:
            table = eval_dir(result.run_dir, resolved, noise) / "results.md"
            if table.is_file():
                tracker.log_artifact(table, f"eval-{noise}")
    summaries = {n: evals[n]["summary"] for n in noises}
    return RowResult(
        resolved.name, resolved.hash, resolved.toggles, {n: (s["mean"], s["std"]) for n, s in summaries.items()},
        run_dir, per_seed={n: {int(k): v for k, v in summaries[n].get("per_seed", {}).items()} for n in noises},
        run_dirs=(run_dir,),
        episodes={n: int(summaries[n].get("episodes", 0)) for n in noises},
        offline={n: {k: (float(e[k]), 0.0) for k in OFFLINE_METRICS if k in e} for n, e in errors.items()},
        recorded=tuple(n for n in noises if "provenance" in evals[n]),
        sources=tuple(sorted({_source(e["provenance"]) for e in (*evals.values(), *errors.values()) if "provenance" in e})),
    )  # fmt: skip


def _source(provenance: dict[str, Any]) -> str:
    """``"<commit> on <machine>"`` of a run record."""
    return f"{(provenance.get('commit') or 'unknown commit')[:12]} on {provenance.get('machine', 'an unknown machine')}"


def run_ablation(catalog: Catalog, base: Resolved, ablated: Resolved, args: argparse.Namespace) -> int:
    """``spatialactor ablate`` without ``--dry-run``: train and evaluate both, print one table."""
    from .report import format_rows

    from ..devices import resolve_device
    from ..outdirs import check_output_dir
    from ..tracking import check_tracking_uri

    if args.data is None:
        raise ConfigError("ablate: --data DIR (demonstrations from `spatialactor demos`) is needed to train")
    resolve_device(args.device)  # all before the first row trains
    check_output_dir(args.runs, "--runs")
    if args.tracking_uri is not None:
        check_tracking_uri(args.tracking_uri)
    noises = tuple(args.noise) if args.noise else (base.config.eval.noise,)
    rows = [
        run_row(catalog, r, data_dir=args.data, runs_dir=args.runs, noises=noises, tracking_uri=args.tracking_uri,
                device=args.device)  # fmt: skip
        for r in (base, ablated)
    ]
    print(format_rows(rows, noises))
    return 0
