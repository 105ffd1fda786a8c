"""The 8-colour palette used by every colour-conditioned task.

Eight maximally distinct RGB corners render distinguishably on this project's cameras (DESIGN 4b:
99.7 % nearest-colour accuracy), unlike RLBench's 20 colours, which contain confusable pairs.
"""

from __future__ import annotations

__all__ = ["COLOUR_NAMES", "COLOURS", "colour_rgba"]

COLOURS: dict[str, tuple[float, float, float]] = {
    "red": (0.9, 0.05, 0.05),
    "green": (0.05, 0.75, 0.05),
    "blue": (0.05, 0.15, 0.95),
    "yellow": (0.95, 0.9, 0.05),
    "cyan": (0.05, 0.85, 0.9),
    "magenta": (0.9, 0.05, 0.85),
    "white": (0.95, 0.95, 0.95),
    "black": (0.05, 0.05, 0.05),
}
COLOUR_NAMES: tuple[str, ...] = tuple(COLOURS)


def colour_rgba(index: int) -> list[float]:
    """RGBA (alpha 1) of palette entry ``index``."""
    return [*COLOURS[COLOUR_NAMES[index]], 1.0]
