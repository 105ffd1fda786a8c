"""The Python API: plugins, kinds, toggles and registry entries in one object, with no globals.

>>> sa = Catalog.discover()                       # doctest: +SKIP
>>> cfg = sa.config("no-sgm")                     # resolved + validated registry entry
>>> cfg = sa.replace(cfg, head=sa.tiny("head"))   # composition, re-validated
>>> policy = sa.build(cfg)                        # nn.Module; weights via the weights hook
"""

from __future__ import annotations

import os
import warnings
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeVar

import pluggy
from pydantic import ValidationError

from .config.base import SLOTS, ComponentConfig, PipelineConfig, Slot, WeightsRef, config_hash
from .config.experiment import ExperimentConfig
from .config.registry_file import RegistryFile, apply_sets, deep_merge
from .errors import ConfigError, PluginError, RegistryError, WeightsError
from .plugins import PluginLoadReport, installed_plugin_names, make_plugin_manager
from .registry import AblationRegistry, ComponentRegistry, format_validation_error

__all__ = ["Catalog", "Resolved", "default_registry_path"]

REGISTRY_ENV = "SPATIALACTOR_REGISTRY"
PRESET_KEYS = frozenset({"base", "model", "kinds", "unlisted_kinds", "data", "train", "eval"})
AnyConfig = TypeVar("AnyConfig", PipelineConfig, ExperimentConfig)


def default_registry_path() -> Path:
    """``$SPATIALACTOR_REGISTRY``, else the ``registry.yaml`` of the source tree."""
    if os.environ.get(REGISTRY_ENV):
        return Path(os.environ[REGISTRY_ENV])
    return Path(__file__).resolve().parents[2] / "registry.yaml"


