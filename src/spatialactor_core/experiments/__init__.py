"""Experiments: train + evaluate registry entries side by side, and reproduce the paper's tables.

A run is identified by its resolved config hash (without the ``eval`` section) and its dataset's
fingerprint (``<runs>/<entry>-<hash>-d<fingerprint>``): an ablation or a table row whose config was
already trained on the same data re-uses the finished run. Its evaluations live in
``eval-<noise>-<eval hash>`` beside it, so other evaluation settings re-use the training; they are
resumable, so re-running a table after an interruption only does what is missing. Run records
(:mod:`.records`) keep the evaluations without the checkpoints, small enough for git, so that a
table can be finished on another machine than the one that began it.

One concern per module: :mod:`.jobs` plans a table's (row, seed, noise) runs, :mod:`.runs` trains
and evaluates them, :mod:`.records` records finished evaluations, :mod:`.rows` aggregates their results over seeds, :mod:`.claims` judges the
paper's claims, :mod:`.report` formats and plots, :mod:`.tables` runs a whole table and writes it,
:mod:`.status` says what a table's campaign has done and what is left, and :mod:`.cli` is
``spatialactor reproduce``.
"""

from .claims import judge_claim
from .jobs import Job, parse_shard, plan_jobs
from .records import RunRecords
from .rows import RowResult, aggregate_rows
from .runs import ensure_demos, eval_dir, evaluate_run, run_ablation, run_row
from .status import EvalStatus, format_status, table_status
from .tables import reproduce_table

__all__ = [
    "EvalStatus", "Job", "RowResult", "RunRecords", "aggregate_rows", "ensure_demos", "eval_dir", "evaluate_run", "format_status",
    "judge_claim", "parse_shard", "plan_jobs", "reproduce_table", "run_ablation", "run_row", "table_status",
]  # fmt: skip
