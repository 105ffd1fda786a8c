"""Colosseum-style perturbations: object sizes and camera poses, as environment options.

A perturbation is chosen when the environment is made (``gym.make(..., perturb={...})``), so that
the trajectory json records it. Three factors, after Colosseum (Pumacay et al., 2024):

* ``mo_size``: the manipulated object(s) are scaled by a factor drawn uniformly from a range;
* ``ro_size``: the receiver object(s) (stack base, bin, target disc, hole box) likewise;
* ``camera_pose``: each static camera's eye and look-at target get Gaussian offsets (metres).

Size factors change collision geometry, so a task with a size perturbation reconfigures its scene
at every reset (``reconfiguration_freq=1``); the factor is drawn from the episode RNG during
reconfiguration and therefore follows the episode seed.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

__all__ = ["PERTURBATIONS", "PerturbSpec"]

PERTURBATIONS: dict[str, dict[str, Any]] = {
    "mo_size": {"mo_size": (0.75, 1.25)},
    "ro_size": {"ro_size": (0.75, 1.25)},
    "camera_pose": {"camera_pose": 0.03},
}
"""The named perturbations of ``spatialactor eval --perturb NAME`` and their default magnitude."""


@dataclass(frozen=True)
class PerturbSpec:
    """Perturbation magnitudes of one environment.

    Attributes:
        mo_size: ``(low, high)`` scale of the manipulated objects, or None.
        ro_size: ``(low, high)`` scale of the receiver objects, or None.
        camera_pose: standard deviation in metres of camera eye/target offsets; 0 disables.
    """

    mo_size: tuple[float, float] | None = None
    ro_size: tuple[float, float] | None = None
    camera_pose: float = 0.0

    def __post_init__(self) -> None:
        for name in ("mo_size", "ro_size"):
            rng = getattr(self, name)
            if rng is not None and not (0 < rng[0] <= rng[1]):
                raise ValueError(f"perturb.{name} must be (low, high) with 0 < low <= high, got {rng}")
        if self.camera_pose < 0:
            raise ValueError(f"perturb.camera_pose must be >= 0, got {self.camera_pose}")

    @classmethod
    def coerce(cls, value: PerturbSpec | dict[str, Any] | str | None) -> PerturbSpec:
        """Accept a spec, a dict of fields, a name of :data:`PERTURBATIONS`, or None."""
        if value is None:
            return cls()
        if isinstance(value, cls):
            return value
        if isinstance(value, str):
            if value not in PERTURBATIONS:
                raise ValueError(f"unknown perturbation {value!r}; known: {sorted(PERTURBATIONS)}")
            value = PERTURBATIONS[value]
        kwargs = dict(value)
        unknown = set(kwargs) - {"mo_size", "ro_size", "camera_pose"}
        if unknown:
            raise ValueError(f"unknown perturb fields {sorted(unknown)}; known: mo_size, ro_size, camera_pose")
        for name in ("mo_size", "ro_size"):
            if kwargs.get(name) is not None:
                kwargs[name] = tuple(float(x) for x in kwargs[name])
        return cls(**kwargs)

    @property
    def needs_reconfigure(self) -> bool:
        """Whether geometry changes per episode (size perturbations)."""
        return self.mo_size is not None or self.ro_size is not None

    def scale(self, which: str, rng) -> float:
        """Scale factor for ``which`` in {"mo", "ro"}: 1 when unperturbed, else uniform in range."""
        rng_range = self.mo_size if which == "mo" else self.ro_size
        if rng_range is None:
            return 1.0
        return float(rng.uniform(rng_range[0], rng_range[1]))
