"""The Python API: plugins, kinds, toggles and registry entries in one object, with no globals.

>>> sa = Catalog.discover()                       # doctest: +SKIP
>>> cfg = sa.config("no-sgm")                     # resolved + validated registry entry
>>> cfg = sa.replace(cfg, head=sa.tiny("head"))   # composition, re-validated
>>> policy = sa.build(cfg)                        # nn.Module; weights via the weights hook
"""

from __future__ import annotations

import os
import warnings
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeVar

import pluggy
from pydantic import ValidationError

from .config.base import SLOTS, ComponentConfig, PipelineConfig, Slot, WeightsRef, config_hash
from .config.experiment import ExperimentConfig
from .config.registry_file import RegistryFile, apply_sets, deep_merge
from .errors import ConfigError, RegistryError, WeightsError
from .plugins import PluginLoadReport, installed_plugin_names, make_plugin_manager
from .registry import AblationRegistry, ComponentRegistry, format_validation_error

__all__ = ["Catalog", "Resolved", "default_registry_path"]

REGISTRY_ENV = "SPATIALACTOR_REGISTRY"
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
        return config_hash(self.config)


class Catalog:
    """Plugin manager + component and ablation registries + ``registry.yaml``."""

    def __init__(
        self,
        pm: pluggy.PluginManager,
        report: PluginLoadReport,
        registry_path: Path | None = None,
    ) -> None:
        self.pm = pm
        self.report = report
        self.components = ComponentRegistry()
        self.ablations = AblationRegistry()
        self._registry_path = registry_path
        self._registry_file: RegistryFile | None = None
        self._call_each("spatialactor_register_components", lambda name: {"registry": self.components.scoped(name)})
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
    ) -> Catalog:
        """Load the built-in plugins and, unless disabled, every ``spatialactor`` entry point.

        Args:
            autoload: discover entry-point plugins (also off when the environment variable
                ``SPATIALACTOR_DISABLE_PLUGIN_AUTOLOAD`` is set).
            blocked: plugin names never registered (``--no-plugin NAME``).
            strict: fail on the first plugin that cannot be imported.
            plugins: extra ``(name, plugin)`` objects to register (tests, notebooks).
            registry_path: the registry file; default :func:`default_registry_path`.
        """
        pm, report = make_plugin_manager(autoload=autoload, blocked=blocked, strict=strict, extra=plugins)
        return cls(pm, report, registry_path)

    def _call_each(self, hook: str, kwargs_for: Any) -> None:
        """Call one hook implementation at a time, with a registrar scoped to its plugin."""
        caller = getattr(self.pm.hook, hook)
        for impl in caller.get_hookimpls():  # registration order
            kwargs = kwargs_for(impl.plugin_name)
            impl.function(**{k: v for k, v in kwargs.items() if k in impl.argnames})

    # -- registry.yaml ------------------------------------------------------------------------

    @property
    def registry_file(self) -> RegistryFile:
        """The parsed registry file (read on first use)."""
        if self._registry_file is None:
            self._registry_file = RegistryFile.load(self._registry_path or default_registry_path())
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
        """Resolve an entry: base -> override -> ablate (entry's, then ``ablate``) -> preset -> sets.

        Raises:
            RegistryError: unknown entry, base, toggle, kind or preset; an inheritance cycle.
            ConfigError: an unknown or mistyped field (its path and the entry's file:line).
        """
        rf = self.registry_file
        raw, toggles = rf.raw_config(name)
        toggles = [*toggles, *ablate]
        where = f"{rf.where(name)}: entry {name!r}"
        cfg = self._validate(raw, where)
        pipeline = cfg.pipeline
        for toggle in toggles:
            pipeline = self.ablations.entry(toggle).apply(pipeline, self)
        raw = cfg.model_copy(update={"pipeline": pipeline}).model_dump(mode="json")
        raw = self._apply_preset(raw, preset)
        if sets:
            raw = apply_sets(raw, sets)
            where += f" with --set {' '.join(sets)}"
        return Resolved(name, self._validate(raw, where), tuple(toggles), preset, tuple(sets))

    def config(self, name: str, **kwargs: Any) -> ExperimentConfig:
        """The resolved, validated config of registry entry ``name`` (see :meth:`resolve`)."""
        return self.resolve(name, **kwargs).config

    def presets(self) -> list[str]:
        """Preset names: ``paper`` (the entries as written) plus those of the registry file."""
        return sorted({"paper", *self.registry_file.presets})

    def _apply_preset(self, raw: dict[str, Any], preset: str, chain: tuple[str, ...] = ()) -> dict[str, Any]:
        if preset == "paper" and preset not in self.registry_file.presets:
            return raw
        if preset not in self.registry_file.presets:
            raise RegistryError(f"unknown preset {preset!r}; presets: {', '.join(self.presets())}")
        spec = self.registry_file.presets[preset]
        unknown = sorted(set(spec) - {"base", "model", "kinds", "data", "train", "eval"})
        if unknown:
            raise ConfigError(f"{self.registry_file.path}: preset {preset!r}: unknown key(s) {', '.join(unknown)}")
        if spec.get("base") is not None:  # a preset may refine another one, applied first
            chain = (*chain, preset)
            if spec["base"] in chain:
                raise RegistryError(f"{self.registry_file.path}: preset base cycle: {' -> '.join((*chain, spec['base']))}")
            raw = self._apply_preset(raw, spec["base"], chain)
        self._check_preset_kinds(preset, spec.get("kinds") or {})
        out = dict(raw)
        pipeline = dict(out["pipeline"])
        for slot in SLOTS:
            slot_cfg = pipeline.get(slot)
            if slot_cfg and slot_cfg.get("kind") in (spec.get("kinds") or {}):
                pipeline[slot] = deep_merge(slot_cfg, spec["kinds"][slot_cfg["kind"]])
        pipeline["model"] = deep_merge(pipeline.get("model", {}), spec.get("model") or {})
        out["pipeline"] = pipeline
        for section in ("data", "train", "eval"):
            out[section] = deep_merge(out.get(section, {}), spec.get(section) or {})
        return out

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
