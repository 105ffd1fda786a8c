"""Exceptions with one-line messages that name the field, file or plugin at fault."""

from __future__ import annotations

__all__ = ["ConfigError", "ObservationError", "PluginError", "RegistryError", "SpatialActorError", "WeightsError"]


class SpatialActorError(Exception):
    """Base class: the CLI prints ``error: <message>`` and exits with status 2."""


class ConfigError(SpatialActorError):
    """A configuration value, field or file is invalid."""


class ObservationError(SpatialActorError, ValueError):
    """An observation has the wrong shape, non-finite or out-of-range values, or does not fit the model."""


class RegistryError(SpatialActorError):
    """A kind, toggle or registry entry is unknown, duplicated or cyclic."""


class PluginError(SpatialActorError):
    """A plugin failed to import or to register."""


class WeightsError(SpatialActorError):
    """A checkpoint is missing, corrupt or of another architecture."""
