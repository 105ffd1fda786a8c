"""spatialactor: robust 3D-aware manipulation policies as a plugin framework.

The public API: :class:`Catalog` discovers plugins and registry entries, resolves and composes
configs and builds policies; ``hookimpl`` marks plugin hook implementations.
"""

from .catalog import Catalog, Resolved
from .config import ExperimentConfig, PipelineConfig, WeightsRef, config_hash
from .errors import ConfigError, PluginError, RegistryError, SpatialActorError, WeightsError
from .hookspecs import hookimpl
from .interfaces import Action, ActionTarget, FeatureSpec, Observation

__all__ = [
    "Action",
    "ActionTarget",
    "Catalog",
    "ConfigError",
    "ExperimentConfig",
    "FeatureSpec",
    "Observation",
    "PipelineConfig",
    "PluginError",
    "RegistryError",
    "Resolved",
    "SpatialActorError",
    "WeightsError",
    "config_hash",
    "hookimpl",
]

__version__ = "0.1.0"
