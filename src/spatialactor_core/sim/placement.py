"""Collision-free placement of objects on the table that raises instead of silently failing.

ManiSkill's ``UniformPlacementSampler`` returns a zero offset when it runs out of tries, which
stacks objects on top of each other without notice. :class:`PlacementSampler` raises
:class:`PlacementError` instead, and draws from a numpy generator (the task's
``self._batched_episode_rng[0]``), so placements follow the episode seed.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

__all__ = ["PlacementError", "PlacementSampler"]


class PlacementError(RuntimeError):
    """No collision-free position was found within the allowed number of tries."""


class PlacementSampler:
    """Rejection sampler of 2D disc positions inside an axis-aligned box.

    Args:
        low: ``(x, y)`` lower corner of the region, metres in the world frame.
        high: ``(x, y)`` upper corner.
        rng: a numpy ``RandomState`` / ``Generator``-like object with ``uniform``.
        max_tries: tries per object before :class:`PlacementError` is raised.
    """

    def __init__(
        self, low: Sequence[float], high: Sequence[float], rng, max_tries: int = 200
    ) -> None:
        self.low = np.asarray(low, dtype=np.float64)
        self.high = np.asarray(high, dtype=np.float64)
        if np.any(self.high < self.low):
            raise ValueError(f"placement region low={self.low} exceeds high={self.high}")
        self.rng = rng
        self.max_tries = max_tries
        self._placed: list[tuple[np.ndarray, float]] = []

    def add_obstacle(self, xy: Sequence[float], radius: float) -> None:
        """Reserve a disc that later samples must keep clear of."""
        self._placed.append((np.asarray(xy, dtype=np.float64), float(radius)))

    def sample(self, radius: float, min_gap: float = 0.0) -> np.ndarray:
        """Sample a centre whose disc of ``radius`` is ``min_gap`` clear of every placed disc.

        Returns:
            ``(2,)`` xy position, also reserved for later samples.

        Raises:
            PlacementError: after ``max_tries`` rejected candidates.
        """
        for _ in range(self.max_tries):
            xy = self.rng.uniform(self.low, self.high)
            if all(np.linalg.norm(xy - p) >= r + radius + min_gap for p, r in self._placed):
                self._placed.append((xy, float(radius)))
                return xy
        raise PlacementError(
            f"no free spot of radius {radius:.3f} m in region {self.low.tolist()}..{self.high.tolist()} "
            f"after {self.max_tries} tries ({len(self._placed)} objects already placed)"
        )
