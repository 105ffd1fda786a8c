"""What the subcommands of ``spatialactor`` share: the Catalog of the global options, the
resolution options (``--preset``, ``--set``) and the run options (``--data``, ``--runs``, ...).

The core's own commands and plugins' commands alike reach these from their ``spatialactor_add_commands``
hook implementations; nothing here imports the command line itself.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from .catalog import Catalog

__all__ = ["SET_HELP", "add_resolution_args", "add_run_args", "catalog_from_args"]

SET_HELP = (
    "Override one field after resolution: PATH=VALUE (YAML value). A path starting with a slot or "
    "'model' is relative to the pipeline, e.g. fusion.mid_channels=64, model.width=96, train.steps=100. "
    "List the fields with `spatialactor fields model|data|train|eval|SLOT.KIND`."
)


def catalog_from_args(args: argparse.Namespace) -> Catalog:
    """The Catalog for the global options (``--no-plugin``, ``--strict``, ``--registry``); plugins
    that failed to load are warned about on stderr."""
    cat = Catalog.discover(blocked=args.no_plugin, strict=args.strict, user_registries=args.registry)
    for err in cat.report.failed:
        print(f"warning: {err}", file=sys.stderr)
    return cat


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
