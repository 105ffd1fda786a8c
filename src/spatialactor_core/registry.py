"""Registries filled by plugins: the only place where a ``kind`` string is mapped to a class.

Plugins receive a registrar scoped to themselves (see :meth:`ComponentRegistry.scoped`), so that a
duplicate kind or a malformed registration names the plugin at fault.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass
from typing import Annotated, Any, Protocol, Union, get_args, runtime_checkable

from pydantic import Field, TypeAdapter, ValidationError
from torch import nn

from .build import BuildContext
from .config.base import SLOT_BASES, SLOTS, ComponentConfig, PipelineConfig, Slot
from .errors import ConfigError, RegistryError
from .interfaces import ActionHead, DepthExpert, FusionGate, GeometryEncoder, PositionEncoding, SemanticEncoder

__all__ = [
    "SLOT_INTERFACES", "AblationRegistrar", "AblationRegistry", "ComponentRegistrar", "ComponentRegistry", "Composer",
    "KindEntry", "ToggleEntry",
]  # fmt: skip

SLOT_INTERFACES: dict[Slot, type[nn.Module]] = {
    "semantic": SemanticEncoder,
    "geometry": GeometryEncoder,
    "depth_expert": DepthExpert,
    "fusion": FusionGate,
    "posenc": PositionEncoding,
    "head": ActionHead,
}
"""The interface class a builder of each slot must return (``spatialactor_core.interfaces``)."""


@dataclass(frozen=True)
class KindEntry:
    """One registered component kind; ``build`` and ``tiny`` check what the plugin's functions return."""

    slot: Slot
    kind: str
    config_cls: type[ComponentConfig]
    build: Callable[[Any, BuildContext], nn.Module]
    tiny: Callable[[], ComponentConfig]
    plugin: str
    distribution: str = "<unknown>"

    @property
    def origin(self) -> str:
        """``kind SLOT.KIND (plugin 'P', distribution D V)``, for error messages."""
        return f"kind {self.slot}.{self.kind} (plugin {self.plugin!r}, distribution {self.distribution})"


