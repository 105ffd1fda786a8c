"""Hook implementations of the built-in plugin.

Only the config classes are imported here; each model module (and so torch and timm) is imported
when its kind is first built.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from typing import Any

from spatialactor_core.hookspecs import hookimpl
from spatialactor_core.registry import ComponentRegistrar

from .config import (
    ConcatFusionConfig,
    DepthResNetConfig,
    EntangledEncoderConfig,
    HeatmapSE3Config,
    Learned2DConfig,
    NoPositionEncodingConfig,
    RawOnlyFusionConfig,
    Rotary3DConfig,
    SGMGateConfig,
)


def _lazy(module: str, name: str) -> Callable[[Any, Any], Any]:
    """A builder that imports ``spatialactor_builtins.<module>`` on first use and calls ``name``."""

    def build(cfg: Any, ctx: Any) -> Any:
        return getattr(importlib.import_module(f"{__package__}.{module}"), name)(cfg, ctx)

    build.__name__ = build.__qualname__ = name
    build.__doc__ = f"Build with :func:`{__package__}.{module}.{name}` (imported on first use)."
    return build


COMPONENTS = (
    (DepthResNetConfig, _lazy("geometry", "build_depth_resnet")),
    (EntangledEncoderConfig, _lazy("geometry", "build_entangled")),
    (SGMGateConfig, _lazy("fusion", "build_sgm_gate")),
    (ConcatFusionConfig, _lazy("fusion", "build_concat")),
    (RawOnlyFusionConfig, _lazy("fusion", "build_raw_only")),
    (Rotary3DConfig, _lazy("posenc", "build_rotary3d")),
    (Learned2DConfig, _lazy("posenc", "build_learned2d")),
    (NoPositionEncodingConfig, _lazy("posenc", "build_none")),
    (HeatmapSE3Config, _lazy("head", "build_heatmap_se3")),
)


@hookimpl
def spatialactor_register_components(registry: ComponentRegistrar) -> None:
    """Register the built-in geometry encoders, fusions, position encodings and action head."""
    for config_cls, build in COMPONENTS:
        registry.add(config_cls, build=build, tiny=config_cls.tiny)
