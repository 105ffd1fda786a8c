"""``registry.yaml``: named experiment configs, resolved in a fixed order.

Resolution of an entry: ``base`` (single inheritance, cycles rejected) -> ``override`` (deep merge
per slot; a changed ``kind`` replaces the slot) -> ``ablate`` (toggles, in order) -> preset ->
``--set path=value`` -> validation. The result is frozen and hashed by
:func:`~spatialactor_core.config.base.config_hash`.
"""

from __future__ import annotations

import copy
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from ..errors import ConfigError, RegistryError
from .base import SLOTS

__all__ = ["RegistryEntry", "RegistryFile", "apply_sets", "deep_merge", "flatten", "merge_override"]

SCHEMA_VERSION = 1
ENTRY_KEYS = frozenset({"base", "paper", "pipeline", "override", "ablate", "data", "train", "eval", "description"})
SECTIONS = ("data", "train", "eval")


@dataclass(frozen=True)
class RegistryEntry:
    """One named entry as written in the file."""

    name: str
    raw: Mapping[str, Any]
    line: int

    @property
    def paper(self) -> Mapping[str, str] | None:
        return self.raw.get("paper")

    @property
    def base(self) -> str | None:
        return self.raw.get("base")

    @property
    def ablate(self) -> list[str]:
        return list(self.raw.get("ablate") or [])