@dataclass(frozen=True)
class Resolved:
    """A resolved registry entry and how it was obtained."""

    name: str
    config: ExperimentConfig
    toggles: tuple[str, ...]
    preset: str
    sets: tuple[str, ...]
    # the sets an `entry:NAME` in train.init_from is resolved with (None: ``sets``); a table's own
    # sets (the few-shot data budget) apply to its rows but not to the runs they start from
    init_sets: tuple[str, ...] | None = None

    @property
    def hash(self) -> str:
        """The training identity: everything but the ``eval`` section (more episodes retrain nothing)."""
        return config_hash(self.config, exclude={"eval"})

    @property
    def eval_hash(self) -> str:
        """The evaluation protocol's own hash, without its noise level (each evaluation names the level
        it runs at): what an evaluation's results directory is keyed by."""
        return config_hash(self.config.eval, exclude={"noise"})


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
        self._call_each(
            "spatialactor_register_components",
            lambda name: {"registry": self.components.scoped(name, report.distribution(name))},
        )
        self._call_each("spatialactor_register_ablations", lambda name: {"ablations": self.ablations.scoped(name)})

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
        """Resolve an entry: base -> override -> the entry's ablate -> preset -> sets -> ``ablate``.

        The toggles of ``ablate`` (``--disable``) act last, on the config as ``sets`` left it; a slot
        whose kind a toggle changes is sized by the preset again.

        Raises:
            RegistryError: unknown entry, base, toggle, kind or preset; an inheritance cycle.
            ConfigError: an unknown or mistyped field (its path and the entry's file:line), or a
                toggle of ``ablate`` that changes nothing.
        """
        rf = self.registry_file
        raw, toggles = rf.raw_config(name)
        where = f"{rf.where(name)}: entry {name!r}"
        cfg = self._validate(raw, where)
        pipeline = cfg.pipeline
        for toggle in toggles:
            pipeline = self.ablations.entry(toggle).apply(pipeline, self)
        raw = cfg.model_copy(update={"pipeline": pipeline}).model_dump(mode="json")
        specs = self._preset_chain(preset)
        raw = self._apply_preset(raw, specs)
        if sets:
            raw = apply_sets(raw, sets)
            where += f" with --set {' '.join(sets)}"
        cfg = self._validate(raw, where)
        for toggle in ablate:
            cfg = self._disable(cfg, toggle, specs, where)
        return Resolved(name, cfg, (*toggles, *ablate), preset, tuple(sets))

    def _disable(self, cfg: ExperimentConfig, toggle: str, specs: list[dict[str, Any]], where: str) -> ExperimentConfig:
        """Apply ``toggle`` to a resolved config; a slot whose kind it changes gets the preset's sizes."""
        entry = self.ablations.entry(toggle)
        before = cfg.pipeline
        after = entry.apply(before, self)
        if after == before:
            raise ConfigError(f"{where}: --disable {toggle} changes nothing: the config already lacks what it "
                              f"removes ({entry.doc})")  # fmt: skip
        raw = cfg.model_copy(update={"pipeline": after}).model_dump(mode="json")
        for slot in SLOTS:
            new, old = getattr(after, slot), getattr(before, slot)
            if new is not None and (old is None or new.kind != old.kind):
                for spec in specs:
                    raw["pipeline"][slot] = self._size_slot(slot, raw["pipeline"][slot], spec)
        return self._validate(raw, f"{where} --disable {toggle}")

    def config(self, name: str, **kwargs: Any) -> ExperimentConfig:
        """The resolved, validated config of registry entry ``name`` (see :meth:`resolve`)."""
        return self.resolve(name, **kwargs).config

    def presets(self) -> list[str]:
        """Preset names: ``paper`` (the entries as written) plus those of the registry file."""
        return sorted({"paper", *self.registry_file.presets})

    def _preset_chain(self, preset: str) -> list[dict[str, Any]]:
        """The specs of ``preset`` and of the presets it refines (``base``), root first."""
        presets, path = self.registry_file.presets, self.registry_file.path
        chain: list[str] = []
        while preset is not None:
            if preset == "paper" and preset not in presets:
                break
            if preset not in presets:
                raise RegistryError(f"unknown preset {preset!r}; presets: {', '.join(self.presets())}")
            if preset in chain:
                raise RegistryError(f"{path}: preset base cycle: {' -> '.join((*chain[::-1], preset))}")
            unknown = sorted(set(presets[preset]) - PRESET_KEYS)
            if unknown:
                raise ConfigError(f"{path}: preset {preset!r}: unknown key(s) {', '.join(unknown)}")
            self._check_preset_kinds(preset, presets[preset].get("kinds") or {})
            chain.insert(0, preset)
            preset = presets[preset].get("base")
        return [presets[p] for p in chain]

    def _apply_preset(self, raw: dict[str, Any], specs: list[dict[str, Any]]) -> dict[str, Any]:
        out = dict(raw)
        for spec in specs:
            pipeline = dict(out["pipeline"])
            for slot in SLOTS:
                pipeline[slot] = self._size_slot(slot, pipeline.get(slot), spec)
            pipeline["model"] = deep_merge(pipeline.get("model", {}), spec.get("model") or {})
            out["pipeline"] = pipeline
            for section in ("data", "train", "eval"):
                out[section] = deep_merge(out.get(section, {}), spec.get(section) or {})
        return out

    def _size_slot(self, slot: Slot, slot_cfg: dict[str, Any] | None, spec: dict[str, Any]) -> dict[str, Any] | None:
        """A raw slot config sized by one preset: its ``kinds:`` settings for the slot's kind, else with
        ``unlisted_kinds: tiny`` the settings the kind's own ``tiny()`` sets."""
        kind = (slot_cfg or {}).get("kind")
        kinds = spec.get("kinds") or {}
        if kind in kinds:
            return deep_merge(slot_cfg, kinds[kind])
        if kind is not None and spec.get("unlisted_kinds") == "tiny" and kind in self.components.kinds(slot):
            tiny = self.components.entry(slot, kind).tiny()
            return deep_merge(slot_cfg, tiny.model_dump(mode="json", exclude_unset=True))
        return slot_cfg

    def _check_preset_kinds(self, preset: str, kinds: dict[str, Any]) -> None:
        """A preset's ``kinds:`` may only name registered kinds; while an installed plugin is not
        loaded (blocked, failed, autoload off) an unknown one may be its, and is only warned about."""
        known = {slot: self.components.kinds(slot) for slot in SLOTS}
        unknown = sorted(set(kinds) - {k for names in known.values() for k in names})
        if not unknown:
            return
        listing = "; ".join(f"{slot}: {', '.join(names)}" for slot, names in known.items() if names)
        msg = (f"{self.registry_file.path}: preset {preset!r}: kinds: unknown kind(s) {', '.join(map(repr, unknown))} "
               f"(a kind of no slot); known kinds: {listing}")  # fmt: skip
        unloaded = sorted(set(installed_plugin_names()) - {i.name for i in self.report.loaded})
        if not (self.report.blocked or self.report.failed or unloaded):
            raise RegistryError(msg)
        warnings.warn(f"{msg}; it may be a kind of a plugin not loaded", stacklevel=4)

    def _validate(self, raw: dict[str, Any], where: str) -> ExperimentConfig:
        try:
            return ExperimentConfig.model_validate(raw, context={"registry": self.components})
        except ValidationError as exc:
            raise ConfigError(f"{where}: {format_validation_error(exc)}") from None
        except (ConfigError, RegistryError) as exc:
            raise type(exc)(f"{where}: pipeline.{exc}") from None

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
            WeightsError: no plugin found it; the message says where the built-in resolver looked.
        """
        path = self.pm.hook.spatialactor_resolve_weights(ref=ref)
        if path is None:
            from spatialactor_builtins.weights import WEIGHTS_ENV, candidate_dirs

            looked = ", ".join(str(p) for p in candidate_dirs(ref)) or f"nowhere (set {WEIGHTS_ENV} or weights.path)"
            raise WeightsError(f"weights {ref.name!r} not found locally; looked in: {looked}")
        return Path(path)

    def build(self, cfg: PipelineConfig | ExperimentConfig) -> Any:
        """Build the policy module of ``cfg`` (slots in order, weights through the hook)."""
        from .pipeline import build_policy

        pipeline = cfg.pipeline if isinstance(cfg, ExperimentConfig) else cfg
        return build_policy(pipeline, self.components, self.resolve_weights)
