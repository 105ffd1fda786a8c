"""``spatialactor train``: thin argument parsing around :func:`~.trainer.train`, added through the
``spatialactor_add_commands`` hook like any plugin's command."""

from __future__ import annotations

import argparse

from ..cli_args import add_resolution_args, add_run_args, catalog_from_args
from ..hookspecs import hookimpl

__all__ = ["cmd_train", "spatialactor_add_commands"]


def cmd_train(args: argparse.Namespace) -> int:
    """Handler of ``spatialactor train``."""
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


@hookimpl
def spatialactor_add_commands(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "train",
        help="Train a registry entry on local demonstrations (LAMB, warm-up + cosine, SE(3) aug).",
        description="Resolve NAME, then train it; checkpoints are written atomically every "
        "train.checkpoint_every steps and a killed run continues with --resume.",
    )
    p.add_argument("name", help="Registry entry.")
    add_resolution_args(p)
    add_run_args(p)
    p.set_defaults(func=cmd_train)
