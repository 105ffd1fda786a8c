"""``spatialactor train``: thin argument parsing around :func:`~.trainer.train`."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

__all__ = ["add_resolution_args", "add_run_args", "add_subcommands"]

SET_HELP = (
    "Override one field after resolution: PATH=VALUE (YAML value). A path starting with a slot or "
    "'model' is relative to the pipeline, e.g. fusion.mid_channels=64, model.width=96, train.steps=100. "
    "List the fields with `spatialactor fields model|data|train|eval|SLOT.KIND`."
)


def add_resolution_args(p: argparse.ArgumentParser) -> None:
    """``--preset`` and ``--set``, shared by every command that resolves a registry entry."""
    p.add_argument(
        "--preset", default="paper", help="Model-size preset: 'paper' (as written) or one from registry.yaml, e.g. 'tiny'."
    )
    p.add_argument("--set", action="append", default=[], metavar="PATH=VALUE", help=SET_HELP)


def add_run_args(p: argparse.ArgumentParser, *, data_required: bool = True) -> None:
    """Where data and runs live, and how to track them."""
    p.add_argument(
        "--data", type=Path, required=data_required, default=None,
        help="Demonstration directory written by `spatialactor demos`.",
    )  # fmt: skip
    p.add_argument("--runs", type=Path, default=Path("runs"), help="Runs directory (checkpoints, mlflow.db).")
    p.add_argument("--resume", action="store_true", help="Continue an interrupted run from its last checkpoint.")
    p.add_argument("--tracking-uri", default=None, help="mlflow tracking URI (default: sqlite in the runs directory).")
    p.add_argument("--device", default=None, help="torch device (default: cuda if available, else cpu).")


def cmd_train(args: argparse.Namespace) -> int:
    from ..cli import catalog_from_args
    from .trainer import train

    cat = catalog_from_args(args)
    resolved = cat.resolve(args.name, preset=args.preset, sets=args.set)
    result = train(
        cat, resolved, data_dir=args.data, runs_dir=args.runs, resume=args.resume,
        tracking_uri=args.tracking_uri, device=args.device,
    )  # fmt: skip
    last = result.losses[-1]["total"] if result.losses else float("nan")
    verb = "re-used finished run" if result.reused else "trained"
    print(f"{verb} {resolved.name} ({resolved.hash}) for {result.steps} steps; final loss {last:.4f}")
    print(f"checkpoint: {result.checkpoint}")
    print(f"mlflow run {result.mlflow_run_id} in {args.tracking_uri or 'sqlite:///' + str(args.runs / 'mlflow.db')}")
    return 0


def add_subcommands(sub: Any) -> None:
    p = sub.add_parser(
        "train",
        help="Train a registry entry on local demonstrations (LAMB, warm-up + cosine, SE(3) aug).",
        description="Resolve NAME, then train it; checkpoints are written atomically every "
        "train.checkpoint_every steps and a killed run continues with --resume.",
    )
    p.add_argument("name", help="Registry entry.")
    add_resolution_args(p)
    add_run_args(p)
    p.set_defaults(func=cmd_train)
