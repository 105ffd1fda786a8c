"""``spatialactor reproduce``: a paper table at a scale, added through the ``spatialactor_add_commands`` hook."""

from __future__ import annotations

import argparse
import os
from pathlib import Path

from ..cli_args import catalog_from_args
from ..errors import ConfigError
from ..hookspecs import hookimpl
from .jobs import parse_shard
from .tables import reproduce_table

__all__ = ["cmd_reproduce", "spatialactor_add_commands"]


def cmd_reproduce(args: argparse.Namespace) -> int:
    """Handler of ``spatialactor reproduce``."""
    from ..outdirs import check_output_dir
    from ..tracking import check_tracking_uri

    tables = args.table
    if args.status:  # reads the records and the runs directory only
        from .status import format_status, table_status

        catalog = catalog_from_args(args)  # one process for several tables: a campaign asks about all at once
        texts = [format_status(table, args.scale, table_status(catalog, table, args.scale, seeds=args.seeds,
                                                               records=args.records, runs_dir=args.runs))
                 for table in tables]  # fmt: skip
        print("\n".join(texts), end="")
        return 0
    if len(tables) > 1:
        raise ConfigError(f"reproduce: tables {', '.join(tables)}: one at a time (several only with --status)")
    (table,) = tables
    shard = parse_shard(args.shard)
    for flag, path in (("--data-root", args.data_root), ("--runs", args.runs), ("--results", args.results),
                       ("--records", args.records)):
        if path is not None:
            check_output_dir(path, flag)  # before any demo is generated
    if args.tracking_uri is not None:
        check_tracking_uri(args.tracking_uri)
    if args.worker and "OMP_NUM_THREADS" not in os.environ:
        print("worker: set OMP_NUM_THREADS (cores / workers) when workers run side by side: each would take every core")
    if shard[1] > 1 and "OMP_NUM_THREADS" not in os.environ:
        # N shards side by side each taking every core run about 10x slower per step than one
        torch_threads = max(1, (os.cpu_count() or 1) // shard[1])
        import torch

        torch.set_num_threads(torch_threads)
        print(f"shard {shard[0]}/{shard[1]}: {torch_threads} torch thread(s) (set OMP_NUM_THREADS to choose)")
    path = reproduce_table(
        catalog_from_args(args), table, args.scale, data_root=args.data_root, runs_dir=args.runs,
        results_dir=args.results, workers=args.workers, tracking_uri=args.tracking_uri, shard=shard,
        seeds=args.seeds, records=args.records, demos_only=args.demos_only, worker=args.worker,
    )  # fmt: skip
    if args.demos_only:
        print(f"the demos of {table} at scale {args.scale} are in {args.data_root}")
    elif args.worker:
        print(f"worker of {table} done (jobs held by other workers left to them); run without --worker to write the table")
    elif path is None:
        print(f"shard {shard[0]}/{shard[1]} of {table} done; run without --shard to write the table")
    else:
        print(path.read_text())
    return 0


@hookimpl
def spatialactor_add_commands(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("reproduce", help="Run every row of a paper table; write benchmarks/results/<table>.{json,md,png}.")
    p.add_argument("table", nargs="+", metavar="TABLE",
                   help="Table name from registry.yaml's `tables` (e.g. ablation, noise); several with --status.")
    p.add_argument("--scale", default="smoke", help="smoke, cpu or paper (registry.yaml's `scales`).")
    p.add_argument("--data-root", type=Path, default=Path("data"), help="Where demonstration sets are generated.")
    p.add_argument("--runs", type=Path, default=Path("runs"), help="Runs directory (checkpoints, mlflow.db).")
    p.add_argument("--results", type=Path, default=Path("benchmarks/results"), help="Where the table is written.")
    p.add_argument("--workers", type=int, default=2, help="Demo-generation processes.")
    p.add_argument("--tracking-uri", default=None, help="mlflow tracking URI (default: sqlite in the runs directory).")
    p.add_argument("--shard", default=None, metavar="I/N",
                   help="Run only jobs I, I+N, ... (seed-major) and write no table; N processes split a table.")
    p.add_argument("--worker", action="store_true",
                   help="Run every job no other process holds (a lock per run in the runs directory) and write no "
                        "table: N workers split a table as they go, whatever their runs cost.")
    p.add_argument("--seeds", type=int, nargs="+", default=None, metavar="S",
                   help="Only these of the scale's training seeds (an interim table; one seed judges no claim).")
    p.add_argument("--records", type=Path, default=None, metavar="DIR",
                   help="Run records to re-use and extend (small json files, meant for git): a campaign that spans "
                        "machines carries its finished evaluations forward without checkpoints.")
    p.add_argument("--demos-only", action="store_true",
                   help="Generate (or complete) the table's demo sets, training and held-out, and stop: before "
                        "shards start, so that two processes never write one demo set.")
    p.add_argument("--status", action="store_true",
                   help="Say what is recorded (--records), in training here (--runs) and left of each table given, and "
                        "stop: generates, trains and locks nothing.")
    p.set_defaults(func=cmd_reproduce)
