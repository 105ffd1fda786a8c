"""spatialactor-depth-anything: frozen monocular depth priors as depth experts for spatialactor.

Kinds ``depth_anything_v2``, ``depth_anything_v1`` and ``zoedepth`` return multi-level features of
their ViT encoders (not depth maps). Importing this package is light; ``load_expert_checkpoint``
(which imports transformers) is loaded on first use.
"""

from __future__ import annotations

from typing import Any

from .config import DepthAnythingV1Config, DepthAnythingV2Config, ZoeDepthConfig

__all__ = ["DepthAnythingV1Config", "DepthAnythingV2Config", "ZoeDepthConfig", "load_expert_checkpoint"]
__version__ = "0.1.0"


def __getattr__(name: str) -> Any:
    if name == "load_expert_checkpoint":
        from .model import load_expert_checkpoint

        return load_expert_checkpoint
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
