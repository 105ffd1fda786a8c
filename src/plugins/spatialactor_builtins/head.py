"""The SE(3) heatmap head: ConvexUp per-view heatmaps, 3D lift, Euler bins, gripper, collision."""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from einops import rearrange, repeat
from jaxtyping import Bool, Float
from torch import Tensor, nn

from spatialactor_core.build import BuildContext
from spatialactor_core.errors import ConfigError, ObservationError
from spatialactor_core.geometry import pixel_grid
from spatialactor_core.interfaces import Action, ActionHead, ActionTarget, HeadOutput, Observation
from spatialactor_core.rotation import bins_to_euler, euler_to_quat

from .config import HeatmapSE3Config

__all__ = ["ConvexUp", "HeatmapSE3Head", "build_heatmap_se3"]


class ConvexUp(nn.Module):
    """Learned convex upsampling (RAFT, RVT-2): each output pixel is a softmax-weighted combination
    of the 3x3 coarse neighbours of its cell.

    Args:
        in_dim: channels of the coarse map.
        hidden: hidden channels of the value and mask branches.
        out_dim: channels of the upsampled map.
        factor: upsampling factor.
        mask_scale: scale of the mask logits.
    """

    def __init__(self, in_dim: int, hidden: int, out_dim: int, factor: int, mask_scale: float) -> None:
        super().__init__()
        self.factor, self.mask_scale = factor, mask_scale
        self.value = nn.Sequential(
            nn.Conv2d(in_dim, hidden, 3, padding=1), nn.ReLU(inplace=True), nn.Conv2d(hidden, out_dim, 3, padding=1)
        )
        self.mask = nn.Sequential(
            nn.Conv2d(in_dim, hidden, 3, padding=1), nn.ReLU(inplace=True), nn.Conv2d(hidden, 9 * factor**2, 1)
        )

    def forward(self, x: Float[Tensor, "N C h w"]) -> Float[Tensor, "N Co H W"]:
        h, w = x.shape[-2:]
        low = self.value(x)  # (N, Co, h, w)
        mask = rearrange(self.mask_scale * self.mask(x), "n (k r s) h w -> n 1 k r s h w", k=9, r=self.factor)
        mask = mask.softmax(dim=2)  # (N, 1, 9, r, r, h, w)
        patches = F.unfold(low, kernel_size=3, padding=1)  # (N, Co*9, h*w)
        patches = rearrange(patches, "n (c k) (h w) -> n c k 1 1 h w", k=9, h=h)  # (N, Co, 9, 1, 1, h, w)
        up = (patches * mask).sum(dim=2)  # (N, Co, r, r, h, w)
        return rearrange(up, "n c r s h w -> n c (h r) (w s)")  # (N, Co, H, W)


def _normalised(uv: Float[Tensor, "*B N 2"], hw: tuple[int, int]) -> Float[Tensor, "*B N 2"]:
    """Continuous pixel coordinates -> ``grid_sample`` coordinates (``align_corners=False``)."""
    h, w = hw
    return torch.stack([2 * uv[..., 0] / w - 1, 2 * uv[..., 1] / h - 1], dim=-1)


def _in_frame(uv: Float[Tensor, "*B 2"], in_front: Bool[Tensor, "*B"], hw: tuple[int, int]) -> Bool[Tensor, "*B"]:
    h, w = hw
    return in_front & (uv[..., 0] >= 0) & (uv[..., 0] < w) & (uv[..., 1] >= 0) & (uv[..., 1] < h)