class ComponentRegistry:
    """Kinds per slot, each with its config class, builder and tiny variant."""

    def __init__(self) -> None:
        self._kinds: dict[Slot, dict[str, KindEntry]] = {slot: {} for slot in SLOTS}
        self._adapters: dict[Slot, TypeAdapter[Any]] = {}

    def scoped(self, plugin: str, distribution: str = "<unknown>") -> ComponentRegistrar:
        """A registrar that records ``plugin`` (of ``distribution``) as the owner of what it adds."""
        return ComponentRegistrar(self, plugin, distribution)

    def add(
        self,
        config_cls: type[ComponentConfig],
        *,
        build: Callable[[Any, BuildContext], nn.Module],
        tiny: Callable[[], ComponentConfig],
        plugin: str = "<direct>",
        distribution: str = "<unknown>",
    ) -> None:
        """Register a kind. The kind name and slot are read from ``config_cls``.

        The registered ``build`` and ``tiny`` are wrapped: a builder that returns anything but an
        instance of the slot's interface (:data:`SLOT_INTERFACES`), or a ``tiny()`` that returns
        anything but a ``config_cls``, raises an error naming the kind and the distribution.

        Raises:
            RegistryError: ``config_cls`` is not a slot config with a single literal kind, a default of
                its fields does not validate, or another plugin already registered the same kind for
                the slot (both plugins and distributions are named).
        """
        slot = getattr(config_cls, "slot", None)
        if not (isinstance(config_cls, type) and issubclass(config_cls, ComponentConfig)) or slot not in SLOTS:
            raise RegistryError(f"plugin {plugin!r}: {config_cls!r} is not a subclass of a slot config")
        kinds = get_args(config_cls.model_fields["kind"].annotation)
        if len(kinds) != 1 or not isinstance(kinds[0], str):
            raise RegistryError(
                f"plugin {plugin!r}: {config_cls.__name__}.kind must be a single Literal string, "
                f"got {config_cls.model_fields['kind'].annotation!r}"
            )
        kind = kinds[0]
        if not issubclass(config_cls, SLOT_BASES[slot]):
            raise RegistryError(f"plugin {plugin!r}: {config_cls.__name__} must subclass {SLOT_BASES[slot].__name__}")
        entry = KindEntry(slot, kind, config_cls, build, tiny, plugin, distribution)
        if kind in self._kinds[slot]:
            other = self._kinds[slot][kind]
            raise RegistryError(
                f"kind {kind!r} for slot {slot!r} is registered by both plugin {other.plugin!r} (distribution "
                f"{other.distribution}) and plugin {plugin!r} (distribution {distribution}); uninstall one, or "
                f"skip one with --no-plugin {plugin}"
            )
        _check_defaults(entry)
        self._kinds[slot][kind] = KindEntry(
            slot, kind, config_cls, _checked_build(entry), _checked_tiny(entry), plugin, distribution
        )
        self._adapters.pop(slot, None)

    def discard_plugin(self, plugin: str) -> None:
        """Forget every kind ``plugin`` registered (its register hook failed part-way)."""
        for slot, kinds in self._kinds.items():
            for kind in [k for k, e in kinds.items() if e.plugin == plugin]:
                del kinds[kind]
                self._adapters.pop(slot, None)

    def kinds(self, slot: Slot) -> list[str]:
        """Registered kind names of ``slot``, sorted."""
        return sorted(self._kinds[slot])

    def all_kinds(self) -> Iterator[KindEntry]:
        """Every registered kind of every slot."""
        for slot in SLOTS:
            yield from (self._kinds[slot][k] for k in sorted(self._kinds[slot]))

    def entry(self, slot: Slot, kind: str) -> KindEntry:
        """The registration of ``kind`` in ``slot``.

        Raises:
            RegistryError: the kind is unknown; the message lists the valid ones.
        """
        if slot not in self._kinds:
            raise RegistryError(f"unknown slot {slot!r}; slots are {', '.join(SLOTS)}")
        try:
            return self._kinds[slot][kind]
        except KeyError:
            valid = ", ".join(repr(k) for k in self.kinds(slot)) or "none registered"
            raise RegistryError(f"{slot}.kind: unknown kind {kind!r}; valid kinds: {valid}") from None

    def parse(self, slot: Slot, raw: Mapping[str, Any]) -> ComponentConfig:
        """Validate a raw slot dict into the config class its ``kind`` names.

        Raises:
            RegistryError: unknown kind. ConfigError: unknown or mistyped field (its path is named).
        """
        if "kind" not in raw:
            raise ConfigError(f"{slot}: missing 'kind'; valid kinds: {', '.join(self.kinds(slot))}")
        entry = self.entry(slot, raw["kind"])
        try:
            return entry.config_cls.model_validate(dict(raw))
        except ValidationError as exc:
            raise ConfigError(format_validation_error(exc, prefix=slot)) from None

    def adapter(self, slot: Slot) -> TypeAdapter:
        """A discriminated-union ``TypeAdapter`` over the slot's registered kinds (for schemas)."""
        if slot not in self._adapters:
            classes = tuple(self._kinds[slot][k].config_cls for k in self.kinds(slot))
            if not classes:
                raise RegistryError(f"no kinds registered for slot {slot!r}")
            union = classes[0] if len(classes) == 1 else Annotated[Union[classes], Field(discriminator="kind")]  # noqa: UP007
            self._adapters[slot] = TypeAdapter(union)
        return self._adapters[slot]


class ComponentRegistrar:
    """The registrar handed to one plugin's ``spatialactor_register_components``: what it adds is
    recorded as that plugin's."""

    def __init__(self, registry: ComponentRegistry, plugin: str, distribution: str) -> None:
        self._registry, self.plugin, self.distribution = registry, plugin, distribution

    def add(
        self,
        config_cls: type[ComponentConfig],
        *,
        build: Callable[[Any, BuildContext], nn.Module],
        tiny: Callable[[], ComponentConfig],
    ) -> None:
        """Register a kind; see :meth:`ComponentRegistry.add`."""
        self._registry.add(config_cls, build=build, tiny=tiny, plugin=self.plugin, distribution=self.distribution)


def _check_defaults(entry: KindEntry) -> None:
    """The defaults of ``entry.config_cls`` must validate (pydantic does not check them by itself)."""
    fields = entry.config_cls.model_fields
    defaults = {n: f.get_default(call_default_factory=True) for n, f in fields.items() if not f.is_required()}
    try:
        entry.config_cls.model_validate(defaults)
    except ValidationError as exc:
        errors = [e for e in exc.errors() if e["type"] != "missing"]  # required fields have no default
        if errors:
            bad = "; ".join(f"{'.'.join(map(str, e['loc']))}: {e['msg']} (default {e['input']!r})" for e in errors)
            raise RegistryError(f"{entry.origin}: invalid default in {entry.config_cls.__name__}: {bad}") from None


