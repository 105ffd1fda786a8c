"""Hook specifications: the complete plugin contract of spatialactor.

A plugin is a module (or object) with functions marked ``@spatialactor_core.hookimpl`` whose names
match the hooks below. Third-party plugins are found through the ``spatialactor`` entry-point group;
the built-in plugins of the core use the very same hooks.
"""

from __future__ import annotations

import argparse
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import pluggy

from .config.base import WeightsRef
from .registry import AblationRegistrar, ComponentRegistrar

__all__ = [
    "PROJECT",
    "hookimpl",
    "hookspec",
    "spatialactor_add_commands",
    "spatialactor_add_registry_entries",
    "spatialactor_register_ablations",
    "spatialactor_register_components",
    "spatialactor_resolve_weights",
]

PROJECT = "spatialactor"
hookspec = pluggy.HookspecMarker(PROJECT)
hookimpl = pluggy.HookimplMarker(PROJECT)


@hookspec
def spatialactor_register_components(registry: ComponentRegistrar) -> None:
    """Add component kinds with ``registry.add(ConfigCls, build=..., tiny=...)``.

    ``ConfigCls`` subclasses one slot's base config and narrows ``kind`` to a single Literal.
    ``build(cfg, ctx)`` returns the module; ``tiny()`` returns a config that builds a small,
    randomly initialised variant on the CPU in well under a second. Keep the imports of this hook
    light: import torch-heavy upstream libraries inside ``build``.

    :param registry: a registrar scoped to the calling plugin; a kind that another plugin already
        registered raises an error naming both plugins.
    """


@hookspec
def spatialactor_register_ablations(ablations: AblationRegistrar) -> None:
    """Add named ablation toggles with ``ablations.add(name, fn, paper=...)``.

    ``fn(cfg, catalog) -> cfg`` must be pure, and its docstring is the single statement of what the
    toggle removes. Toggles are used as ``spatialactor ablate NAME --disable TOGGLE`` and as
    ``ablate: [TOGGLE]`` in ``registry.yaml``.

    :param ablations: a registrar scoped to the calling plugin; duplicate names raise.
    """


@hookspec(firstresult=True)
def spatialactor_resolve_weights(ref: WeightsRef) -> Path | None:
    """Return a local directory that holds the checkpoint ``ref`` names, or None to pass.

    The first non-None result wins; plugins registered later are asked first. Nothing may be
    downloaded: a resolver only looks on local disks.

    :param ref: the weights reference of a slot config.
    """


@hookspec
def spatialactor_add_commands(subparsers: argparse._SubParsersAction) -> None:
    """Add subcommands to the ``spatialactor`` command line.

    Call ``subparsers.add_parser(name, help=...)`` and set ``func`` with ``set_defaults``: the
    handler gets the parsed arguments and returns an exit status. It may raise
    ``SpatialActorError`` for bad input (printed as one line, exit status 2). Keep imports inside
    the handler. A command name that is already taken fails with an error naming the plugin. The
    core adds its own commands through this hook too, before any plugin (``spatialactor_core.cli``);
    ``spatialactor_core.cli_args`` has the options they share.

    :param subparsers: the ``spatialactor`` parser's subcommand group.
    """


@hookspec
def spatialactor_add_registry_entries() -> Path | Mapping[str, Any] | None:
    """Contribute registry entries, presets, tables and scales.

    Return the path of a YAML file in the ``registry.yaml`` schema (``schema: 1`` and any of
    ``configs``, ``presets``, ``tables``, ``scales``), the same content as a mapping, or None. The
    contributions extend the project's registry in plugin registration order, before the user's
    ``--registry`` files; they may inherit the project's entries (``base: spatialactor``). A name that
    is already taken is an error naming both places unless the contribution says ``replace: true``.
    """