@dataclass(frozen=True)
class RegistryFile:
    """The parsed ``registry.yaml``."""

    path: Path
    entries: dict[str, RegistryEntry]
    presets: dict[str, dict[str, Any]] = field(default_factory=dict)
    tables: dict[str, dict[str, Any]] = field(default_factory=dict)
    scales: dict[str, dict[str, Any]] = field(default_factory=dict)

    @classmethod
    def load(cls, path: Path) -> RegistryFile:
        """Read and structurally check a registry file.

        Raises:
            ConfigError: the file is missing, is malformed YAML (file and line are named), writes a key
                twice in one mapping (both lines are named), has a section, entry, table, preset or
                scale that is not a mapping, or an entry with unknown keys.
        """
        try:
            text = path.read_text()
        except OSError as exc:
            raise ConfigError(f"{path}: cannot read registry file: {exc.strerror}") from None
        try:
            node = yaml.compose(text, Loader=yaml.SafeLoader)
            data = yaml.load(text, Loader=_UniqueKeyLoader)  # noqa: S506 - a SafeLoader subclass
        except yaml.MarkedYAMLError as exc:
            mark = exc.problem_mark or exc.context_mark
            where = f"{path}:{mark.line + 1}" if mark else str(path)
            raise ConfigError(f"{where}: malformed YAML: {exc.problem or exc.context}") from None
        if not isinstance(data, dict) or "configs" not in data:
            raise ConfigError(f"{path}: expected a mapping with a 'configs' key")
        if data.get("schema") != SCHEMA_VERSION:
            raise ConfigError(f"{path}: schema must be {SCHEMA_VERSION}, got {data.get('schema')!r}")
        lines = _key_lines(node)
        top = lines[""]
        sections = {key: _mapping(data.get(key), f"{path}:{top[key]}: {key}" if key in top else f"{path}: {key}")
                    for key in ("configs", "presets", "tables", "scales")}  # fmt: skip
        for key in ("presets", "tables", "scales"):
            for name, spec in sections[key].items():
                sections[key][name] = _mapping(spec, f"{path}:{lines[key].get(str(name), 0)}: {key[:-1]} {name!r}")
        for name, spec in sections["presets"].items():
            where = f"{path}:{lines['presets'].get(str(name), 0)}: preset {name!r}"
            for key in ("model", "data", "train", "eval"):
                _mapping(spec.get(key), f"{where}: {key}")
            for kind, value in _mapping(spec.get("kinds"), f"{where}: kinds").items():
                _mapping(value, f"{where}: kinds: {kind}")
        entries: dict[str, RegistryEntry] = {}
        for name, raw in sections["configs"].items():
            line = lines["configs"].get(str(name), 0)
            if not isinstance(raw, dict):
                raise ConfigError(f"{path}:{line}: entry {name!r} must be a mapping")
            unknown = sorted(set(raw) - ENTRY_KEYS)
            if unknown:
                raise ConfigError(
                    f"{path}:{line}: entry {name!r}: unknown key(s) {', '.join(unknown)}; "
                    f"allowed: {', '.join(sorted(ENTRY_KEYS))}"
                )
            if ("base" in raw) == ("pipeline" in raw):
                raise ConfigError(f"{path}:{line}: entry {name!r} needs exactly one of 'base' or 'pipeline'")
            entries[str(name)] = RegistryEntry(str(name), raw, line)
        unknown_top = sorted(set(data) - {"schema", "configs", "presets", "tables", "scales"})
        if unknown_top:
            raise ConfigError(f"{path}: unknown top-level key(s) {', '.join(unknown_top)}")
        tables = sections["tables"]
        for table, spec in tables.items():
            rows = spec.get("rows", [])
            if not isinstance(rows, list):
                raise ConfigError(f"{path}: table {table!r}: rows must be a list of registry entries, got {rows!r}")
            for row in rows:
                if row not in entries:
                    raise ConfigError(f"{path}: table {table!r} names unknown entry {row!r}")
            noises = spec.get("eval_noise", ["none"])
            if spec.get("train_noise", "none") not in ("none", "matched"):
                raise ConfigError(f"{path}: table {table!r}: train_noise must be 'none' (clean-trained runs evaluated "
                                  f"at every level) or 'matched' (one run per level, trained under it)")  # fmt: skip
            for i, claim in enumerate(spec.get("claims", [])):
                where = f"{path}: table {table!r}: claims[{i}]"
                if not isinstance(claim, dict) or not {"text", "better", "than"} <= set(claim):
                    raise ConfigError(f"{where}: needs text, better and than (and noise, default none)")
                for key in ("better", "than"):
                    if claim[key] not in rows:
                        raise ConfigError(f"{where}: {key}={claim[key]!r} is not a row of the table ({', '.join(rows)})")
                if claim.get("noise", "none") not in noises:
                    raise ConfigError(f"{where}: noise={claim.get('noise', 'none')!r} is not evaluated (eval_noise: {noises})")
        return cls(path, entries, sections["presets"], tables, sections["scales"])

    def entry(self, name: str) -> RegistryEntry:
        """Entry ``name``; an unknown name lists the valid ones."""
        try:
            return self.entries[name]
        except KeyError:
            raise RegistryError(f"unknown registry entry {name!r}; entries: {', '.join(sorted(self.entries))}") from None

    def where(self, name: str) -> str:
        """``file:line`` of entry ``name``, for error messages."""
        return f"{self.path}:{self.entries[name].line}"

    def chain(self, name: str) -> list[RegistryEntry]:
        """The inheritance chain of ``name``, root first.

        Raises:
            RegistryError: an unknown base or an inheritance cycle (the cycle is spelled out).
        """
        chain: list[RegistryEntry] = []
        seen: list[str] = []
        current: str | None = name
        while current is not None:
            if current in seen:
                cycle = " -> ".join([*seen[seen.index(current):], current])
                raise RegistryError(f"{self.path}: inheritance cycle: {cycle}")
            seen.append(current)
            if current not in self.entries:
                if len(seen) == 1:
                    self.entry(current)  # raises: unknown registry entry
                child = seen[-2]
                raise RegistryError(
                    f"{self.where(child)}: entry {child!r} has unknown base {current!r}; "
                    f"entries: {', '.join(sorted(self.entries))}"
                )
            entry = self.entries[current]
            chain.append(entry)
            current = entry.base
        return chain[::-1]

    def raw_config(self, name: str) -> tuple[dict[str, Any], list[str]]:
        """Merge the chain of ``name`` into one raw experiment dict and the toggles to apply.

        Returns:
            ``({"pipeline": ..., "data": ..., "train": ..., "eval": ...}, toggles)``; toggles of
            ancestors come first.
        """
        raw: dict[str, Any] = {}
        toggles: list[str] = []
        for entry in self.chain(name):
            if "pipeline" in entry.raw:
                raw = {"pipeline": copy.deepcopy(entry.raw["pipeline"])}
            for section in SECTIONS:
                if section in entry.raw:
                    raw[section] = deep_merge(raw.get(section, {}), entry.raw[section])
            if "override" in entry.raw:
                try:
                    raw = merge_override(raw, entry.raw["override"])
                except ConfigError as exc:
                    raise ConfigError(f"{self.where(entry.name)}: entry {entry.name!r}: {exc}") from None
            toggles.extend(entry.ablate)
        return raw, toggles


def deep_merge(base: Mapping[str, Any], update: Mapping[str, Any]) -> dict[str, Any]:
    """Recursively merge ``update`` into a copy of ``base`` (mappings merge; other values replace)."""
    out = copy.deepcopy(dict(base))
    for key, value in update.items():
        if isinstance(value, Mapping) and isinstance(out.get(key), Mapping):
            out[key] = deep_merge(out[key], value)
        else:
            out[key] = copy.deepcopy(value)
    return out


