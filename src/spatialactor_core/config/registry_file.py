"""``registry.yaml``: named experiment configs, resolved in a fixed order.

Resolution of an entry: ``base`` (single inheritance, cycles rejected) -> ``override`` (deep merge
per slot; a changed ``kind`` replaces the slot) -> ``ablate`` (toggles, in order) -> preset ->
``--set path=value`` -> validation. The result is frozen and hashed by
:func:`~spatialactor_core.config.base.config_hash`.

A registry may be extended (:meth:`RegistryFile.extend`) by plugins and user files in the same
schema: their entries, presets, tables and scales join the project's, and may name the project's
entries (``base: spatialactor``, table rows). A name that is already taken is an error unless the
newcomer says ``replace: true``.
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
ENTRY_KEYS = frozenset(
    {"base", "paper", "pipeline", "override", "ablate", "data", "train", "eval", "description", "replace"}
)
SECTIONS = ("data", "train", "eval")
PARTS = ("configs", "presets", "tables", "scales")


@dataclass(frozen=True)
class RegistryEntry:
    """One named entry as written in the file."""

    name: str
    raw: Mapping[str, Any]
    line: int
    source: str = ""  # the file (or plugin) that defines it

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
    def load(cls, path: Path, *, extension: bool = False) -> RegistryFile:
        """Read and structurally check a registry file.

        Args:
            path: the YAML file.
            extension: a file that extends another registry (:meth:`extend`): it may lack
                ``configs``, and its table rows are checked once it is merged.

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
        return cls.parse(data, path, _key_lines(node), extension=extension)

    @classmethod
    def parse(
        cls, data: Any, path: Path | str, lines: dict[str, dict[str, int]] | None = None, *, extension: bool = False
    ) -> RegistryFile:
        """Structurally check registry content already read (``lines``: from the YAML, for messages);
        see :meth:`load`. A plugin's mapping is parsed with ``path`` naming the plugin."""
        lines = lines or _key_lines(None)
        if not isinstance(data, dict) or ("configs" not in data and not extension):
            raise ConfigError(f"{path}: expected a mapping with a 'configs' key")
        if data.get("schema") != SCHEMA_VERSION:
            raise ConfigError(f"{path}: schema must be {SCHEMA_VERSION}, got {data.get('schema')!r}")
        top = lines[""]
        sections = {key: _mapping(data.get(key), f"{path}:{top[key]}: {key}" if key in top else f"{path}: {key}")
                    for key in PARTS}  # fmt: skip
        for key in ("presets", "tables", "scales"):
            for name, spec in sections[key].items():
                sections[key][name] = _mapping(spec, f"{path}:{lines[key].get(str(name), 0)}: {key[:-1]} {name!r}")
        for name, spec in sections["presets"].items():
            where = f"{path}:{lines['presets'].get(str(name), 0)}: preset {name!r}"
            for key in ("model", "data", "train", "eval"):
                _mapping(spec.get(key), f"{where}: {key}")
            for kind, value in _mapping(spec.get("kinds"), f"{where}: kinds").items():
                _mapping(value, f"{where}: kinds: {kind}")
            if spec.get("unlisted_kinds", "keep") not in ("keep", "tiny"):
                raise ConfigError(f"{where}: unlisted_kinds must be 'keep' (kinds the preset does not list stay as "
                                  f"written) or 'tiny' (they take what their kind's tiny() sets), "
                                  f"got {spec['unlisted_kinds']!r}")  # fmt: skip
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
            entries[str(name)] = RegistryEntry(str(name), raw, line, str(path))
        unknown_top = sorted(set(data) - {"schema", *PARTS})
        if unknown_top:
            raise ConfigError(f"{path}: unknown top-level key(s) {', '.join(unknown_top)}")
        out = cls(Path(path), entries, sections["presets"], sections["tables"], sections["scales"])
        if not extension:
            _check_tables(out.tables, out.entries, path)
        return out

    def extend(self, other: RegistryFile) -> RegistryFile:
        """This registry with ``other``'s entries, presets, tables and scales added.

        Raises:
            ConfigError: ``other`` defines a name this registry has without ``replace: true`` (both
                places are named), says ``replace: true`` for a name nobody defined, or has a table
                that names an entry neither defines.
        """
        merged: dict[str, dict[str, Any]] = {
            "configs": dict(self.entries), "presets": dict(self.presets), "tables": dict(self.tables),
            "scales": dict(self.scales),
        }  # fmt: skip
        theirs = {"configs": other.entries, "presets": other.presets, "tables": other.tables, "scales": other.scales}
        for part, items in theirs.items():
            what = "entry" if part == "configs" else part[:-1]
            for name, item in items.items():
                spec = dict(item.raw) if isinstance(item, RegistryEntry) else dict(item)
                replace = spec.pop("replace", False)
                where = f"{other.where(name) if part == 'configs' else other.path}: {what} {name!r}"
                if name in merged[part] and replace is not True:
                    there = self.where(name) if part == "configs" else "the registry it extends"
                    raise ConfigError(f"{where} is already defined at {there}; say `replace: true` in it to replace "
                                      f"that one, or choose another name (`base: {name}` inherits it)")  # fmt: skip
                if name not in merged[part] and replace is True:
                    raise ConfigError(f"{where} says `replace: true`, but no registry before it defines {name!r}")
                merged[part][name] = _replace_entry(item, spec) if isinstance(item, RegistryEntry) else spec
        _check_tables(other.tables, merged["configs"], other.path)
        return RegistryFile(self.path, merged["configs"], merged["presets"], merged["tables"], merged["scales"])

    def entry(self, name: str) -> RegistryEntry:
        """Entry ``name``; an unknown name lists the valid ones."""
        try:
            return self.entries[name]
        except KeyError:
            raise RegistryError(f"unknown registry entry {name!r}; entries: {', '.join(sorted(self.entries))}") from None

    def where(self, name: str) -> str:
        """``file:line`` of entry ``name``, for error messages."""
        entry = self.entries[name]
        return f"{entry.source or self.path}:{entry.line}" if entry.line else entry.source or str(self.path)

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


def _replace_entry(entry: RegistryEntry, raw: Mapping[str, Any]) -> RegistryEntry:
    """``entry`` with its content replaced by ``raw`` (name, line and source kept)."""
    return RegistryEntry(entry.name, raw, entry.line, entry.source)


def _check_tables(tables: Mapping[str, Mapping[str, Any]], entries: Mapping[str, RegistryEntry], path: Path | str) -> None:
    """A table's rows name entries, its train_noise is known and its claims compare its rows."""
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
