"""The ``spatialactor`` command line: parse, build a Catalog, call the Python API, print.

Every subcommand comes from a ``spatialactor_add_commands`` hook implementation, the core's own
as well as plugins' (the way pytest registers its own options): this module's (``plugins``,
``check``, ``registry``, ``ablate``, ``fields``), then those of the simulation, training,
experiments and quickstart modules (:data:`CORE_COMMANDS`), then the installed plugins'.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path
from types import ModuleType
from typing import Any

import yaml

from . import quickstart
from .catalog import Resolved
from .cli_args import add_resolution_args, add_run_args, catalog_from_args
from .config.registry_file import flatten
from .errors import PluginError, SpatialActorError
from .experiments import cli as experiment_commands
from .hookspecs import hookimpl
from .plugins import make_plugin_manager
from .sim import cli as sim_commands
from .training import cli as train_commands

__all__ = ["CORE_COMMANDS", "build_parser", "main", "spatialactor_add_commands"]

EXIT_ERROR = 2
EXIT_FAILED = 1  # a check failed (``check``), or a plugin failed to load (``plugins``)


# -- plugins -----------------------------------------------------------------------------------


def cmd_plugins(args: argparse.Namespace) -> int:
    cat = catalog_from_args(args)
    print("plugins:")
    for info in cat.report.loaded:
        print(f"  {info.name:<16} {info.distribution} {info.version}  ({info.module})")
    for name in cat.report.blocked:
        print(f"  {name:<16} blocked")
    failed = [*cat.report.failed, *getattr(args, "command_failures", [])]
    for err in failed:
        print(f"  FAILED: {err}")
    print("kinds:")
    from .config.base import SLOTS

    for slot in SLOTS:
        kinds = [f"{k} [{cat.components.entry(slot, k).plugin}]" for k in cat.components.kinds(slot)]
        print(f"  {slot:<13} {', '.join(kinds) or '-'}")
    print("ablation toggles:")
    for toggle in cat.ablations:
        print(f"  {toggle.name:<10} [{toggle.plugin}] {toggle.doc}")
    return EXIT_FAILED if failed else 0


def cmd_check(args: argparse.Namespace) -> int:
    from .contract import run_checks, select_kinds

    cat = catalog_from_args(args)
    results = run_checks(cat, select_kinds(cat, args.kinds, args.dist))
    for entry, failure in results:
        print(f"PASS {entry.slot}.{entry.kind} [{entry.distribution}]" if failure is None else f"FAIL {failure}")
    failed = sum(f is not None for _, f in results)
    print(f"{len(results) - failed} passed, {failed} failed")
    return EXIT_FAILED if failed else 0


# -- registry ----------------------------------------------------------------------------------


def cmd_registry_list(args: argparse.Namespace) -> int:
    cat = catalog_from_args(args)
    rf = cat.registry_file
    for name in cat.entries():
        entry = rf.entries[name]
        cite = f"{entry.paper.table}: {entry.paper.row}" if entry.paper else "-"
        base = f"base={entry.base}" if entry.base else "root"
        toggles = f" ablate={entry.ablate}" if entry.ablate else ""
        print(f"{name:<28} {base:<24}{toggles}  [{cite}]")
    return 0


def _dump(resolved: Resolved) -> str:
    body = resolved.config.model_dump(mode="json")
    header = {"name": resolved.name, "hash": resolved.hash, "preset": resolved.preset, "ablate": list(resolved.toggles)}
    if resolved.sets:
        header["set"] = list(resolved.sets)
    return yaml.safe_dump({**header, "config": body}, sort_keys=False)


def cmd_registry_show(args: argparse.Namespace) -> int:
    cat = catalog_from_args(args)
    resolved = cat.resolve(args.name, preset=args.preset, sets=args.set)
    if args.json:
        print(json.dumps({"name": resolved.name, "hash": resolved.hash, "config": resolved.config.model_dump(mode="json")}, indent=2))
    else:
        print(_dump(resolved), end="")
    return 0


# -- ablate ------------------------------------------------------------------------------------


def config_diff(before: Any, after: Any) -> list[str]:
    """Human-readable ``path: old -> new`` lines between two configs (slot swaps shown whole)."""
    a, b = flatten(before.model_dump(mode="json")), flatten(after.model_dump(mode="json"))
    lines = []
    for key in sorted(set(a) | set(b)):
        if a.get(key, "<absent>") != b.get(key, "<absent>"):
            lines.append(f"{key}: {a.get(key, '<absent>')!r} -> {b.get(key, '<absent>')!r}")
    return lines


def cmd_ablate(args: argparse.Namespace) -> int:
    cat = catalog_from_args(args)
    if not args.disable:
        raise SpatialActorError("ablate: give at least one --disable TOGGLE; toggles: " + ", ".join(cat.ablations.names()))
    base = cat.resolve(args.name, preset=args.preset, sets=args.set)
    ablated = cat.resolve(args.name, ablate=args.disable, preset=args.preset, sets=args.set)
    same = [n for n in cat.entries() if n != args.name and _hash_or_none(cat, n, args) == ablated.hash]
    if args.dry_run:
        print(_dump(ablated), end="")
        print(f"# changed against {args.name} ({base.hash} -> {ablated.hash}):")
        for line in config_diff(base.config, ablated.config) or ["(nothing)"]:
            print(f"#   {line}")
        if same:
            print(f"# identical to registry entr{'y' if len(same) == 1 else 'ies'}: {', '.join(same)}")
        return 0
    from .experiments import run_ablation

    return run_ablation(cat, base, ablated, args)


def _hash_or_none(cat: Any, name: str, args: argparse.Namespace) -> str | None:
    try:
        return cat.resolve(name, preset=args.preset, sets=args.set).hash
    except SpatialActorError:
        return None


# -- fields ------------------------------------------------------------------------------------


def cmd_fields(args: argparse.Namespace) -> int:
    from .config.experiment import DataConfig, EvalConfig, TrainConfig
    from .config.base import ModelConfig

    sections = {"model": ModelConfig, "data": DataConfig, "train": TrainConfig, "eval": EvalConfig}
    if args.target in sections:
        cls = sections[args.target]
    else:
        slot, _, kind = args.target.partition(".")
        if not kind:
            raise SpatialActorError(
                f"fields: expected one of {', '.join(sections)} or SLOT.KIND (e.g. fusion.sgm_gate), got {args.target!r}"
            )
        cls = catalog_from_args(args).components.entry(slot, kind).config_cls
    print(f"{args.target} ({cls.__name__}):")
    for name, field in cls.model_fields.items():
        default = field.default if field.default is not None or not field.is_required() else "<required>"
        print(f"  {name:<22} = {default!r:<30} {field.description or ''}")
    return 0


# -- parser ----------------------------------------------------------------------------------


@hookimpl
def spatialactor_add_commands(subparsers: argparse._SubParsersAction) -> None:
    """The Catalog's commands: ``plugins``, ``check``, ``registry``, ``ablate`` and ``fields``."""
    p = subparsers.add_parser("plugins", help="List plugins, their versions, kinds per slot and ablation toggles "
                              "(exit status 1 if a plugin failed to load).")  # fmt: skip
    p.set_defaults(func=cmd_plugins)

    p = subparsers.add_parser(
        "check",
        help="Run the kind contract on installed kinds (PASS/FAIL each; exit status 1 on a FAIL).",
        description="Check KINDs (KIND or SLOT.KIND), the kinds of distribution --dist, or, with neither, "
        "every installed kind: tiny() builds on the CPU, the forward matches its feature specs, gradients "
        "flow, the state dict round-trips, runs are deterministic.",
    )
    p.add_argument("kinds", nargs="*", metavar="KIND", help="Kinds to check (default: all, or all of --dist).")
    p.add_argument("--dist", default=None, metavar="NAME", help="Check the kinds of this installed distribution.")
    p.set_defaults(func=cmd_check)

    reg = subparsers.add_parser("registry", help="Named configurations of registry.yaml.")
    reg_sub = reg.add_subparsers(dest="registry_command", required=True, metavar="ACTION")
    p = reg_sub.add_parser("list", help="Every entry with its base, toggles and paper table/row.")
    p.set_defaults(func=cmd_registry_list)
    p = reg_sub.add_parser("show", help="The resolved config of an entry (YAML) and its hash.")
    p.add_argument("name", help="Registry entry.")
    p.add_argument("--json", action="store_true", help="Print JSON instead of YAML.")
    add_resolution_args(p)
    p.set_defaults(func=cmd_registry_show)

    p = subparsers.add_parser(
        "ablate",
        help="Apply ablation toggles to an entry; with --dry-run print the result and what changed.",
        description="Resolve NAME (with --preset and --set), apply each --disable TOGGLE in order to "
        "that config, then train and evaluate the ablated config and NAME side by side (or, with "
        "--dry-run, only print them). A toggle that changes nothing is an error.",
    )
    p.add_argument("name", help="Registry entry to ablate.")
    p.add_argument("--disable", action="append", default=[], metavar="TOGGLE", help="Ablation toggle (repeatable).")
    p.add_argument("--dry-run", action="store_true", help="Print the resolved ablated config and the diff; run nothing.")
    p.add_argument("--noise", action="append", default=[], choices=["none", "light", "middle", "heavy"],
                   help="Evaluation noise level (repeatable; default: the config's eval.noise).")
    add_resolution_args(p)
    add_run_args(p, data_required=False)
    p.set_defaults(func=cmd_ablate)

    p = subparsers.add_parser("fields", help="Describe the fields of model/data/train/eval or of a kind (SLOT.KIND).")
    p.add_argument("target", help="model, data, train, eval, or SLOT.KIND such as fusion.sgm_gate.")
    p.set_defaults(func=cmd_fields)