class HeatmapSE3Head(ActionHead):
    """Per-view heatmaps -> 3D translation; rotation bins and flags from features at the point.

    Rotation, gripper and collision: per view, the features sampled at the point's projection and
    the globally max-pooled features go through a shared layer; max and mean over views feed the
    MLP, so one head serves any number of views. The translation needs two: a point is placed by
    triangulating the views' heatmaps, and one view's heatmap is the same at every depth along a
    ray (a single camera goes through RVT-2's virtual views of its point cloud instead,
    ``model.virtual_views``).

    Args:
        width: token width ``D``.
        token_stride: ConvexUp factor (token grid -> image).
        bounds: workspace ``(min xyz, max xyz)`` the translation grid spans.
        cfg: the remaining head settings.
    """

    def __init__(
        self,
        width: int,
        token_stride: int,
        bounds: tuple[tuple[float, float, float], tuple[float, float, float]],
        cfg: HeatmapSE3Config,
    ) -> None:
        super().__init__()
        self.cfg = cfg
        self.up = ConvexUp(width, cfg.up_hidden, 1, token_stride, cfg.mask_scale)
        self.per_view = nn.Sequential(nn.Linear(2 * width, cfg.mlp_hidden), nn.ReLU(inplace=True))
        self.mlp = nn.Sequential(
            nn.Linear(2 * cfg.mlp_hidden, cfg.mlp_hidden),
            nn.ReLU(inplace=True),
            nn.Linear(cfg.mlp_hidden, 3 * cfg.rot_bins + 4),
        )
        self.register_buffer("lo", torch.tensor(bounds[0]), persistent=False)
        self.register_buffer("hi", torch.tensor(bounds[1]), persistent=False)
        g = cfg.grid_size
        axis = (torch.arange(g) + 0.5) / g * 2 - 1  # cell centres in [-1, 1]
        offsets = torch.stack(torch.meshgrid(axis, axis, axis, indexing="ij"), dim=-1).reshape(-1, 3)  # (G^3, 3)
        self.register_buffer("offsets", offsets, persistent=False)

    @property
    def rot_bins(self) -> int:
        return self.cfg.rot_bins

    def forward(
        self,
        tokens: Float[Tensor, "B V D h w"],
        obs: Observation,
        target_xyz: Float[Tensor, "B 3"] | None = None,
    ) -> HeadOutput:
        b = tokens.shape[0]
        feat = rearrange(tokens, "b v d h w -> (b v) d h w")  # (B*V, D, h, w)
        heat = rearrange(self.up(feat), "(b v) 1 h w -> b v h w", b=b)  # (B, V, H, W)
        with torch.no_grad():
            xyz = self.lift(heat.detach(), obs)  # (B, 3)
        point = xyz if target_xyz is None else target_xyz
        local = self.sample(feat, point, obs)  # (B, V, D)
        pooled = rearrange(feat.amax(dim=(-2, -1)), "(b v) d -> b v d", b=b)  # (B, V, D)
        per_view = self.per_view(torch.cat([local, pooled], dim=-1))  # (B, V, hidden)
        out = self.mlp(torch.cat([per_view.amax(dim=1), per_view.mean(dim=1)], dim=-1))  # (B, 3K + 4)
        k = self.cfg.rot_bins
        return HeadOutput(
            heatmap_logits=heat,
            xyz=xyz,
            rot_logits=rearrange(out[:, : 3 * k], "b (a k) -> b a k", a=3),  # (B, 3, K)
            gripper_logits=out[:, 3 * k : 3 * k + 2],
            collision_logits=out[:, 3 * k + 2 :],
        )

    def sample(
        self, feat: Float[Tensor, "BV D h w"], point: Float[Tensor, "B 3"], obs: Observation
    ) -> Float[Tensor, "B V D"]:
        """Features at the projection of ``point`` in every view (zeros outside the image)."""
        b, v = obs.batch_size, obs.num_views
        pts = repeat(point, "b c -> b v 1 c", v=v)  # (B, V, 1, 3)
        uv, _, in_front = obs.project(pts)  # (B, V, 1, 2)
        grid = rearrange(_normalised(uv, obs.image_size), "b v n c -> (b v) 1 n c")  # (B*V, 1, 1, 2)
        sampled = F.grid_sample(feat, grid, mode="bilinear", padding_mode="zeros", align_corners=False)
        sampled = rearrange(sampled, "(b v) d 1 1 -> b v d", b=b)  # (B, V, D)
        return sampled * in_front.to(sampled.dtype)  # (B, V, D); zero behind the camera

    def lift(self, heat: Float[Tensor, "B V H W"], obs: Observation) -> Float[Tensor, "B 3"]:
        """Argmax over a (coarse-to-fine) 3D grid of the summed per-view heatmap log-probabilities.

        Raises:
            ObservationError: fewer than two views (nothing places the point along the one ray).
        """
        b, v = heat.shape[:2]
        if v < 2:
            raise ObservationError(
                f"head.heatmap_se3: {v} view(s); the 3D point is triangulated from at least 2 views' heatmaps "
                "(one view's heatmap says nothing about the depth along its ray)"
            )
        logp = heat.flatten(2).log_softmax(dim=-1).view_as(heat)  # (B, V, H, W)
        centre = ((self.lo + self.hi) / 2).expand(b, 3)  # (B, 3)
        half = ((self.hi - self.lo) / 2).expand(b, 3)  # (B, 3)
        for _ in range(1 + self.cfg.refine_steps):
            pts = centre[:, None] + self.offsets * half[:, None]  # (B, G^3, 3)
            score = self.score(logp, pts, obs)  # (B, G^3)
            centre = pts[torch.arange(b, device=pts.device), score.argmax(dim=-1)]  # (B, 3)
            half = half * 2 / self.cfg.grid_size  # the next grid spans one cell either side
        return centre

    def score(
        self, logp: Float[Tensor, "B V H W"], pts: Float[Tensor, "B N 3"], obs: Observation
    ) -> Float[Tensor, "B N"]:
        """Mean log-probability at each point's projection over the views that see it.

        A view that does not see a point (behind the camera or outside the image) says nothing
        about it: a penalty would let a view that cannot see the target (the wrist camera once the
        object is grasped) push the lift towards the points it does see, and a neutral value would
        favour points that few views see. Points seen by fewer than 2 views cannot be triangulated
        and score ``-inf``.
        """
        b, v = logp.shape[:2]
        uv, _, in_front = obs.project(repeat(pts, "b n c -> b v n c", v=v))
        grid = rearrange(_normalised(uv, obs.image_size), "b v n c -> (b v) 1 n c")  # (B*V, 1, N, 2)
        flat = rearrange(logp, "b v h w -> (b v) 1 h w")  # (B*V, 1, H, W)
        val = F.grid_sample(flat, grid, align_corners=False, padding_mode="border")  # (B*V, 1, 1, N)
        val = rearrange(val, "(b v) 1 1 n -> b v n", b=b)
        seen = _in_frame(uv, in_front, obs.image_size)  # (B, V, N)
        count = seen.sum(dim=1)  # (B, N)
        mean = torch.where(seen, val, torch.zeros_like(val)).sum(dim=1) / count.clamp_min(1)
        return torch.where(count >= 2, mean, torch.full_like(mean, -math.inf))  # (B, N)

    def loss(self, out: HeadOutput, target: ActionTarget, obs: Observation) -> dict[str, Float[Tensor, ""]]:
        """Heatmap CE against a Gaussian at the target's projection (views that miss it are skipped),
        CE per Euler axis (summed), CE on gripper and collision; ``total`` is the weighted sum."""
        cfg = self.cfg
        heat = out.heatmap_logits  # (B, V, H, W)
        hw = heat.shape[-2:]
        pts = repeat(target.xyz, "b c -> b v 1 c", v=heat.shape[1])  # (B, V, 1, 3)
        uv, _, in_front = obs.project(pts)
        uv = uv[:, :, 0]  # (B, V, 2)
        seen = _in_frame(uv, in_front[:, :, 0], tuple(hw)).to(heat.dtype)  # (B, V)
        centres = pixel_grid(*hw, device=heat.device, dtype=heat.dtype)[..., :2]  # (H, W, 2)
        dist2 = ((centres - uv[:, :, None, None]) ** 2).sum(-1)  # (B, V, H, W)
        gauss = torch.exp(-dist2 / (2 * cfg.sigma**2)).flatten(2)  # (B, V, H*W)
        gauss = gauss / gauss.sum(-1, keepdim=True).clamp_min(1e-12)
        ce = -(gauss * heat.flatten(2).log_softmax(-1)).sum(-1)  # (B, V)
        trans = (ce * seen).sum() / seen.sum().clamp_min(1.0)
        rot = sum(F.cross_entropy(out.rot_logits[:, a], target.rot_bins[:, a]) for a in range(3))
        grip = F.cross_entropy(out.gripper_logits, target.gripper_open)
        coll = F.cross_entropy(out.collision_logits, target.ignore_collision)
        total = (
            cfg.trans_weight * trans + cfg.rot_weight * rot + cfg.gripper_weight * grip + cfg.collision_weight * coll
        )
        return {"trans": trans, "rot": rot, "gripper": grip, "collision": coll, "total": total}

    def decode(self, out: HeadOutput) -> Action:
        """xyz from the 3D lift, the quaternion of the argmax bin centres, flags by argmax (1 = yes)."""
        euler = bins_to_euler(out.rot_logits.argmax(dim=-1), self.cfg.rot_bins)  # (B, 3)
        return Action(
            xyz=out.xyz,
            quat=euler_to_quat(euler),
            gripper_open=out.gripper_logits.argmax(dim=-1) == 1,
            ignore_collision=out.collision_logits.argmax(dim=-1) == 1,
        )


def build_heatmap_se3(cfg: HeatmapSE3Config, ctx: BuildContext) -> HeatmapSE3Head:
    """Build ``head.heatmap_se3`` over ``model.workspace_bounds``.

    Raises:
        ConfigError: the head would see one view (it triangulates at least two): one camera without
            virtual views, or one virtual view.
    """
    m = ctx.model
    vv = m.virtual_views
    if vv is None and len(m.views) < 2:
        raise ConfigError(
            f"head.heatmap_se3 with model.views={list(m.views)} and no model.virtual_views: the head places the "
            "point by triangulating the heatmaps of at least 2 views, and one camera's heatmap is the same at every "
            "depth along its ray. Name more cameras, or set model.virtual_views to render this camera's point cloud "
            "into RVT-2's orthographic views (as the paper's single-view setting does)"
        )
    if vv is not None and len(vv.views) < 2:
        raise ConfigError(
            f"head.heatmap_se3 with model.virtual_views.views={list(vv.views)}: the head places the point by "
            "triangulating the heatmaps of at least 2 views; name at least two of top, front and side"
        )
    return HeatmapSE3Head(m.width, m.token_stride, m.workspace_bounds, cfg)
