"""``registry.yaml``: the file, its structure (:mod:`.registry_specs`) and the inheritance of its entries.

An entry's raw config comes from ``base`` (single inheritance, cycles rejected) then ``override``
(deep merge per slot; a changed ``kind`` replaces the slot): :meth:`RegistryFile.raw_config`. The
rest of the resolution (``ablate`` -> preset -> ``--set`` -> validation) needs the registered kinds
and toggles and happens, in that one order, in :func:`spatialactor_core.resolve.resolve`.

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
from pydantic import BaseModel, ValidationError

from ..errors import ConfigError, RegistryError
from .base import SLOTS
from .registry_specs import EntrySpec, PaperRef, PresetSpec, RegistryDocument, ScaleSpec, TableSpec

__all__ = ["RegistryEntry", "RegistryFile", "apply_sets", "deep_merge", "flatten", "merge_override"]

SCHEMA_VERSION = 1
SECTIONS = ("data", "train", "eval")
PARTS: dict[str, tuple[str, type[BaseModel]]] = {
    "configs": ("entry", EntrySpec), "presets": ("preset", PresetSpec), "tables": ("table", TableSpec),
    "scales": ("scale", ScaleSpec),
}  # fmt: skip
"""The top-level sections: what one item of each is called in messages, and its model."""


@dataclass(frozen=True)
class RegistryEntry:
    """One named entry as written in the file, and where."""

    name: str
    spec: EntrySpec
    line: int
    source: str = ""  # the file (or plugin) that defines it

    @property
    def paper(self) -> PaperRef | None:
        return self.spec.paper

    @property
    def base(self) -> str | None:
        return self.spec.base

    @property
    def ablate(self) -> list[str]:
        return list(self.spec.ablate)


@dataclass(frozen=True)
class RegistryFile:
    """The parsed ``registry.yaml``."""

    path: Path
    entries: dict[str, RegistryEntry]
    presets: dict[str, PresetSpec] = field(default_factory=dict)
    tables: dict[str, TableSpec] = field(default_factory=dict)
    scales: dict[str, ScaleSpec] = field(default_factory=dict)

    @classmethod
    def load(cls, path: Path, *, extension: bool = False) -> RegistryFile:
        """Read and structurally check a registry file.

        Args:
            path: the YAML file.
            extension: a file that extends another registry (:meth:`extend`): it may lack
                ``configs``, and its table rows are checked once it is merged.

        Raises:
            ConfigError: the file is missing, is malformed YAML (file and line are named), writes a key
                twice in one mapping (both lines are named), or does not fit the schema of
                :mod:`.registry_specs` (an unknown key, a list where a mapping belongs, ...: the file,
                the line of the item and the key are named).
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
        """Check registry content already read against the schema (``lines``: from the YAML, for
        messages); see :meth:`load`. A plugin's mapping is parsed with ``path`` naming the plugin."""
        lines = lines or _key_lines(None)
        if not isinstance(data, dict) or ("configs" not in data and not extension):
            raise ConfigError(f"{path}: expected a mapping with a 'configs' key")
        if data.get("schema") != SCHEMA_VERSION:
            raise ConfigError(f"{path}: schema must be {SCHEMA_VERSION}, got {data.get('schema')!r}")
        try:
            doc = RegistryDocument.model_validate(data)
        except ValidationError as exc:
            raise ConfigError(_describe(exc, path, lines)) from None
        entries = {name: RegistryEntry(name, spec, lines["configs"].get(name, 0), str(path))
                   for name, spec in doc.configs.items()}  # fmt: skip
        out = cls(Path(path), entries, dict(doc.presets), dict(doc.tables), dict(doc.scales))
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
            what = PARTS[part][0]
            for name, item in items.items():
                replace = (item.spec if isinstance(item, RegistryEntry) else item).replace
                where = f"{other.where(name) if part == 'configs' else other.path}: {what} {name!r}"
                if name in merged[part] and not replace:
                    there = self.where(name) if part == "configs" else "the registry it extends"
                    raise ConfigError(f"{where} is already defined at {there}; say `replace: true` in it to replace "
                                      f"that one, or choose another name (`base: {name}` inherits it)")  # fmt: skip
                if name not in merged[part] and replace:
                    raise ConfigError(f"{where} says `replace: true`, but no registry before it defines {name!r}")
                merged[part][name] = item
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
        """Merge the chain of ``name`` into one raw experiment dict and the toggles to apply
        (``base``, then each entry's ``override``).

        Returns:
            ``({"pipeline": ..., "data": ..., "train": ..., "eval": ...}, toggles)``; toggles of
            ancestors come first.
        """
        raw: dict[str, Any] = {}
        toggles: list[str] = []
        for entry in self.chain(name):
            spec = entry.spec
            if spec.pipeline is not None:
                raw = {"pipeline": copy.deepcopy(spec.pipeline)}
            for section in SECTIONS:
                if getattr(spec, section) is not None:
                    raw[section] = deep_merge(raw.get(section, {}), getattr(spec, section))
            if spec.override is not None:
                try:
                    raw = merge_override(raw, spec.override)
                except ConfigError as exc:
                    raise ConfigError(f"{self.where(entry.name)}: entry {entry.name!r}: {exc}") from None
            toggles.extend(spec.ablate)
        return raw, toggles


