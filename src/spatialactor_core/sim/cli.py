"""``spatialactor demos`` and ``spatialactor eval``: argparse subcommands of the simulation.

``add_subcommands(subparsers)`` registers both on the main CLI's subparsers object; each handler
returns an exit code and turns bad input into a one-line error naming the field or file.
Heavy imports (ManiSkill, torch) happen inside the handlers.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from ..errors import SpatialActorError

__all__ = ["add_subcommands", "cmd_demos", "cmd_eval"]

NOISE_CHOICES = ("light", "middle", "heavy", "holes", "flying_pixels", "depth_gaussian")
PERTURB_CHOICES = ("mo_size", "ro_size", "camera_pose")


def _error(msg: str) -> int:
    print(f"error: {msg}", file=sys.stderr)
    return 2


def _check_suite(suite: str) -> str | None:
    from .suites import SUITES

    if suite in SUITES or suite.startswith("SA-"):
        return None
    return f"--suite {suite!r} is not a suite; known: {', '.join(sorted(SUITES))} (or a task id SA-...-v1)"


def cmd_demos(args: argparse.Namespace) -> int:
    """Handler of ``spatialactor demos``."""
    if (msg := _check_suite(args.suite)) is not None:
        return _error(msg)
    if args.per_variation < 1:
        return _error(f"--per-variation must be >= 1, got {args.per_variation}")
    if args.workers < 1:
        return _error(f"--workers must be >= 1, got {args.workers}")
    from .demos import generate_demos

    try:
        summary = generate_demos(args.suite, args.per_variation, args.out, workers=args.workers, seed0=args.seed)
    except ValueError as e:
        return _error(str(e))
    print(json.dumps(summary, indent=2))
    return 0


def _load_policy(spec: str):
    """``(factory, name, camera rig)`` for ``oracle``, ``random`` or a checkpoint path; a
    checkpoint is evaluated with the views and image size it was trained on."""
    from .policies import OraclePolicy, RandomPolicy

    if spec == "oracle":
        return OraclePolicy, "oracle", None
    if spec == "random":
        return RandomPolicy, "random", None
    path = Path(spec)
    if not path.exists():
        raise FileNotFoundError(f"--policy {spec!r}: no such checkpoint file (or use 'oracle' / 'random')")
    from spatialactor_core.policy_io import camera_rig_of, find_checkpoint, load_policy

    ckpt = find_checkpoint(path)
    return (lambda: load_policy(ckpt)), str(path), camera_rig_of(ckpt)


def cmd_eval(args: argparse.Namespace) -> int:
    """Handler of ``spatialactor eval``."""
    if (msg := _check_suite(args.suite)) is not None:
        return _error(msg)
    if args.episodes < 1:
        return _error(f"--episodes must be >= 1, got {args.episodes}")
    try:
        factory, name, camera_rig = _load_policy(args.policy)
    except (FileNotFoundError, SpatialActorError) as e:
        return _error(str(e))
    from .evaluate import evaluate

    out = args.out or f"eval_out/{Path(name).stem}_{args.suite}"
    try:
        summary = evaluate(
            factory, args.suite, episodes=args.episodes, seeds=args.seeds, noise=args.noise,
            perturb=args.perturb, out_dir=out, videos=args.videos, policy_name=name, camera_rig=camera_rig,
        )
    except ValueError as e:
        return _error(str(e))
    print((Path(out) / "results.md").read_text())
    print(f"mean success: {100 * summary.get('mean', 0.0):.1f}%  (results in {out}/results.json)")
    return 0


def add_subcommands(subparsers) -> None:
    """Add ``demos`` and ``eval`` to an ``argparse`` subparsers object."""
    p = subparsers.add_parser(
        "demos",
        help="generate motion-planned keyframe demos for a task suite",
        description="Generate successful motion-planning demos (ManiSkill trajectories + rendered keyframe "
        "observations) for every variation of every task of a suite. Resumable: re-run the same command.",
    )
    p.add_argument("--suite", required=True, help="suite name (core, smoke) or a task id SA-...-v1")
    p.add_argument("--per-variation", type=int, required=True, help="successful demos per task variation")
    p.add_argument("--out", required=True, help="dataset directory (keep it outside git)")
    p.add_argument("--workers", type=int, default=1, help="worker processes (default 1)")
    p.add_argument("--seed", type=int, default=0, help="first seed of the deterministic seed scheme (default 0)")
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
    e.add_argument("--noise", choices=NOISE_CHOICES, default=None, help="eval-time depth noise (default none)")
    e.add_argument("--perturb", choices=PERTURB_CHOICES, default=None, help="Colosseum-style perturbation")
    e.add_argument("--out", default=None, help="output directory (default eval_out/<policy>_<suite>)")
    e.add_argument("--videos", type=int, default=0, help="mp4 videos of the first N episodes per task")
    e.set_defaults(func=cmd_eval)
