"""spatialactor-clip: the CLIP semantic encoder (kind ``clip``) for spatialactor.

Importing this package is light (no torch); the models live in :mod:`spatialactor_clip.model`.
"""

from __future__ import annotations

from .config import ClipConfig

__all__ = ["ClipConfig"]
__version__ = "0.1.0"
