"""spatialactor-dino: DINOv2 as the semantic encoder (kind ``dino``), the paper's backbone ablation.

DINOv2 has no language tower; the text tokens come from spatialactor-clip's CLIP text tower, which
is why this distribution depends on spatialactor-clip. Importing this package is light (no torch).
"""

from __future__ import annotations

from .config import DinoConfig

__all__ = ["DinoConfig"]
__version__ = "0.1.0"