CORE_COMMANDS: tuple[tuple[str, ModuleType], ...] = (
    ("core_commands", sys.modules[__name__]),
    ("sim_commands", sim_commands),
    ("train_commands", train_commands),
    ("experiment_commands", experiment_commands),
    ("quickstart_commands", quickstart),
)
"""The core's command plugins, registered before the installed plugins, in this order."""


def build_parser(argv: Sequence[str] | None = None) -> argparse.ArgumentParser:
    """The parser: the global options, then the commands of every ``spatialactor_add_commands``
    implementation in registration order (the core's first; ``--no-plugin NAME`` in ``argv`` skips
    a plugin's).

    A plugin whose hook raises anything else loses its commands only: it is warned about, listed as
    FAILED by ``spatialactor plugins`` (``command_failures`` of the parsed arguments), and raised
    with ``--strict``.

    Raises:
        PluginError: a plugin adds a command whose name is taken (the plugin is named).
    """
    parser = argparse.ArgumentParser(
        prog="spatialactor",
        description="SpatialActor: robust 3D-aware manipulation policies as a plugin framework.",
    )
    parser.add_argument("--debug", action="store_true", help="Show tracebacks instead of one-line errors.")
    parser.add_argument("--no-plugin", action="append", default=[], metavar="NAME", help="Do not load plugin NAME.")
    parser.add_argument("--strict", action="store_true", help="Fail if any plugin fails to import.")
    parser.add_argument("--registry", type=Path, action="append", default=[], metavar="FILE",
                        help="A registry file that extends the project's registry.yaml (repeatable; a name it "
                        "shares with the project's needs `replace: true`). $SPATIALACTOR_REGISTRY replaces "
                        "the project's file.")  # fmt: skip
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    argv = list(sys.argv[1:] if argv is None else argv)
    blocked = [argv[i + 1] for i, a in enumerate(argv[:-1]) if a == "--no-plugin"]
    pm, _ = make_plugin_manager(blocked=blocked, extra=CORE_COMMANDS)
    failures: list[PluginError] = []
    for impl in pm.hook.spatialactor_add_commands.get_hookimpls():
        try:
            impl.function(subparsers=sub)
        except argparse.ArgumentError as exc:
            raise PluginError(f"plugin {impl.plugin_name!r} adds a command that clashes: {exc}") from None
        except Exception as exc:  # noqa: BLE001 - one plugin's broken hook must not take every command down
            name = impl.plugin_name
            detail = " ".join(str(exc).split())[:300]
            err = PluginError(
                f"plugin {name!r} failed in spatialactor_add_commands: {type(exc).__name__}: {detail}; "
                f"its commands are missing (fix it, or skip it with --no-plugin {name})",
                plugin=name,
            )
            if "--strict" in argv:
                raise err from exc
            failures.append(err)
            print(f"warning: {err}", file=sys.stderr)
    parser.set_defaults(command_failures=failures)  # `spatialactor plugins` lists them
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``spatialactor`` command; returns the exit status."""
    try:
        parser = build_parser(argv)
    except SpatialActorError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_ERROR
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except SpatialActorError as exc:
        if args.debug:
            raise
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_ERROR
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
