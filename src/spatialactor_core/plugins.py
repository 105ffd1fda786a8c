"""The plugin manager: built-in plugins plus entry-point discovery, one plugin at a time."""

from __future__ import annotations

import difflib
import importlib
import importlib.metadata as md
import os
import types
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field

import pluggy

from . import hookspecs
from .errors import PluginError

__all__ = [
    "AUTOLOAD_ENV",
    "BUILTIN_PLUGINS",
    "ENTRY_POINT_GROUP",
    "PluginInfo",
    "PluginLoadReport",
    "distribution_of_module",
    "installed_plugin_names",
    "make_plugin_manager",
]

ENTRY_POINT_GROUP = "spatialactor"
AUTOLOAD_ENV = "SPATIALACTOR_DISABLE_PLUGIN_AUTOLOAD"
BUILTIN_PLUGINS: tuple[tuple[str, str], ...] = (
    ("builtins", "spatialactor_builtins.plugin"),
    ("ablations", "spatialactor_ablations.plugin"),
    ("local_weights", "spatialactor_builtins.weights"),
)


@dataclass(frozen=True)
class PluginInfo:
    """A registered plugin and where it came from."""

    name: str
    module: str
    distribution: str
    version: str


@dataclass
class PluginLoadReport:
    """What discovery loaded, skipped and failed to load."""

    loaded: list[PluginInfo] = field(default_factory=list)
    blocked: list[str] = field(default_factory=list)
    failed: list[PluginError] = field(default_factory=list)
    strict: bool = False
    """Whether a plugin that fails (to import, or in a register hook) is raised instead of reported."""

    def distribution(self, plugin: str) -> str:
        """``'<distribution> <version>'`` of a loaded plugin, for error messages."""
        info = next((i for i in self.loaded if i.name == plugin), None)
        if info is None:
            return "<unknown>"
        return f"{info.distribution} {info.version}".strip()


def make_plugin_manager(
    *,
    autoload: bool = True,
    blocked: Iterable[str] = (),
    strict: bool = False,
    extra: Sequence[tuple[str, object]] = (),
    builtins: bool = True,
) -> tuple[pluggy.PluginManager, PluginLoadReport]:
    """Create a plugin manager: hookspecs, blocks, built-ins, entry points, then ``check_pending``.

    Args:
        autoload: load plugins from the ``spatialactor`` entry-point group, unless the environment
            variable ``SPATIALACTOR_DISABLE_PLUGIN_AUTOLOAD`` is set to a non-empty value.
        blocked: plugin names (entry-point names or built-in names) that must not be registered.
        strict: raise on the first plugin that fails to import instead of reporting it.
        extra: ``(name, plugin)`` pairs registered after the built-ins (tests, notebooks).
        builtins: register the core's built-in plugins.

    Returns:
        The manager and a report of what was loaded, blocked and failed.

    Raises:
        PluginError: a blocked name is no plugin's (the available names are listed), a plugin failed
            to import with ``strict``, two entry points share a name, or a plugin implements a hook
            that does not exist or has a ``spatialactor_*`` function not marked ``@hookimpl``.
    """
    available = {*(n for n, _ in BUILTIN_PLUGINS if builtins), *(n for n, _ in extra), *installed_plugin_names()}
    for name in blocked:
        if name not in available:
            raise PluginError(f"--no-plugin {name!r}: no plugin has that name; plugins: {', '.join(sorted(available))}")
    pm = pluggy.PluginManager(hookspecs.PROJECT)
    pm.add_hookspecs(hookspecs)
    report = PluginLoadReport(strict=strict)
    for name in blocked:
        pm.set_blocked(name)
        report.blocked.append(name)

    if builtins:
        core = distribution_of_module("spatialactor_core") or ("spatialactor", "0+unknown")
        for name, module_name in BUILTIN_PLUGINS:
            if pm.is_blocked(name):
                continue
            module = importlib.import_module(module_name)
            pm.register(module, name=name)
            report.loaded.append(PluginInfo(name, module_name, *core))
    for name, plugin in extra:
        if not pm.is_blocked(name):
            pm.register(plugin, name=name)
            report.loaded.append(PluginInfo(name, getattr(plugin, "__name__", repr(plugin)), "<extra>", ""))

    if autoload and not os.environ.get(AUTOLOAD_ENV):
        _load_entry_points(pm, report, strict=strict)
    _check_hook_names(pm, report)
    try:
        pm.check_pending()
    except pluggy.PluginValidationError as exc:
        raise PluginError(f"plugin {exc.plugin!r} implements an unknown hook: {exc}") from None
    return pm, report


