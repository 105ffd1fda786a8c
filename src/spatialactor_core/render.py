"""Orthographic virtual views of the workspace point cloud (RVT-2's re-rendering), in plain torch.

Every camera's valid pixels are unprojected to the robot-base frame, cropped to the workspace box,
and splatted into orthographic ``top``, ``front`` and ``side`` views of the cube around the box
(side = the box's largest extent, so one metre per ``image_size`` pixels for the table scenes).
Each virtual pixel keeps the nearest point (a z-buffer by ``scatter_reduce``) and carries its RGB,
its depth from the view's near plane and its exact world point.

Why ``scatter_reduce``: the renderer must run on the CPU without a compiler, inside autograd-free
data preparation, on any torch build. pytorch3d's rasteriser would add a CUDA-oriented build
dependency for what is one scatter-min and one gather here.

The views move with nothing: a scene motion applied to the real cameras (the SE(3) augmentation)
moves the cloud, and the moved cloud is rendered again. Points that depth noise pushes out of the
box are dropped by the crop, exactly as the paper's protocol defines noise on the cloud.

The second stage (:meth:`VirtualViews.forward` with ``centre``) maps the cloud by the similarity
``p -> c + zoom (p - centre)`` (``c`` the box centre) before rendering the same views, so a
zoomed stage works in the same frame conventions as the first; :meth:`VirtualViews.unzoom` maps a
point back. Rotations are unchanged by the similarity.

Feature maps of the camera images travel the same way (:meth:`VirtualViews.splat_features`): the
z-buffer at a cell resolution names, for every virtual pixel, the camera pixel whose point won it,
and each virtual cell takes the mean of those pixels' features. This is how the depth expert can
read the camera RGB it was trained on while the policy sees virtual views.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import replace

import torch
import torch.nn.functional as F
from einops import rearrange
from jaxtyping import Bool, Float, Int64
from torch import Tensor, nn

from .config.base import VirtualViewsConfig
from .errors import SpatialActorError
from .interfaces.types import Observation

__all__ = ["VIEW_AXES", "EmptyCloudError", "VirtualViews", "ortho_cameras", "render_points", "zbuffer"]

# Camera axes in the robot-base frame (OpenCV: x right, y down, z forward = viewing direction).
VIEW_AXES: dict[str, tuple[tuple[float, float, float], tuple[float, float, float], tuple[float, float, float]]] = {
    "top": ((0.0, -1.0, 0.0), (-1.0, 0.0, 0.0), (0.0, 0.0, -1.0)),  # looks down; away from the robot is up
    "front": ((0.0, 1.0, 0.0), (0.0, 0.0, -1.0), (-1.0, 0.0, 0.0)),  # faces the robot across the table
    "side": ((1.0, 0.0, 0.0), (0.0, 0.0, -1.0), (0.0, 1.0, 0.0)),  # looks along +y
}
_DEPTH_STEPS = 1e5  # z-buffer resolution: steps per metre
NEAR = 0.05  # metres between a view's camera plane and the cube's face (depth 0 stays "invalid")


class EmptyCloudError(SpatialActorError, ValueError):
    """No valid point of an observation lies inside the workspace box."""


def ortho_cameras(
    views: tuple[str, ...], centre: Float[Tensor, "3"], side: float, size: int
) -> tuple[Float[Tensor, "V 3 3"], Float[Tensor, "V 4 4"]]:
    """``K`` (pixels per metre) and ``cam_to_world`` of orthographic views of a cube.

    The cube has edge ``side`` and centre ``centre``; each view's image spans it exactly, and its
    camera plane sits :data:`NEAR` metres outside the cube's face, so depths lie in
    ``[NEAR, NEAR + side]``.
    """
    scale = size / side
    k = torch.tensor([[scale, 0.0, size / 2], [0.0, scale, size / 2], [0.0, 0.0, 1.0]])
    mats = []
    for name in views:
        rot = torch.tensor(VIEW_AXES[name]).T  # columns: camera x, y, z in the world
        pose = torch.eye(4)
        pose[:3, :3] = rot
        pose[:3, 3] = centre - rot[:, 2] * (side / 2 + NEAR)
        mats.append(pose)
    return k.expand(len(views), 3, 3).clone(), torch.stack(mats)


def zbuffer(
    points: Float[Tensor, "B N 3"],
    valid: Bool[Tensor, "B N"],
    intrinsics: Float[Tensor, "V 3 3"],
    cam_to_world: Float[Tensor, "V 4 4"],
    size: int,
    splat: int = 0,
) -> tuple[Int64[Tensor, "B V S S"], Float[Tensor, "B V 1 S S"]]:
    """Which point every pixel of the orthographic views keeps: the nearest of those that land on it.

    Each valid point lands on the pixel that contains its projection (and, with ``splat = k``, the
    ``(2k + 1)^2`` pixels around it).

    Returns:
        ``(source, depth)`` per view: the winning point's index into ``points.flatten(0, 1)`` (-1
        for an empty pixel) and its depth along the view (0 for an empty pixel).
    """
    b = points.shape[0]
    v = cam_to_world.shape[0]
    dev, dt = points.device, points.dtype
    flat = valid.flatten().nonzero().squeeze(1)  # (M,): only valid points are projected
    sample = flat // points.shape[1]
    pts = points.reshape(-1, 3).index_select(0, flat)  # (M, 3)
    k, pose = intrinsics.to(points), cam_to_world.to(points)
    # (u, v, z) = A p + c per view, A = diag(fx, fy, 1) R^T and c = (cx, cy, 0) - A o: one matmul.
    rot_t = pose[:, :3, :3].transpose(1, 2)  # (V, 3, 3)
    a = rot_t * torch.stack([k[:, 0, 0], k[:, 1, 1], torch.ones_like(k[:, 0, 0])], dim=1)[..., None]
    c = torch.stack([k[:, 0, 2], k[:, 1, 2], torch.zeros_like(k[:, 0, 2])], dim=1) - (a @ pose[:, :3, 3:]).squeeze(-1)
    uvz = torch.baddbmm(c[:, None], pts.expand(v, -1, -1), a.transpose(1, 2))  # (V, M, 3)
    px, py = uvz[..., 0].floor().long(), uvz[..., 1].floor().long()  # (V, M)
    # One scatter-min over keys (depth in 10 um steps, then point id) picks the nearest point of
    # every pixel and its id at once.
    key = (uvz[..., 2] * _DEPTH_STEPS).round().long().clamp(0, 2**31 - 1) << 32 | torch.arange(pts.shape[0], device=dev)
    base = (sample[None] * v + torch.arange(v, device=dev)[:, None]) * size * size  # (V, M)
    in_front = uvz[..., 2] > 0  # (V, M)
    idx_all, key_all = [], []
    for dy in range(-splat, splat + 1):
        for dx in range(-splat, splat + 1):
            qx, qy = px + dx, py + dy
            ok = in_front & (qx >= 0) & (qx < size) & (qy >= 0) & (qy < size)  # (V, M)
            idx_all.append((base + qy * size + qx)[ok])
            key_all.append(key[ok])
    idx, keys = torch.cat(idx_all), torch.cat(key_all)
    empty = torch.iinfo(torch.long).max
    best = torch.full((b * v * size * size,), empty, device=dev, dtype=torch.long).scatter_reduce_(0, idx, keys, "amin")
    hit = best != empty
    if flat.numel() == 0:  # nothing to index
        flat = torch.zeros(1, device=dev, dtype=torch.long)
    source = torch.where(hit, flat.index_select(0, (best & 0xFFFFFFFF).masked_fill_(~hit, 0)), -1)
    depth = torch.where(hit, (best >> 32).to(dt) / _DEPTH_STEPS, torch.zeros((), device=dev, dtype=dt))
    shape = dict(b=b, v=v, h=size, w=size)
    return rearrange(source, "(b v h w) -> b v h w", **shape), rearrange(depth, "(b v h w) -> b v 1 h w", **shape)


def render_points(
    points: Float[Tensor, "B N 3"],
    colours: Float[Tensor, "B N 3"],
    valid: Bool[Tensor, "B N"],
    intrinsics: Float[Tensor, "V 3 3"],
    cam_to_world: Float[Tensor, "V 4 4"],
    size: int,
    splat: int = 0,
) -> tuple[Float[Tensor, "B V 3 S S"], Float[Tensor, "B V 1 S S"], Float[Tensor, "B V 3 S S"]]:
    """Z-buffered splatting of points into orthographic views (:func:`zbuffer`). Empty pixels get
    depth 0, RGB 0 and point 0.

    Returns:
        ``(rgb, depth, xyz)`` per view: the winning point's colour, its depth along the view, and
        the point itself.
    """
    source, depth = zbuffer(points, valid, intrinsics, cam_to_world, size, splat)
    hit = (source >= 0)[:, :, None]  # (B, V, 1, S, S)
    idx = rearrange(source.clamp_min(0), "b v h w -> (b v h w)")

    def gather(values: Float[Tensor, "B N 3"]) -> Float[Tensor, "B V 3 S S"]:
        out = rearrange(values.reshape(-1, 3).index_select(0, idx), "(b v h w) c -> b v c h w", b=source.shape[0],
                        v=source.shape[1], h=size)  # fmt: skip
        return torch.where(hit, out, torch.zeros((), device=out.device, dtype=out.dtype))

    if points.shape[1] == 0:  # nothing to gather from
        zeros = torch.zeros(*source.shape[:2], 3, size, size, device=points.device, dtype=points.dtype)
        return zeros, depth, zeros.clone()
    return gather(colours), depth, gather(points)


class VirtualViews(nn.Module):
    """Observation of real cameras -> observation of orthographic virtual views.

    Args:
        bounds: the workspace box ``(min xyz, max xyz)``, robot-base frame; points outside are cropped.
        cfg: which views, splat size.
        image_size: pixels per side of every view.
        zoom: magnification about a given centre (the second stage); 1 for the first stage.
    """

    def __init__(
        self,
        bounds: tuple[tuple[float, float, float], tuple[float, float, float]],
        cfg: VirtualViewsConfig,
        image_size: int,
        zoom: float = 1.0,
    ) -> None:
        super().__init__()
        self.cfg, self.size, self.zoom = cfg, image_size, zoom
        lo, hi = torch.tensor(bounds[0]), torch.tensor(bounds[1])
        self.side = float((hi - lo).max())
        k, pose = ortho_cameras(cfg.views, (lo + hi) / 2, self.side, image_size)
        self.register_buffer("lo", lo, persistent=False)
        self.register_buffer("hi", hi, persistent=False)
        self.register_buffer("intrinsics", k, persistent=False)
        self.register_buffer("cam_to_world", pose, persistent=False)

    @property
    def centre(self) -> Float[Tensor, "3"]:
        return (self.lo + self.hi) / 2

    def zoom_points(self, xyz: Float[Tensor, "B *N 3"], centre: Float[Tensor, "B 3"]) -> Float[Tensor, "B *N 3"]:
        """World points -> the frame magnified ``zoom`` times about ``centre``, ``centre`` mapped to the box centre."""
        shape = (xyz.shape[0],) + (1,) * (xyz.dim() - 2) + (3,)
        return self.centre + self.zoom * (xyz - centre.view(shape))

    def unzoom(self, xyz: Float[Tensor, "B 3"], centre: Float[Tensor, "B 3"]) -> Float[Tensor, "B 3"]:
        """Inverse of :meth:`zoom_points`."""
        return centre + (xyz - self.centre) / self.zoom

    def cloud(
        self, obs: Observation, centre: Float[Tensor, "B 3"] | None = None
    ) -> tuple[Float[Tensor, "B N 3"], Bool[Tensor, "B N"]]:
        """The points every camera pixel unprojects to (``N = V H W``, zoomed about ``centre`` when
        given) and which of them are rendered: valid depth, inside the box (and the zoomed cube).

        Raises:
            EmptyCloudError: a sample has no valid point inside the workspace box (a zoomed view
                may be empty: it is rendered black).
        """
        xyz = rearrange(obs.world_points(), "b v c h w -> b (v h w) c")  # (B, N, 3)
        valid = rearrange(obs.depth > 0, "b v 1 h w -> b (v h w)")  # (B, N)
        valid = valid & ((xyz >= self.lo) & (xyz <= self.hi)).all(dim=-1)
        if centre is not None:
            xyz = self.zoom_points(xyz, centre)
            half = self.side / 2
            valid = valid & ((xyz - self.centre).abs() <= half).all(dim=-1)
        empty = ~valid.any(dim=1)
        if centre is None and empty.any():  # a zoomed view may be empty: the first stage's point was off
            raise EmptyCloudError(
                f"virtual views: sample(s) {empty.nonzero().flatten().tolist()} of the batch have no valid depth "
                f"point inside the workspace box {self.lo.tolist()} .. {self.hi.tolist()}; check the depth maps "
                "and cameras"
            )
        return xyz, valid

    def forward(self, obs: Observation, centre: Float[Tensor, "B 3"] | None = None) -> Observation:
        """Render ``obs``'s cloud; with ``centre``, zoomed ``self.zoom`` times around it.

        Raises:
            EmptyCloudError: as :meth:`cloud`.
        """
        b = obs.batch_size
        xyz, valid = self.cloud(obs, centre)
        rgb = rearrange(obs.rgb, "b v c h w -> b (v h w) c")  # (B, N, 3)
        out_rgb, depth, points = render_points(
            xyz, rgb, valid, self.intrinsics, self.cam_to_world, self.size, self.cfg.splat
        )
        v = len(self.cfg.views)
        return replace(
            obs,
            rgb=out_rgb,
            depth=depth,
            points=points,
            intrinsics=self.intrinsics.expand(b, v, 3, 3),
            cam_to_world=self.cam_to_world.expand(b, v, 4, 4),
            orthographic=torch.ones(b, v, dtype=torch.bool, device=out_rgb.device),
        )

    def splat_features(
        self,
        obs: Observation,
        features: Mapping[str, Float[Tensor, "B Vc C h w"]],
        grids: Mapping[str, int],
        centre: Float[Tensor, "B 3"] | None = None,
        supersample: int = 4,
    ) -> dict[str, Float[Tensor, "B V C G G"]]:
        """Feature maps of ``obs``'s camera images carried into the views: map ``name`` on a
        ``grids[name]`` x ``grids[name]`` map per view.

        The z-buffer is taken at ``grid * supersample`` pixels (once per distinct grid, from one
        cloud); each of those pixels takes the feature of the cell of the camera map that holds its
        winning camera pixel, and each grid cell the mean over its ``supersample^2`` pixels that a
        point won (0 where none did).

        Raises:
            EmptyCloudError: as :meth:`cloud`.
        """
        xyz, valid = self.cloud(obs, centre)
        sources: dict[int, Tensor] = {}
        out = {}
        for name, f in features.items():
            size = grids[name] * supersample
            if size not in sources:
                k, pose = ortho_cameras(self.cfg.views, self.centre.cpu(), self.side, size)
                sources[size] = zbuffer(xyz, valid, k, pose, size)[0]  # (B, V, s, s), into the B * Vc * H * W pixels
            out[name] = _winner_means(f, sources[size], obs.image_size, supersample)
        return out


def _winner_means(
    features: Float[Tensor, "B Vc C h w"], source: Int64[Tensor, "B V S S"], image_hw: tuple[int, int], supersample: int
) -> Float[Tensor, "B V C G G"]:
    """Per virtual pixel the feature of the camera-map cell holding its winning camera pixel
    (``source``, -1 for none), then the mean over each ``supersample`` x ``supersample`` block."""
    b, _, _, h, w = features.shape
    img_h, img_w = image_hw
    size = source.shape[-1]
    hit = source >= 0
    pixel = source.clamp_min(0)
    image, yx = pixel // (img_h * img_w), pixel % (img_h * img_w)  # image = b * Vc + camera
    cell = (image * h + (yx // img_w) * h // img_h) * w + (yx % img_w) * w // img_w  # (B, V, S, S)
    table = rearrange(features, "b v c h w -> (b v h w) c")
    picked = table.index_select(0, cell.flatten()) * rearrange(hit, "b v y x -> (b v y x) 1").to(table.dtype)
    picked = rearrange(picked, "(n y x) c -> n c y x", y=size, x=size)  # (B*V, C, S, S)
    count = F.avg_pool2d(rearrange(hit, "b v y x -> (b v) 1 y x").to(table.dtype), supersample)
    total = F.avg_pool2d(picked, supersample)  # (B*V, C, G, G)
    mean = torch.where(count > 0, total / count.clamp_min(1e-12), total.new_zeros(()))
    return rearrange(mean, "(b v) c y x -> b v c y x", b=b)
