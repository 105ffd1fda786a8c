"""Depth noise: the paper's point-cloud noise protocol and realistic sensor noise models.

**Paper protocol** (SpatialActor, DESIGN 3): each view's depth is unprojected to world
coordinates (an organised cloud ``(B, V, 3, H, W)``); of the valid points of each scene (all views
of one batch element together, ``depth > 0``), a fraction ``f`` chosen uniformly at random gets
Gaussian xyz noise with per-axis standard deviation ``sigma * extent_axis``, where ``extent`` is
the scene's per-axis extent (max - min of its valid points). Light = 20 % / 0.05, Middle =
50 % / 0.1, Heavy = 80 % / 0.1. The perturbed cloud is converted back to per-view depth (each
point's depth along its own camera's optical axis, ``world_to_camera_depth``) so that the
:class:`Observation` stays consistent; points pushed behind their camera become invalid (0).
:func:`add_point_noise` exposes the cloud-level step for pipelines that work on clouds.

**Sensor models** (extra named models): ``holes`` (a fraction of valid pixels dropped to 0),
``flying_pixels`` (at depth discontinuities, a fraction of pixels take a depth interpolated
between the near and far side), ``depth_gaussian`` (per-pixel Gaussian noise with standard
deviation ``sigma * depth**2``, the quadratic growth of structured-light / stereo sensors).

Train-time and eval-time noise are separate settings of the caller; this module only provides
the functions. Everything is seeded by an explicit ``torch.Generator``.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Literal

import torch
from jaxtyping import Bool, Float
from torch import Tensor

from ..geometry import unproject_depth, world_to_camera_depth
from ..interfaces.types import Observation

__all__ = ["NOISE_PRESETS", "NoiseSpec", "add_point_noise", "apply_depth_noise", "apply_noise_to_depth"]

NoiseModel = Literal["points", "holes", "flying_pixels", "depth_gaussian"]


@dataclass(frozen=True)
class NoiseSpec:
    """One depth-noise setting.

    Attributes:
        model: ``points`` (paper protocol) or a sensor model (module docstring).
        fraction: fraction of valid points / pixels affected, in [0, 1].
        sigma: ``points``: std relative to the scene's per-axis extent; ``depth_gaussian``: std
            coefficient in 1/m (std = sigma * depth^2); unused otherwise.
        edge_threshold: ``flying_pixels``: depth jump (m) between neighbours that marks an edge.
    """

    model: NoiseModel = "points"
    fraction: float = 0.2
    sigma: float = 0.05
    edge_threshold: float = 0.03

    def __post_init__(self) -> None:
        if self.model not in ("points", "holes", "flying_pixels", "depth_gaussian"):
            raise ValueError(f"NoiseSpec.model={self.model!r}; expected points, holes, flying_pixels, depth_gaussian")
        if not 0.0 <= self.fraction <= 1.0:
            raise ValueError(f"NoiseSpec.fraction={self.fraction} must be in [0, 1]")
        if self.sigma < 0:
            raise ValueError(f"NoiseSpec.sigma={self.sigma} must be >= 0")

    @classmethod
    def named(cls, name: str) -> NoiseSpec:
        """A preset of :data:`NOISE_PRESETS` (``light``, ``middle``, ``heavy``, sensor models)."""
        if name not in NOISE_PRESETS:
            raise ValueError(f"unknown noise {name!r}; known: {sorted(NOISE_PRESETS)}")
        return NOISE_PRESETS[name]


NOISE_PRESETS: dict[str, NoiseSpec] = {
    "light": NoiseSpec("points", 0.2, 0.05),
    "middle": NoiseSpec("points", 0.5, 0.1),
    "heavy": NoiseSpec("points", 0.8, 0.1),
    "holes": NoiseSpec("holes", 0.1),
    "flying_pixels": NoiseSpec("flying_pixels", 0.5),
    "depth_gaussian": NoiseSpec("depth_gaussian", 1.0, 0.003),
}


def _choose(valid: Bool[Tensor, " N"], fraction: float, generator: torch.Generator | None) -> Bool[Tensor, " N"]:
    """Exactly ``round(fraction * valid.sum())`` of the valid entries, uniformly at random."""
    idx = valid.nonzero().squeeze(1)  # (M,)
    k = int(round(fraction * idx.numel()))
    perm = torch.randperm(idx.numel(), generator=generator, device=valid.device)[:k]
    chosen = torch.zeros_like(valid)
    chosen[idx[perm]] = True
    return chosen


def add_point_noise(
    xyz: Float[Tensor, "B V 3 H W"],
    valid: Bool[Tensor, "B V 1 H W"],
    fraction: float,
    sigma: float,
    generator: torch.Generator | None = None,
) -> tuple[Float[Tensor, "B V 3 H W"], Bool[Tensor, "B V 1 H W"]]:
    """The paper's protocol on an organised cloud: returns the noisy cloud and the noised mask."""
    b = xyz.shape[0]
    out = xyz.clone()
    noised = torch.zeros_like(valid)
    for i in range(b):
        pts = xyz[i].movedim(1, -1).reshape(-1, 3)  # (V*H*W, 3)
        ok = valid[i].reshape(-1)  # (V*H*W,)
        if not ok.any():
            continue
        extent = pts[ok].amax(0) - pts[ok].amin(0)  # (3,)
        chosen = _choose(ok, fraction, generator)  # (V*H*W,)
        noise = torch.randn(int(chosen.sum()), 3, generator=generator, dtype=xyz.dtype, device=xyz.device)
        pts = pts.clone()
        pts[chosen] += noise * (sigma * extent)
        out[i] = pts.reshape(*xyz.shape[1:2], *xyz.shape[3:], 3).movedim(-1, 1)  # (V, 3, H, W)
        noised[i] = chosen.reshape(valid.shape[1:])
    return out, noised