def _check_tables(tables: Mapping[str, TableSpec], entries: Mapping[str, RegistryEntry], path: Path | str) -> None:
    """A table's rows name entries (of this registry or the one it extends)."""
    for table, spec in tables.items():
        for row in spec.rows:
            if row not in entries:
                raise ConfigError(f"{path}: table {table!r} names unknown entry {row!r}")


def _describe(exc: ValidationError, path: Path | str, lines: dict[str, dict[str, int]]) -> str:
    """A schema error as ``file:line: <item>: <key> <problem>``, the line being that of the item
    (an entry, preset, table or scale) or section it concerns; unknown keys of one item are listed
    together with the allowed ones."""
    errors = exc.errors()
    err = errors[0]
    loc = err["loc"]
    part, name = (str(loc[0]), loc[1]) if len(loc) >= 2 and loc[0] in PARTS else (None, None)
    if part is not None:
        what, model = PARTS[part]
        line = lines.get(part, {}).get(str(name))
        where, rest = f"{path}:{line}: {what} {name!r}" if line else f"{path}: {what} {name!r}", loc[2:]
    else:
        model = RegistryDocument
        line = lines[""].get(str(loc[0])) if loc else None
        where, rest = (f"{path}:{line}" if line else str(path)), loc
    if err["type"] == "extra_forbidden":
        extra = [str(e["loc"][-1]) for e in errors if e["type"] == "extra_forbidden" and e["loc"][:-1] == loc[:-1]]
        allowed = f"; allowed: {', '.join(sorted(f.alias or n for n, f in model.model_fields.items()))}" if len(rest) == 1 else ""
        inside = f": {_dotted(rest[:-1])}" if len(rest) > 1 else ""
        return f"{where}{inside}: unknown key(s) {', '.join(extra)}{allowed}"
    key = _dotted(rest)
    got = type(err.get("input")).__name__
    if err["type"] in ("dict_type", "model_type", "model_attributes_type"):
        problem = f"must be a mapping (name: value), got a {got}"
    elif err["type"] in ("list_type", "tuple_type"):
        problem = f"must be a list, got a {got}"
    elif err["type"] == "literal_error":
        problem = f"must be {err['ctx']['expected']} (got {err['input']!r})"
    elif err["type"] == "missing":
        problem = "is required"
    elif err["type"] == "value_error":
        return f"{where}: {key + ': ' if key else ''}{err['ctx']['error']}"
    else:
        problem = f"{err['msg']} (got {err.get('input')!r})"
    return f"{where}: {key} {problem}" if key else f"{where} {problem}"


def _dotted(loc: Sequence[Any]) -> str:
    """``("claims", 0, "than")`` -> ``claims[0].than``."""
    out = ""
    for part in loc:
        out += f"[{part}]" if isinstance(part, int) else f"{'.' if out else ''}{part}"
    return out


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
