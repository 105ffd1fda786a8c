"""``spatialactor demos``, ``eval`` and ``trace``: argparse subcommands of the simulation.

Both are added through the ``spatialactor_add_commands`` hook, like any plugin's commands; each
handler returns an exit code and turns bad input into a one-line error naming the field or file.
Heavy imports (ManiSkill, torch) happen inside the handlers.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from ..errors import SpatialActorError
from ..hookspecs import hookimpl

__all__ = ["cmd_demos", "cmd_eval", "cmd_trace", "default_eval_dir", "spatialactor_add_commands"]

NOISE_CHOICES = ("light", "middle", "heavy", "holes", "flying_pixels", "depth_gaussian")
PERTURB_CHOICES = ("mo_size", "ro_size", "camera_pose")


def _error(msg: str) -> int:
    print(f"error: {msg}", file=sys.stderr)
    return 2


def _check_suite(suite: str) -> str | None:
    from ..suites import SUITES

    if suite in SUITES or suite.startswith("SA-"):
        return None
    return f"--suite {suite!r} is not a suite; known: {', '.join(sorted(SUITES))} (or a task id SA-...-v1)"


def cmd_demos(args: argparse.Namespace) -> int:
    """Handler of ``spatialactor demos``: every argument is checked before anything is written."""
    if (msg := _check_suite(args.suite)) is not None:
        return _error(msg)
    if args.per_variation < 1:
        return _error(f"--per-variation must be >= 1, got {args.per_variation}")
    if args.min_per_task is not None and args.min_per_task < 1:
        return _error(f"--min-per-task must be >= 1, got {args.min_per_task}")
    if args.workers < 1:
        return _error(f"--workers must be >= 1, got {args.workers}")
    from ..outdirs import check_output_dir
    from .demos import generate_demos

    try:
        check_output_dir(args.out, "--out")
        summary = generate_demos(args.suite, args.per_variation, args.out, workers=args.workers, seed0=args.seed,
                                 min_per_task=args.min_per_task, exact=not args.no_exact,
                                 reuse_from=args.reuse_from)  # fmt: skip
    except (ValueError, SpatialActorError) as e:
        return _error(str(e))
    print(json.dumps(summary, indent=2))
    return 0


def _load_policy(spec: str, args: argparse.Namespace):
    """``(factory, name, camera rig, checkpoint)`` for ``oracle``, ``random`` or a checkpoint path
    (``checkpoint`` None for the first two); a checkpoint is evaluated with the views and image
    size it was trained on, its kinds from the plugins the global options select."""
    from .policies import OraclePolicy, RandomPolicy

    if spec == "oracle":
        return OraclePolicy, "oracle", None, None
    if spec == "random":
        return RandomPolicy, "random", None, None
    path = Path(spec)
    if not path.exists():
        raise FileNotFoundError(f"--policy {spec!r}: no such checkpoint file (or use 'oracle' / 'random')")
    from ..checkpoints import find_checkpoint
    from ..cli_args import catalog_from_args
    from ..devices import resolve_device
    from ..policy_io import LearnedPolicy, camera_rig_of

    ckpt = find_checkpoint(path)
    device = str(resolve_device(args.device))
    catalog = catalog_from_args(args) if hasattr(args, "no_plugin") else None
    return (lambda: LearnedPolicy.load(ckpt, catalog, device=device)), str(path), camera_rig_of(ckpt), ckpt


def default_eval_dir(checkpoint: Path, suite: str, noise: str | None, perturb: str | None) -> Path:
    """Where ``eval`` without ``--out`` writes a checkpoint's evaluation: under the run directory it
    belongs to (``<run>/eval/<checkpoint>-<suite>-<noise>[-<perturb>]``), or under a standalone
    checkpoint directory itself (``<checkpoint>/eval/<suite>-<noise>[-<perturb>]``); never into the
    working directory."""
    checkpoint = Path(checkpoint)
    tail = f"{suite}-{noise or 'none'}" + (f"-{perturb}" if perturb else "")
    if checkpoint.parent.name == "checkpoints":
        return checkpoint.parent.parent / "eval" / f"{checkpoint.name}-{tail}"
    return checkpoint / "eval" / tail


def cmd_eval(args: argparse.Namespace) -> int:
    """Handler of ``spatialactor eval``: every argument is checked before an episode runs."""
    if (msg := _check_suite(args.suite)) is not None:
        return _error(msg)
    if args.episodes < 1:
        return _error(f"--episodes must be >= 1, got {args.episodes}")
    if args.max_keyframes < 1:
        return _error(f"--max-keyframes must be >= 1, got {args.max_keyframes}")
    from ..outdirs import check_output_dir
    from .evaluate import checkpoint_identity, evaluate

    noise = None if args.noise == "none" else args.noise
    try:
        if args.out is not None:
            check_output_dir(args.out, "--out")
        factory, name, camera_rig, ckpt = _load_policy(args.policy, args)
        if args.out is None and ckpt is None:
            return _error(f"--out is required with --policy {args.policy} (a checkpoint's evaluation defaults to "
                          "<run>/eval/<checkpoint>-<suite>-<noise> under its run directory)")  # fmt: skip
        out = Path(args.out) if args.out is not None else default_eval_dir(ckpt, args.suite, noise, args.perturb)
        check_output_dir(out, "--out" if args.out is not None else "evaluation directory (default of --out)")
        summary = evaluate(
            factory, args.suite, episodes=args.episodes, seeds=args.seeds, noise=noise, perturb=args.perturb,
            out_dir=out, videos=args.videos, policy_name=name, camera_rig=camera_rig, max_keyframes=args.max_keyframes,
            policy_id=checkpoint_identity(ckpt) if ckpt is not None else None, exact=not args.no_exact,
        )  # fmt: skip
    except (FileNotFoundError, ValueError, SpatialActorError) as e:
        return _error(str(e))
    print((out / "results.md").read_text())
    print(f"mean success: {100 * summary.get('mean', 0.0):.1f}%  (results in {out / 'results.json'})")
    return 0


def cmd_trace(args: argparse.Namespace) -> int:
    """Handler of ``spatialactor trace``: writes ``trace.json`` and ``trace.md`` beside the results."""
    if args.limit is not None and args.limit < 1:
        return _error(f"--limit must be >= 1, got {args.limit}")
    if args.translation_tolerance <= 0 or args.rotation_tolerance <= 0:
        return _error("--translation-tolerance and --rotation-tolerance must be > 0")
    from .episode_store import atomic_write_json
    from .trace import trace_evaluation, trace_markdown

    try:
        trace = trace_evaluation(args.results, translation_tolerance=args.translation_tolerance / 100,
                                 rotation_tolerance_deg=args.rotation_tolerance, limit=args.limit)  # fmt: skip
    except (ValueError, SpatialActorError) as e:
        return _error(str(e))
    out = Path(args.results)
    atomic_write_json(out / "trace.json", trace)
    markdown = trace_markdown(trace)
    (out / "trace.md").write_text(markdown)
    print(markdown)
    print(f"per-episode comparison in {out / 'trace.json'}")
    return 0


@hookimpl
def spatialactor_add_commands(subparsers: argparse._SubParsersAction) -> None:
    """Add ``demos``, ``eval`` and ``trace``."""
    p = subparsers.add_parser(
        "demos",
        help="generate motion-planned keyframe demos for a task suite",
        description="Generate successful motion-planning demos (ManiSkill trajectories + rendered keyframe "
        "observations) for every variation of every task of a suite. Resumable: re-run the same command.",
    )
    p.add_argument("--suite", required=True, help="suite name (core, smoke) or a task id SA-...-v1")
    p.add_argument("--per-variation", type=int, required=True, help="successful demos per task variation")
    p.add_argument("--min-per-task", type=int, default=None,
                   help="at least this many demos per task (more per variation for tasks with few variations)")
    p.add_argument("--out", required=True, help="dataset directory (keep it outside git)")
    p.add_argument("--workers", type=int, default=1, help="worker processes (default 1)")
    p.add_argument("--seed", type=int, default=0, help="first seed of the deterministic seed scheme (default 0)")
    p.add_argument("--reuse-from", action="append", default=[], metavar="DIR",
                   help="another demo set of the same generation (seed, cameras, exactness) whose demos this one "
                        "shares, hard-linked instead of generated again (repeatable; other generations are skipped)")
    p.add_argument("--no-exact", action="store_true",
                   help="skip the scene rebuild at every reset (~0.2 s per demo faster; the demos then depend on "
                        "how they fell to workers, so two runs of the command may differ slightly)")
    p.set_defaults(func=cmd_demos)

    e = subparsers.add_parser(
        "eval",
        help="evaluate a policy on a task suite in ManiSkill",
        description="Closed-loop keyframe evaluation: success at any step, mean and std over seeds, per "
        "variation. Resumable: re-run the same command with the same --out.",
    )
    e.add_argument("--policy", required=True, help="checkpoint path, or 'oracle' (demo replay) or 'random'")
    e.add_argument("--suite", required=True, help="suite name (core, smoke) or a task id SA-...-v1")
    e.add_argument("--episodes", type=int, default=25, help="episodes per task and seed (default 25)")
    e.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2], help="evaluation seeds (default 0 1 2)")
    e.add_argument("--noise", choices=("none", *NOISE_CHOICES), default=None,
                   help="eval-time depth noise (default none, clean depth, as `ablate --noise none`)")
    e.add_argument("--perturb", choices=PERTURB_CHOICES, default=None, help="Colosseum-style perturbation")
    e.add_argument("--out", default=None,
                   help="output directory; required for oracle and random. Default for a checkpoint: "
                   "<run>/eval/<checkpoint>-<suite>-<noise>[-<perturb>] in its run directory "
                   "(<checkpoint>/eval/... for a standalone checkpoint), never the working directory")
    e.add_argument("--max-keyframes", type=int, default=25,
                   help="keyframe steps per episode (default 25, the default of a config's eval.max_keyframes)")
    e.add_argument("--device", default="cpu",
                   help="torch device of a checkpoint policy (default cpu, as ablate and reproduce evaluate)")
    e.add_argument("--videos", type=int, default=0, help="mp4 videos of the first N episodes per task")
    e.add_argument("--no-exact", action="store_true",
                   help="keep the scene between episodes instead of rebuilding it at every reset (~0.2 s per "
                        "episode faster; an episode then depends slightly on those before it, so a resumed "
                        "evaluation may differ from an uninterrupted one)")
    e.set_defaults(func=cmd_eval)

    t = subparsers.add_parser(
        "trace",
        help="compare an evaluation's episodes with the demonstrations of the same scenes",
        description="Plan the motion-planning solution of every evaluated episode's scene again and compare "
        "the executed keyframes with its keyframes: where and why failed episodes left the demonstration. "
        "Writes trace.json and trace.md into the evaluation directory.",
    )
    t.add_argument("results", help="an evaluation directory (the --out of `spatialactor eval`)")
    t.add_argument("--limit", type=int, default=None, help="trace only the first N episodes")
    t.add_argument("--translation-tolerance", type=float, default=5.0,
                   help="cm from the demo's keyframe beyond which an episode has left it (default 5)")
    t.add_argument("--rotation-tolerance", type=float, default=45.0,
                   help="degrees, modulo the gripper's half turn, beyond which it has left it (default 45)")
    t.set_defaults(func=cmd_trace)
