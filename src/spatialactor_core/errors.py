"""Exceptions with one-line messages that name the field, file or plugin at fault."""

from __future__ import annotations

__all__ = [
    "ConfigError", "ContractError", "ObservationError", "PluginError", "RegistryError", "SpatialActorError", "WeightsError",
]  # fmt: skip


class SpatialActorError(Exception):
    """Base class: the CLI prints ``error: <message>`` and exits with status 2."""


class ConfigError(SpatialActorError):
    """A configuration value, field or file is invalid."""


class ObservationError(SpatialActorError, ValueError):
    """An observation has the wrong shape, non-finite or out-of-range values, or does not fit the model."""


class RegistryError(SpatialActorError):
    """A kind, toggle or registry entry is unknown, duplicated or cyclic."""


class PluginError(SpatialActorError):
    """A plugin failed to import or to register; ``plugin`` and ``distribution`` name it when known."""

    def __init__(self, message: str, *, plugin: str | None = None, distribution: str | None = None) -> None:
        super().__init__(message)
        self.plugin, self.distribution = plugin, distribution


class ContractError(SpatialActorError):
    """A kind breaks the contract of its slot (``spatialactor check``); the kind and distribution are named."""


class WeightsError(SpatialActorError):
    """A checkpoint is missing, corrupt or of another architecture."""