def _checked_build(entry: KindEntry) -> Callable[[Any, BuildContext], nn.Module]:
    interface = SLOT_INTERFACES[entry.slot]

    @functools.wraps(entry.build, updated=())
    def build(cfg: Any, ctx: Any) -> nn.Module:
        module = entry.build(cfg, ctx)
        if not isinstance(module, interface):
            raise RegistryError(
                f"{entry.origin}: build() returned {type(module).__name__}, expected an instance of "
                f"{interface.__module__}.{interface.__name__}"
            )
        return module

    return build


def _checked_tiny(entry: KindEntry) -> Callable[[], ComponentConfig]:
    @functools.wraps(entry.tiny, updated=())
    def tiny() -> ComponentConfig:
        cfg = entry.tiny()
        if not isinstance(cfg, entry.config_cls):
            raise RegistryError(
                f"{entry.origin}: tiny() returned {type(cfg).__name__}, expected a {entry.config_cls.__name__}"
            )
        return cfg

    return tiny


@runtime_checkable
class Composer(Protocol):
    """What an ablation toggle receives besides the config: the registered kinds and re-validating
    composition (a :class:`~spatialactor_core.catalog.Catalog` is one)."""

    components: ComponentRegistry

    def replace(self, cfg: PipelineConfig, **slots: ComponentConfig | None) -> PipelineConfig: ...


Toggle = Callable[[PipelineConfig, Composer], PipelineConfig]


@dataclass(frozen=True)
class ToggleEntry:
    """One registered ablation toggle."""

    name: str
    apply: Toggle
    paper: str
    plugin: str

    @property
    def doc(self) -> str:
        """The toggle's statement of what it removes (its docstring)."""
        return " ".join((self.apply.__doc__ or "").split())


class AblationRegistry:
    """Named, pure ``PipelineConfig -> PipelineConfig`` toggles (``--disable NAME``)."""

    def __init__(self) -> None:
        self._toggles: dict[str, ToggleEntry] = {}

    def scoped(self, plugin: str) -> AblationRegistrar:
        """A registrar that records ``plugin`` as the owner of what it adds."""
        return AblationRegistrar(self, plugin)

    def add(self, name: str, apply: Toggle, *, paper: str, plugin: str = "<direct>") -> None:
        """Register toggle ``name``.

        Raises:
            RegistryError: the name is taken (both plugins are named) or ``apply`` has no docstring.
        """
        if name in self._toggles:
            raise RegistryError(
                f"ablation toggle {name!r} is registered by both plugin {self._toggles[name].plugin!r} and plugin {plugin!r}"
            )
        if not (apply.__doc__ or "").strip():
            raise RegistryError(f"plugin {plugin!r}: toggle {name!r} needs a docstring saying what it removes")
        self._toggles[name] = ToggleEntry(name, apply, paper, plugin)

    def discard_plugin(self, plugin: str) -> None:
        """Forget every toggle ``plugin`` registered (its register hook failed part-way)."""
        for name in [n for n, t in self._toggles.items() if t.plugin == plugin]:
            del self._toggles[name]

    def names(self) -> list[str]:
        """Registered toggle names, sorted."""
        return sorted(self._toggles)

    def entry(self, name: str) -> ToggleEntry:
        """The registration of toggle ``name``.

        Raises:
            RegistryError: unknown toggle; the message lists the valid ones.
        """
        try:
            return self._toggles[name]
        except KeyError:
            valid = ", ".join(repr(n) for n in self.names()) or "none registered"
            raise RegistryError(f"unknown ablation toggle {name!r}; valid toggles: {valid}") from None

    def __iter__(self) -> Iterator[ToggleEntry]:
        return (self._toggles[n] for n in self.names())


class AblationRegistrar:
    """The registrar handed to one plugin's ``spatialactor_register_ablations``: what it adds is
    recorded as that plugin's."""

    def __init__(self, registry: AblationRegistry, plugin: str) -> None:
        self._registry, self.plugin = registry, plugin

    def add(self, name: str, apply: Toggle, *, paper: str) -> None:
        """Register a toggle; see :meth:`AblationRegistry.add`."""
        self._registry.add(name, apply, paper=paper, plugin=self.plugin)


def format_validation_error(exc: ValidationError, *, prefix: str = "") -> str:
    """One line per pydantic error: ``path.to.field: message (got value)``."""
    parts = []
    for err in exc.errors():
        loc = ".".join(str(p) for p in ((prefix,) if prefix else ()) + tuple(err["loc"]))
        msg = err["msg"]
        if err["type"] == "extra_forbidden":
            msg = "unknown field"
        got = f" (got {err['input']!r})" if "input" in err and not isinstance(err["input"], dict) else ""
        parts.append(f"{loc or '<root>'}: {msg}{got}")
    return "; ".join(parts)