def _check_hook_names(pm: pluggy.PluginManager, report: PluginLoadReport) -> None:
    """Refuse hook implementations whose name is no hookspec's (suggesting the closest one) and
    ``spatialactor_*`` functions of a plugin that lack ``@hookimpl`` (pluggy would ignore them)."""
    specs = sorted(n for n in vars(hookspecs) if n.startswith(f"{hookspecs.PROJECT}_"))
    problems, culprits = [], []
    for name, plugin in pm.list_name_plugin():
        if plugin is None:  # blocked
            continue
        for attr in sorted(a for a in dir(plugin) if a.startswith(f"{hookspecs.PROJECT}_")):
            fn = getattr(plugin, attr, None)
            if not callable(fn) or isinstance(fn, type):
                continue
            marked = getattr(fn, f"{hookspecs.PROJECT}_impl", None) is not None
            where = f"plugin {name!r} (distribution {report.distribution(name)})"
            if attr not in specs:
                close = difflib.get_close_matches(attr, specs, n=1)
                hint = f"; did you mean {close[0]!r}?" if close else f"; hooks: {', '.join(specs)}"
                problems.append(f"{where} implements unknown hook {attr!r}{hint}")
            elif not marked:
                problems.append(f"{where} defines {attr!r} without @hookimpl, so it would never be called; "
                                f"decorate it with spatialactor_core.hookimpl")  # fmt: skip
            else:
                continue
            culprits += [name] if name not in culprits else []
    if problems:
        skip = " ".join(f"--no-plugin {n}" for n in culprits)
        raise PluginError(f"{'; '.join(problems)} (fix the plugin, or skip it with {skip})")


def installed_plugin_names() -> list[str]:
    """Names of the ``spatialactor`` entry points of the installed distributions (loaded or not)."""
    return sorted({ep.name for ep in md.entry_points(group=ENTRY_POINT_GROUP)})


def _load_entry_points(pm: pluggy.PluginManager, report: PluginLoadReport, *, strict: bool) -> None:
    seen: dict[str, str] = {}
    for dist in md.distributions():
        dist_name = dist.metadata["Name"] or "<unknown>"
        for ep in dist.entry_points:
            if ep.group != ENTRY_POINT_GROUP:
                continue
            if ep.name in seen and seen[ep.name] != dist_name:
                raise PluginError(
                    f"entry point {ep.name!r} in group {ENTRY_POINT_GROUP!r} is declared by both "
                    f"{seen[ep.name]!r} and {dist_name!r}; plugin names must be unique"
                )
            if ep.name in seen or pm.get_plugin(ep.name) is not None:
                continue
            seen[ep.name] = dist_name
            if pm.is_blocked(ep.name):
                continue
            try:
                plugin = ep.load()
                pm.register(plugin, name=ep.name)
            except Exception as exc:  # noqa: BLE001 - any import error is reported, not raised
                err = PluginError(
                    f"plugin {ep.name!r} from distribution {dist_name!r} {dist.version} failed to load "
                    f"({ep.value}): {type(exc).__name__}: {exc}",
                    plugin=ep.name, distribution=dist_name,
                )  # fmt: skip
                if strict:
                    raise err from exc
                report.failed.append(err)
                continue
            module = plugin.__name__ if isinstance(plugin, types.ModuleType) else ep.value
            report.loaded.append(PluginInfo(ep.name, module, dist_name, dist.version))


def distribution_of_module(module: str) -> tuple[str, str] | None:
    """``(distribution, version)`` of the installed distribution that provides ``module``'s top-level
    package, or None (a module that is not installed, such as a test's)."""
    for dist_name in md.packages_distributions().get(module.split(".")[0], ()):
        try:
            return dist_name, md.version(dist_name)
        except md.PackageNotFoundError:
            continue
    return None
