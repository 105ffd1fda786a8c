"""Resolving a registry entry into a validated, frozen experiment config, in one fixed order.

``base`` -> ``override`` (the registry file's inheritance) -> ``ablate`` (the entry's toggles, in
order) -> preset (the presets it refines first) -> ``--set`` -> validation; then the toggles of
``--disable``, which act on the config as ``--set`` left it (a slot whose kind one of them changes
is sized by the preset again). :func:`resolve` is that order, written once; the resolved config is
hashed by :func:`~spatialactor_core.config.base.config_hash`.
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Literal

from pydantic import ValidationError

from .config.base import SLOTS, Slot, config_hash
from .config.experiment import ExperimentConfig
from .config.registry_file import RegistryFile, apply_sets, deep_merge
from .config.registry_specs import PresetSpec
from .errors import ConfigError, RegistryError
from .registry import AblationRegistry, ComponentRegistry, Composer, format_validation_error

__all__ = ["Resolved", "resolve"]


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


def resolve(
    registry_file: RegistryFile,
    name: str,
    *,
    components: ComponentRegistry,
    ablations: AblationRegistry,
    composer: Composer,
    ablate: Sequence[str] = (),
    preset: str = "paper",
    sets: Sequence[str] = (),
    unknown_preset_kinds: Literal["error", "warn"] = "error",
) -> Resolved:
    """Resolve entry ``name``: base -> override -> ablate -> preset -> set -> validate -> ``ablate``.

    Args:
        registry_file: the registry.
        name: the entry.
        components: the registered kinds (validation, ``unlisted_kinds: tiny``).
        ablations: the registered toggles.
        composer: what toggles receive to compose configs (the Catalog).
        ablate: toggles applied last (``--disable``), on the config as ``sets`` left it.
        preset: ``paper`` (the entries as written) or a preset of the registry.
        sets: ``--set path=value`` assignments.
        unknown_preset_kinds: ``error``, or ``warn`` while a plugin that may provide them is not loaded.

    Raises:
        RegistryError: unknown entry, base, toggle, kind or preset; an inheritance or preset cycle.
        ConfigError: an unknown or mistyped field (its path and the entry's file:line), or a
            toggle of ``ablate`` that changes nothing.
    """
    raw, toggles = registry_file.raw_config(name)  # base, override
    where = f"{registry_file.where(name)}: entry {name!r}"
    cfg = _validate(raw, components, where)
    pipeline = cfg.pipeline
    for toggle in toggles:  # ablate
        pipeline = ablations.entry(toggle).apply(pipeline, composer)
    raw = cfg.model_copy(update={"pipeline": pipeline}).model_dump(mode="json")
    specs = _preset_chain(registry_file, preset, components, unknown_preset_kinds)
    raw = _apply_presets(raw, specs, components)  # preset
    if sets:  # set
        raw = apply_sets(raw, sets)
        where += f" with --set {' '.join(sets)}"
    cfg = _validate(raw, components, where)  # validate
    for toggle in ablate:  # --disable
        cfg = _disable(cfg, toggle, specs, components, ablations, composer, where)
    return Resolved(name, cfg, (*toggles, *ablate), preset, tuple(sets))


def _validate(raw: dict[str, Any], components: ComponentRegistry, where: str) -> ExperimentConfig:
    try:
        return ExperimentConfig.model_validate(raw, context={"registry": components})
    except ValidationError as exc:
        raise ConfigError(f"{where}: {format_validation_error(exc)}") from None
    except (ConfigError, RegistryError) as exc:
        raise type(exc)(f"{where}: pipeline.{exc}") from None


def _disable(
    cfg: ExperimentConfig,
    toggle: str,
    specs: list[PresetSpec],
    components: ComponentRegistry,
    ablations: AblationRegistry,
    composer: Composer,
    where: str,
) -> ExperimentConfig:
    """Apply ``toggle`` to a resolved config; a slot whose kind it changes gets the preset's sizes."""
    entry = ablations.entry(toggle)
    before = cfg.pipeline
    after = entry.apply(before, composer)
    if after == before:
        raise ConfigError(f"{where}: --disable {toggle} changes nothing: the config already lacks what it "
                          f"removes ({entry.doc})")  # fmt: skip
    raw = cfg.model_copy(update={"pipeline": after}).model_dump(mode="json")
    for slot in SLOTS:
        new, old = getattr(after, slot), getattr(before, slot)
        if new is not None and (old is None or new.kind != old.kind):
            for spec in specs:
                raw["pipeline"][slot] = _size_slot(slot, raw["pipeline"][slot], spec, components)
    return _validate(raw, components, f"{where} --disable {toggle}")


def _preset_chain(
    registry_file: RegistryFile, preset: str, components: ComponentRegistry, unknown_kinds: Literal["error", "warn"]
) -> list[PresetSpec]:
    """The specs of ``preset`` and of the presets it refines (``base``), root first."""
    presets, path = registry_file.presets, registry_file.path
    chain: list[str] = []
    current: str | None = preset
    while current is not None:
        if current == "paper" and current not in presets:
            break
        if current not in presets:
            known = ", ".join(sorted({"paper", *presets}))
            raise RegistryError(f"unknown preset {current!r}; presets: {known}")
        if current in chain:
            raise RegistryError(f"{path}: preset base cycle: {' -> '.join((*chain[::-1], current))}")
        _check_preset_kinds(registry_file, current, components, unknown_kinds)
        chain.insert(0, current)
        current = presets[current].base
    return [presets[p] for p in chain]


def _apply_presets(raw: dict[str, Any], specs: list[PresetSpec], components: ComponentRegistry) -> dict[str, Any]:
    out = dict(raw)
    for spec in specs:
        pipeline = dict(out["pipeline"])
        for slot in SLOTS:
            pipeline[slot] = _size_slot(slot, pipeline.get(slot), spec, components)
        pipeline["model"] = deep_merge(pipeline.get("model", {}), spec.model)
        out["pipeline"] = pipeline
        for section in ("data", "train", "eval"):
            out[section] = deep_merge(out.get(section, {}), getattr(spec, section))
    return out


def _size_slot(
    slot: Slot, slot_cfg: dict[str, Any] | None, spec: PresetSpec, components: ComponentRegistry
) -> dict[str, Any] | None:
    """A raw slot config sized by one preset: its ``kinds:`` settings for the slot's kind, else with
    ``unlisted_kinds: tiny`` the settings the kind's own ``tiny()`` sets."""
    kind = (slot_cfg or {}).get("kind")
    if kind in spec.kinds:
        return deep_merge(slot_cfg, spec.kinds[kind])
    if kind is not None and spec.unlisted_kinds == "tiny" and kind in components.kinds(slot):
        tiny = components.entry(slot, kind).tiny()
        return deep_merge(slot_cfg, tiny.model_dump(mode="json", exclude_unset=True))
    return slot_cfg


def _check_preset_kinds(
    registry_file: RegistryFile, preset: str, components: ComponentRegistry, unknown_kinds: Literal["error", "warn"]
) -> None:
    """A preset's ``kinds:`` may only name registered kinds; with ``unknown_kinds="warn"`` (a plugin
    that may provide one is not loaded) an unknown one is only warned about."""
    known = {slot: components.kinds(slot) for slot in SLOTS}
    unknown = sorted(set(registry_file.presets[preset].kinds) - {k for names in known.values() for k in names})
    if not unknown:
        return
    listing = "; ".join(f"{slot}: {', '.join(names)}" for slot, names in known.items() if names)
    msg = (f"{registry_file.path}: preset {preset!r}: kinds: unknown kind(s) {', '.join(map(repr, unknown))} "
           f"(a kind of no slot); known kinds: {listing}")  # fmt: skip
    if unknown_kinds == "error":
        raise RegistryError(msg)
    warnings.warn(f"{msg}; it may be a kind of a plugin not loaded", stacklevel=5)