def flatten(data: Any, prefix: str = "") -> dict[str, Any]:
    """Nested mappings as ``{"a.b.c": value}``; an empty mapping stays a leaf ``{}``."""
    if isinstance(data, Mapping):
        out: dict[str, Any] = {}
        for key, value in data.items():
            out.update(flatten(value, f"{prefix}{key}."))
        return out if data else {prefix[:-1]: {}}
    return {prefix[:-1]: data}


def merge_override(raw: Mapping[str, Any], override: Mapping[str, Any]) -> dict[str, Any]:
    """Apply an ``override`` block: slot names and ``model`` go to the pipeline, sections stay.

    A slot whose ``kind`` changes is replaced, not merged; ``null`` empties a slot.
    """
    out = copy.deepcopy(dict(raw))
    pipeline = out.setdefault("pipeline", {})
    for key, value in override.items():
        if key in SLOTS:
            old = pipeline.get(key)
            if value is None or not isinstance(old, Mapping) or value.get("kind", old.get("kind")) != old.get("kind"):
                pipeline[key] = copy.deepcopy(value)
            else:
                pipeline[key] = deep_merge(old, value)
        elif key == "model":
            pipeline["model"] = deep_merge(pipeline.get("model", {}), value)
        elif key in SECTIONS:
            out[key] = deep_merge(out.get(key, {}), value)
        else:
            raise ConfigError(
                f"override: unknown key {key!r}; expected a slot ({', '.join(SLOTS)}), 'model' or {', '.join(SECTIONS)}"
            )
    return out


def apply_sets(raw: Mapping[str, Any], sets: Sequence[str]) -> dict[str, Any]:
    """Apply CLI ``--set path=value`` assignments (values parsed as YAML).

    A path starting with a slot name or ``model`` is taken relative to ``pipeline``, so
    ``fusion.mid_channels=64`` and ``pipeline.fusion.mid_channels=64`` are the same.

    Raises:
        ConfigError: an assignment without ``=`` or a path through a non-mapping.
    """
    out = copy.deepcopy(dict(raw))
    for assignment in sets:
        path, sep, text = assignment.partition("=")
        if not sep or not path:
            raise ConfigError(f"--set {assignment!r}: expected PATH=VALUE, e.g. fusion.mid_channels=64")
        keys = path.strip().split(".")
        if keys[0] in (*SLOTS, "model"):
            keys = ["pipeline", *keys]
        try:
            value = yaml.safe_load(text)
        except yaml.YAMLError:
            raise ConfigError(f"--set {assignment!r}: value is not valid YAML") from None
        node = out
        for i, key in enumerate(keys[:-1]):
            nxt = node.get(key)
            if nxt is None:
                nxt = node[key] = {}
            if not isinstance(nxt, dict):
                raise ConfigError(f"--set {assignment!r}: {'.'.join(keys[: i + 1])} is not a mapping")
            node = nxt
        if keys[-1] == "kind" and isinstance(node.get("kind"), str) and node["kind"] != value:
            node.clear()
        node[keys[-1]] = value
    return out


class _UniqueKeyLoader(yaml.SafeLoader):
    """The safe loader, refusing a key written twice in one mapping (plain YAML keeps the last)."""

    def construct_mapping(self, node: yaml.MappingNode, deep: bool = False) -> dict[Any, Any]:
        first: dict[Any, int] = {}
        for key_node, _ in node.value:
            if key_node.tag == "tag:yaml.org,2002:merge":
                continue
            key = self.construct_object(key_node, deep=True)
            line = key_node.start_mark.line + 1
            if isinstance(key, (str, int, float, bool)) and key in first:
                raise yaml.constructor.ConstructorError(
                    None, None, f"{key!r} is written twice, at lines {first[key]} and {line}", key_node.start_mark
                )
            first.setdefault(key, line)
        return super().construct_mapping(node, deep)


def _mapping(value: Any, where: str) -> dict[str, Any]:
    """``value`` as a dict (None: empty); anything else is a ConfigError naming ``where``."""
    if value is None:
        return {}
    if not isinstance(value, dict):
        raise ConfigError(f"{where} must be a mapping (name: value), got a {type(value).__name__}")
    return dict(value)


def _key_lines(root: yaml.Node | None) -> dict[str, dict[str, int]]:
    """1-based line of each top-level key (under ``""``) and of each key of a top-level mapping."""
    out: dict[str, dict[str, int]] = {"": {}, "configs": {}, "presets": {}, "tables": {}, "scales": {}}
    if not isinstance(root, yaml.MappingNode):
        return out
    for key, value in root.value:
        out[""][key.value] = key.start_mark.line + 1
        if isinstance(value, yaml.MappingNode):
            out[key.value] = {k.value: k.start_mark.line + 1 for k, _ in value.value}
    return out
