"""The Python API: plugins, kinds, toggles and registry entries in one object, with no globals.

>>> sa = Catalog.discover()                       # doctest: +SKIP
>>> cfg = sa.config("no-sgm")                     # resolved + validated registry entry
>>> cfg = sa.replace(cfg, head=sa.tiny("head"))   # composition, re-validated
>>> policy = sa.build(cfg)                        # nn.Module; weights via the weights hook
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any, TypeVar

import pluggy
from pydantic import ValidationError

from .config.base import SLOTS, ComponentConfig, PipelineConfig, Slot, WeightsRef
from .config.experiment import ExperimentConfig
from .config.registry_file import RegistryFile
from .errors import ConfigError, PluginError, RegistryError, SpatialActorError, WeightsError
from .plugins import PluginLoadReport, installed_plugin_names, make_plugin_manager
from .registry import AblationRegistry, ComponentRegistry, format_validation_error
from .resolve import Resolved, resolve

__all__ = ["Catalog", "Resolved", "default_registry_path"]

REGISTRY_ENV = "SPATIALACTOR_REGISTRY"
AnyConfig = TypeVar("AnyConfig", PipelineConfig, ExperimentConfig)


def default_registry_path() -> Path:
    """``$SPATIALACTOR_REGISTRY``, else the ``registry.yaml`` of the source tree."""
    if os.environ.get(REGISTRY_ENV):
        return Path(os.environ[REGISTRY_ENV])
    return Path(__file__).resolve().parents[2] / "registry.yaml"


class Catalog:
    """Plugin manager + component and ablation registries + ``registry.yaml``.

    The registry is the project's file (``registry_path``), extended by what plugins add through
    ``spatialactor_add_registry_entries`` and then by the ``user_registries`` files, in that order.
    """

    def __init__(
        self,
        pm: pluggy.PluginManager,
        report: PluginLoadReport,
        registry_path: Path | None = None,
        user_registries: Sequence[Path] = (),
    ) -> None:
        self.pm = pm
        self.report = report
        self.components = ComponentRegistry()
        self.ablations = AblationRegistry()
        self._registry_path = registry_path
        self._user_registries = tuple(user_registries)
        self._registry_file: RegistryFile | None = None
        self._register_each(
            "spatialactor_register_components",
            lambda name: {"registry": self.components.scoped(name, report.distribution(name))},
        )
        self._register_each("spatialactor_register_ablations", lambda name: {"ablations": self.ablations.scoped(name)})

    def _register_each(self, hook: str, kwargs_for: Any) -> None:
        """Call a register hook plugin by plugin. A plugin whose hook raises is isolated as one that
        fails to import is: what it registered is undone, it is unregistered and reported in
        ``report.failed`` (raised with ``strict``), and the other plugins load. The registrar's own
        refusals (a duplicate kind, a malformed registration) are raised: they name the plugin and
        the way out."""
        for impl in getattr(self.pm.hook, hook).get_hookimpls():  # registration order
            name = impl.plugin_name
            kwargs = kwargs_for(name)
            try:
                impl.function(**{k: v for k, v in kwargs.items() if k in impl.argnames})
            except SpatialActorError:
                raise
            except Exception as exc:  # noqa: BLE001 - any error of a plugin's own code isolates that plugin
                dist = next((i.distribution for i in self.report.loaded if i.name == name), None)
                detail = " ".join(str(exc).split())[:300]
                err = PluginError(
                    f"plugin {name!r} (distribution {self.report.distribution(name)}) failed in {hook}: "
                    f"{type(exc).__name__}: {detail}; it is not loaded (fix it, or skip it with --no-plugin {name})",
                    plugin=name, distribution=dist,
                )  # fmt: skip
                if self.report.strict:
                    raise err from exc
                self.components.discard_plugin(name)
                self.ablations.discard_plugin(name)
                self.pm.unregister(name=name)
                self.report.loaded = [i for i in self.report.loaded if i.name != name]
                self.report.failed.append(err)

    @classmethod
    def discover(
        cls,
        *,
        autoload: bool = True,
        blocked: Iterable[str] = (),
        strict: bool = False,
        plugins: Sequence[tuple[str, object]] = (),
        registry_path: Path | None = None,
        user_registries: Sequence[Path] = (),
    ) -> Catalog:
        """Load the built-in plugins and, unless disabled, every ``spatialactor`` entry point.

        Args:
            autoload: discover entry-point plugins (also off when the environment variable
                ``SPATIALACTOR_DISABLE_PLUGIN_AUTOLOAD`` is set).
            blocked: plugin names never registered (``--no-plugin NAME``).
            strict: fail on the first plugin that cannot be imported.
            plugins: extra ``(name, plugin)`` objects to register (tests, notebooks).
            registry_path: the project's registry file; default :func:`default_registry_path`.
            user_registries: registry files that extend it (``--registry FILE``), in order.
        """
        pm, report = make_plugin_manager(autoload=autoload, blocked=blocked, strict=strict, extra=plugins)
        return cls(pm, report, registry_path, user_registries)

    def _call_each(self, hook: str, kwargs_for: Any) -> list[tuple[str, Any]]:
        """Call one hook implementation at a time, with a registrar scoped to its plugin; returns
        ``(plugin, result)`` pairs in registration order."""
        caller = getattr(self.pm.hook, hook)
        results = []
        for impl in caller.get_hookimpls():  # registration order
            kwargs = kwargs_for(impl.plugin_name)
            results.append((impl.plugin_name, impl.function(**{k: v for k, v in kwargs.items() if k in impl.argnames})))
        return results

    # -- registry.yaml ------------------------------------------------------------------------

    @property
    def registry_file(self) -> RegistryFile:
        """The registry (read on first use): the project's file, extended by what plugins add
        (``spatialactor_add_registry_entries``, in registration order), then by the user's files."""
        if self._registry_file is None:
            rf = RegistryFile.load(self._registry_path or default_registry_path())
            for plugin, added in self._call_each("spatialactor_add_registry_entries", lambda name: {}):
                source = f"plugin {plugin!r} (distribution {self.report.distribution(plugin)})"
                if isinstance(added, (str, Path)):
                    rf = rf.extend(RegistryFile.load(Path(added), extension=True))
                elif isinstance(added, Mapping):
                    rf = rf.extend(RegistryFile.parse(dict(added), source, extension=True))
                elif added is not None:
                    raise PluginError(f"{source}: spatialactor_add_registry_entries returned a "
                                      f"{type(added).__name__}; expected a path, a mapping or None")  # fmt: skip
            for path in self._user_registries:
                rf = rf.extend(RegistryFile.load(Path(path), extension=True))
            self._registry_file = rf
        return self._registry_file

    def entries(self) -> list[str]:
        """Names of every registry entry, in file order."""
        return list(self.registry_file.entries)

    def resolve(
        self,
        name: str,
        *,
        ablate: Sequence[str] = (),
        preset: str = "paper",
        sets: Sequence[str] = (),
    ) -> Resolved:
        """Resolve an entry: base -> override -> the entry's ablate -> preset -> sets -> ``ablate``
        (:func:`spatialactor_core.resolve.resolve`).

        The toggles of ``ablate`` (``--disable``) act last, on the config as ``sets`` left it; a slot
        whose kind a toggle changes is sized by the preset again. A preset naming an unknown kind is
        an error, or only a warning while an installed plugin is not loaded (blocked, failed,
        autoload off): the kind may be that plugin's.

        Raises:
            RegistryError: unknown entry, base, toggle, kind or preset; an inheritance cycle.
            ConfigError: an unknown or mistyped field (its path and the entry's file:line), or a
                toggle of ``ablate`` that changes nothing.
        """
        unloaded = set(installed_plugin_names()) - {i.name for i in self.report.loaded}
        all_loaded = not (self.report.blocked or self.report.failed or unloaded)
        return resolve(
            self.registry_file, name, components=self.components, ablations=self.ablations, composer=self,
            ablate=ablate, preset=preset, sets=sets, unknown_preset_kinds="error" if all_loaded else "warn",
        )  # fmt: skip

    def resolve_init(self, resolved: Resolved) -> Resolved | None:
        """The run ``resolved`` fine-tunes when its ``train.init_from`` is ``entry:NAME``: NAME at
        the same preset and sets (``resolved.init_sets`` where a table gave the row sets of its own);
        None for a path or no ``init_from``."""
        ref = resolved.config.train.init_from
        if ref is None or not ref.startswith("entry:"):
            return None
        sets = resolved.sets if resolved.init_sets is None else resolved.init_sets
        return self.resolve(ref.removeprefix("entry:"), preset=resolved.preset, sets=sets)

    def config(self, name: str, **kwargs: Any) -> ExperimentConfig:
        """The resolved, validated config of registry entry ``name`` (see :meth:`resolve`)."""
        return self.resolve(name, **kwargs).config

    def presets(self) -> list[str]:
        """Preset names: ``paper`` (the entries as written) plus those of the registry file."""
        return sorted({"paper", *self.registry_file.presets})

    # -- composition ----------------------------------------------------------------------------

    def replace(self, cfg: AnyConfig, **slots: ComponentConfig | None) -> AnyConfig:
        """A copy of ``cfg`` (pipeline or experiment) with slots replaced, re-validated.

        Raises:
            ConfigError: an unknown slot name, or the result breaks a cross-slot requirement.
        """
        unknown = sorted(set(slots) - set(SLOTS))
        if unknown:
            raise ConfigError(f"replace(): unknown slot(s) {', '.join(unknown)}; slots: {', '.join(SLOTS)}")
        pipeline = cfg.pipeline if isinstance(cfg, ExperimentConfig) else cfg
        data = {**pipeline.slots(), "model": pipeline.model, **slots}
        try:
            new = PipelineConfig.model_validate(data, context={"registry": self.components})
        except ValidationError as exc:
            raise ConfigError(f"replace(): {format_validation_error(exc)}") from None
        return cfg.model_copy(update={"pipeline": new}) if isinstance(cfg, ExperimentConfig) else new

    def tiny(self, slot: Slot, kind: str | None = None) -> ComponentConfig:
        """The tiny (random-init, CPU, sub-second) config of ``kind``, or of the slot's first kind."""
        if kind is None:
            kinds = self.components.kinds(slot)
            if not kinds:
                raise RegistryError(f"no kinds registered for slot {slot!r}")
            kind = kinds[0]
        return self.components.entry(slot, kind).tiny()

    def resolve_weights(self, ref: WeightsRef) -> Path:
        """A local directory for ``ref`` through the ``spatialactor_resolve_weights`` hook.

        Raises:
            WeightsError: no plugin found it; the built-in resolver, asked last, says where it looked.
        """
        path = self.pm.hook.spatialactor_resolve_weights(ref=ref)
        if path is None:
            resolvers = [impl.plugin_name for impl in self.pm.hook.spatialactor_resolve_weights.get_hookimpls()]
            raise WeightsError(f"weights {ref.name!r} not found locally by any resolver "
                               f"({', '.join(resolvers) or 'none registered'})")  # fmt: skip
        return Path(path)

    def build(self, cfg: PipelineConfig | ExperimentConfig) -> Any:
        """Build the policy module of ``cfg`` (slots in order, weights through the hook)."""
        from .pipeline import build_policy

        pipeline = cfg.pipeline if isinstance(cfg, ExperimentConfig) else cfg
        return build_policy(pipeline, self.components, self.resolve_weights)
