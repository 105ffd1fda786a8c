"""Static feature contracts between slots (like detectron2's ShapeSpec)."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

from jaxtyping import Float
from torch import Tensor

__all__ = ["FeatureSpec", "Pyramid", "check_pyramid"]

Pyramid = dict[str, Float[Tensor, "N C h w"]]


@dataclass(frozen=True)
class FeatureSpec:
    """One output feature map: its channels and its stride w.r.t. the input image."""

    channels: int
    stride: int


def check_pyramid(
    features: Mapping[str, Tensor], specs: Mapping[str, FeatureSpec], image_hw: tuple[int, int], *, owner: str
) -> None:
    """Raise ``ValueError`` naming ``owner`` if ``features`` do not match ``specs``.

    A map of stride ``s`` must have ``ceil(H / s)`` or ``floor(H / s)`` rows (and likewise columns).
    """
    if set(features) != set(specs):
        raise ValueError(f"{owner}: produced features {sorted(features)}, declared {sorted(specs)}")
    h, w = image_hw
    for name, spec in specs.items():
        f = features[name]
        if f.ndim != 4 or f.shape[1] != spec.channels:
            raise ValueError(f"{owner}: feature {name!r} has shape {tuple(f.shape)}, declared {spec.channels} channels")
        ok_h = f.shape[2] in (h // spec.stride, -(-h // spec.stride))
        ok_w = f.shape[3] in (w // spec.stride, -(-w // spec.stride))
        if not (ok_h and ok_w):
            raise ValueError(
                f"{owner}: feature {name!r} is {f.shape[2]}x{f.shape[3]}, declared stride {spec.stride} of {h}x{w}"
            )