def apply_noise_to_depth(
    depth: Float[Tensor, "B V 1 H W"],
    intrinsics: Float[Tensor, "B V 3 3"],
    cam_to_world: Float[Tensor, "B V 4 4"],
    spec: NoiseSpec,
    generator: torch.Generator | None = None,
) -> Float[Tensor, "B V 1 H W"]:
    """Noisy copy of ``depth`` (metres, 0 = invalid) under ``spec``."""
    valid = depth > 0  # (B, V, 1, H, W)
    if spec.model == "points":
        xyz = unproject_depth(depth, intrinsics, cam_to_world)  # (B, V, 3, H, W)
        return _noisy_cloud(xyz, valid, cam_to_world, spec, generator)[0]
    if spec.model == "holes":
        drop = _choose(valid.reshape(-1), spec.fraction, generator).reshape(valid.shape)
        return torch.where(drop, torch.zeros_like(depth), depth)
    if spec.model == "depth_gaussian":
        chosen = _choose(valid.reshape(-1), spec.fraction, generator).reshape(valid.shape)
        noise = torch.randn(depth.shape, generator=generator, dtype=depth.dtype, device=depth.device)
        new = depth + chosen * noise * spec.sigma * depth**2
        return torch.where(valid & (new > 0), new, torch.zeros_like(new))
    # flying pixels: compare each pixel with its 4 neighbours
    d = depth
    pad = torch.nn.functional.pad(d.flatten(0, 1), (1, 1, 1, 1), mode="replicate")  # (B*V, 1, H+2, W+2)
    neigh = torch.stack(
        [pad[..., 1:-1, :-2], pad[..., 1:-1, 2:], pad[..., :-2, 1:-1], pad[..., 2:, 1:-1]], dim=0
    ).reshape(4, *d.shape)  # (4, B, V, 1, H, W)
    far = torch.maximum(neigh.amax(0), d)  # (B, V, 1, H, W)
    near = torch.minimum(torch.where(neigh > 0, neigh, torch.full_like(neigh, float("inf"))).amin(0), d)
    edge = valid & ((far - near) > spec.edge_threshold)
    chosen = _choose(edge.reshape(-1), spec.fraction, generator).reshape(edge.shape)
    u = torch.rand(d.shape, generator=generator, dtype=d.dtype, device=d.device)
    return torch.where(chosen, near + u * (far - near), d)


def apply_depth_noise(obs: Observation, spec: NoiseSpec | str, generator: torch.Generator | None = None) -> Observation:
    """``obs`` with noisy depth (everything else unchanged).

    Under the paper's protocol (``points``) the observation also carries the noisy cloud itself
    (``Observation.points``): the depth keeps only each point's displacement along its camera ray,
    the cloud keeps all three axes, and what consumes points (token positions, the virtual views)
    sees the noise as the paper defines it, on the cloud.
    """
    spec = NoiseSpec.named(spec) if isinstance(spec, str) else spec
    if spec.model != "points":
        return replace(obs, depth=apply_noise_to_depth(obs.depth, obs.intrinsics, obs.cam_to_world, spec, generator))
    depth, points = _noisy_cloud(obs.world_points(), obs.depth > 0, obs.cam_to_world, spec, generator)
    return replace(obs, depth=depth, points=points)


def _noisy_cloud(
    xyz: Float[Tensor, "B V 3 H W"],
    valid: Bool[Tensor, "B V 1 H W"],
    cam_to_world: Float[Tensor, "B V 4 4"],
    spec: NoiseSpec,
    generator: torch.Generator | None,
) -> tuple[Float[Tensor, "B V 1 H W"], Float[Tensor, "B V 3 H W"]]:
    """The paper's protocol on a cloud: per-view depth of the noisy points, and the points (both 0
    where invalid, including points pushed behind their camera)."""
    noisy, _ = add_point_noise(xyz, valid, spec.fraction, spec.sigma, generator)
    depth = world_to_camera_depth(noisy, cam_to_world)  # (B, V, 1, H, W)
    keep = valid & (depth > 0)
    return torch.where(keep, depth, torch.zeros_like(depth)), noisy * keep
