"""The SpatialActor policy: wires the six built slots, the neck and the Spatial Transformer.

Nothing here depends on which kinds fill the slots; :func:`build_policy` is the only place slots
are built.
"""

from __future__ import annotations

import contextlib
import dataclasses
from collections.abc import Callable, Iterator
from pathlib import Path

import torch
import torch.nn.functional as F
from einops import rearrange
from jaxtyping import Bool, Float
from torch import Tensor, nn

from .build import BuildContext
from .config.base import SLOTS, PipelineConfig, WeightsRef
from .errors import ObservationError
from .interfaces import (
    Action,
    ActionHead,
    ActionTarget,
    DepthExpert,
    FusionGate,
    GeometryEncoder,
    HeadOutput,
    Observation,
    PositionEncoding,
    SemanticEncoder,
)
from .neck import FeatureNeck
from .render import VirtualViews
from .registry import ComponentRegistry
from .transformer import SpatialTransformer

__all__ = ["SpatialActorPolicy", "build_policy", "token_points"]


def token_points(
    xyz: Float[Tensor, "N 3 H W"], valid: Bool[Tensor, "N 1 H W"], grid_hw: tuple[int, int]
) -> Float[Tensor, "N L 3"]:
    """Mean of the valid points inside each token's patch; ``(0, 0, 0)`` for a patch with none."""
    mask = valid.to(xyz.dtype)
    total = F.adaptive_avg_pool2d(xyz * mask, grid_hw)  # (N, 3, h, w)
    count = F.adaptive_avg_pool2d(mask, grid_hw)  # (N, 1, h, w)
    mean = torch.where(count > 0, total / count.clamp_min(1e-12), torch.zeros_like(total))
    return rearrange(mean, "n c h w -> n (h w) c")  # (N, L, 3)


class SpatialActorPolicy(nn.Module):
    """Semantic + geometry encoders, SGM fusion, neck, proprio MLP, position encoding, Spatial
    Transformer and action head, for ``V`` views at once.

    With ``model.virtual_views`` the camera observation is first re-rendered into orthographic
    views (:class:`~spatialactor_core.render.VirtualViews`); with two stages, ``fine`` is a second
    network of the same kinds that sees the cloud zoomed around this one's point and gives the
    action (RVT-2's coarse-to-fine). Build it with :func:`build_policy`; the constructor takes
    already-built modules.
    """

    def __init__(
        self,
        config: PipelineConfig,
        *,
        semantic: SemanticEncoder,
        geometry: GeometryEncoder,
        depth_expert: DepthExpert | None,
        fusion: FusionGate,
        posenc: PositionEncoding,
        head: ActionHead,
        fine: SpatialActorPolicy | None = None,
        zoom: float = 1.0,
    ) -> None:
        super().__init__()
        m = config.model
        self.config = config
        self.views = None if m.virtual_views is None else VirtualViews(m.workspace_bounds, m.virtual_views, m.image_size, zoom)
        self.fine = fine
        self.semantic, self.geometry, self.depth_expert = semantic, geometry, depth_expert
        self.fusion, self.posenc, self.head = fusion, posenc, head
        self.neck = FeatureNeck(
            semantic.feature_specs,
            fusion.feature_specs,
            neck_width=m.neck_width,
            width=m.width,
            token_stride=m.token_stride,
            image_size=m.image_size,
        )
        self.proprio = nn.Sequential(nn.Linear(m.proprio_dim, m.width), nn.GELU(), nn.Linear(m.width, m.width))
        self.text_proj = nn.Linear(semantic.text_dim, m.width)
        self.text_condition = (
            nn.Sequential(nn.Linear(m.width, m.width), nn.GELU(), nn.Linear(m.width, m.width)) if m.text_condition == "add" else None
        )
        self.transformer = SpatialTransformer(
            m.width, m.heads, m.view_layers, m.scene_layers, m.ffn_mult, m.dropout
        )

    def train(self, mode: bool = True) -> SpatialActorPolicy:
        """Set train/eval mode; a frozen depth expert always stays in eval mode."""
        super().train(mode)
        if self.depth_expert is not None and self.depth_expert.frozen:
            self.depth_expert.eval()
        return self

    def trainable_parameters(self) -> Iterator[nn.Parameter]:
        """Parameters that take gradients (the frozen depth expert's do not)."""
        return (p for p in self.parameters() if p.requires_grad)

    def expert_features(self, rgb: Float[Tensor, "N 3 H W"]) -> dict[str, Float[Tensor, "N Ce he we"]] | None:
        """The depth expert's features of images (without autograd when it is frozen); None without one."""
        if self.depth_expert is None:
            return None
        with torch.no_grad() if self.depth_expert.frozen else contextlib.nullcontext():
            return self.depth_expert(rgb)

    def carried_expert(
        self, obs: Observation, centre: Float[Tensor, "B 3"] | None = None
    ) -> dict[str, Float[Tensor, "N Ce he we"]] | None:
        """With ``virtual_views.expert_input: cameras``: the expert's features of the camera images
        ``obs``, carried into this stage's virtual views (``N = B * views``); otherwise None."""
        vv = self.config.model.virtual_views
        if self.views is None or vv is None or vv.expert_input != "cameras" or self.depth_expert is None:
            return None
        features = self.expert_features(rearrange(obs.rgb, "b v c h w -> (b v) c h w")) or {}
        size = self.config.model.image_size
        grids = {name: max(1, size // self.depth_expert.feature_specs[name].stride) for name in features}
        cams = {name: rearrange(f, "(b v) c h w -> b v c h w", b=obs.batch_size) for name, f in features.items()}
        carried = self.views.splat_features(obs, cams, grids, centre)
        return {name: rearrange(f, "b v c h w -> (b v) c h w") for name, f in carried.items()}

    def encode(
        self, obs: Observation, expert: dict[str, Float[Tensor, "N Ce he we"]] | None = None
    ) -> Float[Tensor, "B V D h w"]:
        """Refined tokens of every view, on the ``image_size // token_stride`` grid; ``expert``: the
        depth expert's features of the views when they come from elsewhere (:meth:`carried_expert`)."""
        b, v = obs.batch_size, obs.num_views
        rgb = rearrange(obs.rgb, "b v c h w -> (b v) c h w")  # (B*V, 3, H, W)
        depth = rearrange(obs.depth, "b v c h w -> (b v) c h w")  # (B*V, 1, H, W)
        xyz = rearrange(obs.world_points(), "b v c h w -> (b v) c h w")  # (B*V, 3, H, W)

        semantic = self.semantic(rgb)
        geometry = self.geometry(depth, xyz, rgb)
        if expert is None:
            expert = self.expert_features(rgb)
        fused = self.fusion(geometry, expert)
        grid = self.neck(semantic, fused)  # (B*V, D, h, w)
        h, w = grid.shape[-2:]

        text, text_mask = self.semantic.encode_text(obs.instruction, obs.rgb.device)  # (B, T, Dt)
        limit = self.config.model.text_max_length
        text, text_mask = self.text_proj(text[:, :limit]), text_mask[:, :limit]  # (B, T, D)

        tokens = rearrange(grid, "n d h w -> n (h w) d")  # (B*V, L, D)
        points = token_points(xyz, depth > 0, (h, w))  # (B*V, L, 3)
        cond = self.proprio(obs.proprio)  # (B, D)
        if self.text_condition is not None:
            real = text_mask[..., None].to(text.dtype)  # (B, T, 1)
            cond = cond + self.text_condition((text * real).sum(1) / real.sum(1).clamp(min=1))  # (B, D)
        tokens = tokens + cond.repeat_interleave(v, dim=0)[:, None]  # (B*V, L, D)
        tokens = self.posenc(tokens, points, (h, w))  # (B*V, L, D)
        rotary = self.posenc.qk_rotary(points, self.transformer.head_dim)

        tokens = rearrange(tokens, "(b v) l d -> b v l d", b=b)  # (B, V, L, D)
        tokens = self.transformer(tokens, text, text_mask, rotary)  # (B, V, L, D)
        return rearrange(tokens, "b v (h w) d -> b v d h w", h=h)  # (B, V, D, h, w)

    def check_observation(self, obs: Observation) -> Observation:
        """The policy's one input check: :meth:`Observation.validated` (shapes, ranges, camera
        models; invalid depth set to 0), then the views, image size and proprio size of ``model``.

        Raises:
            ObservationError: naming the field at fault and the expected shape or range.
        """
        obs = obs.validated()
        m = self.config.model
        if obs.num_views != len(m.views):
            raise ObservationError(f"Observation has {obs.num_views} views, model.views has {len(m.views)}: {list(m.views)}")
        if m.virtual_views is None and obs.image_size != (m.image_size, m.image_size):
            h, w = obs.image_size
            raise ObservationError(f"Observation.rgb is {h}x{w}, expected model.image_size {m.image_size}x{m.image_size}")
        if obs.proprio.shape[1] != m.proprio_dim:
            raise ObservationError(f"Observation.proprio has size {obs.proprio.shape[1]}, expected model.proprio_dim {m.proprio_dim}")
        return obs

    def observe(self, obs: Observation, centre: Float[Tensor, "B 3"] | None = None) -> Observation:
        """What this stage's network sees: the cameras, or the virtual views (zoomed around ``centre``)."""
        return obs if self.views is None else self.views(obs, centre)

    def stage(
        self, obs: Observation, target_xyz: Float[Tensor, "B 3"] | None = None, centre: Float[Tensor, "B 3"] | None = None
    ) -> tuple[HeadOutput, Observation]:
        """This stage alone on a checked ``obs``: head predictions (``xyz`` in the stage's frame, zoomed
        around ``centre`` for the second stage) and the views it saw."""
        seen = self.observe(obs, centre)
        if centre is not None and target_xyz is not None:
            target_xyz = self.views.zoom_points(target_xyz, centre)
        return self.head(self.encode(seen, self.carried_expert(obs, centre)), seen, target_xyz), seen

    def forward(self, obs: Observation, target_xyz: Float[Tensor, "B 3"] | None = None) -> HeadOutput:
        """Raw head predictions for ``obs`` (checked by :meth:`check_observation` first), of the last
        stage, ``xyz`` in the robot-base frame; with ``target_xyz`` (training) rotation and flags read
        features there."""
        obs = self.check_observation(obs)
        out, _ = self.stage(obs, target_xyz)
        if self.fine is None:
            return out
        centre = out.xyz if target_xyz is None else target_xyz
        fine, _ = self.fine.stage(obs, target_xyz, centre)
        views = self.fine.views
        return dataclasses.replace(fine, xyz=views.unzoom(fine.xyz, centre).clamp(views.lo, views.hi))  # in the box

    def loss(self, obs: Observation, target: ActionTarget) -> dict[str, Float[Tensor, ""]]:
        """The head's named losses (``"total"`` included) for a batch (checked as in :meth:`forward`)
        and its targets.

        Two stages: the first contributes its translation loss (``coarse_trans``), the second all of
        its losses, centred on the target plus uniform ``model.virtual_views.jitter`` per axis.
        (The first stage's head must have ``trans_weight``; kinds without it are not two-stage yet.)
        """
        obs = self.check_observation(obs)
        out, seen = self.stage(obs, target.xyz)
        losses = self.head.loss(out, target, seen)
        if self.fine is None:
            return losses
        jitter = self.config.model.virtual_views.jitter
        centre = target.xyz + (torch.rand_like(target.xyz) * 2 - 1) * jitter  # (B, 3)
        zoomed = dataclasses.replace(target, xyz=self.fine.views.zoom_points(target.xyz, centre))
        fine_out, fine_seen = self.fine.stage(obs, target.xyz, centre)
        fine = self.fine.head.loss(fine_out, zoomed, fine_seen)
        # The first stage's rotation and flag outputs are unused (RVT-2): weighted 0, so that every
        # parameter still gets a gradient (DDP requires it).
        unused = losses["total"] - self.head.cfg.trans_weight * losses["trans"]
        total = fine["total"] + self.head.cfg.trans_weight * losses["trans"] + 0.0 * unused
        return {**fine, "coarse_trans": losses["trans"], "total": total}

    @torch.no_grad()
    def predict(self, obs: Observation) -> Action:
        """The action to execute, computed in eval mode without autograd (the mode is restored)."""
        was_training = self.training
        self.eval()
        try:
            head = self.head if self.fine is None else self.fine.head
            return head.decode(self(obs))
        finally:
            self.train(was_training)


def build_policy(
    cfg: PipelineConfig,
    registry: ComponentRegistry,
    resolve_weights: Callable[[WeightsRef], Path] | None = None,
) -> SpatialActorPolicy:
    """Build every slot in order (semantic, geometry, depth_expert, fusion, posenc, head) and wire them;
    a second set for the zoomed stage when ``model.virtual_views.stages == 2``.

    Each builder sees the feature specs of the slots built before it in ``ctx.specs``.

    Raises:
        RegistryError: a slot's kind is not registered.
        ValueError: feature specs do not fit together (raised by the builders, naming the slot).
    """
    fine = None
    views = cfg.model.virtual_views
    if views is not None and views.stages == 2:
        fine = SpatialActorPolicy(cfg, **_build_slots(cfg, registry, resolve_weights), zoom=views.zoom)
    return SpatialActorPolicy(cfg, **_build_slots(cfg, registry, resolve_weights), fine=fine)


def _build_slots(
    cfg: PipelineConfig, registry: ComponentRegistry, resolve_weights: Callable[[WeightsRef], Path] | None
) -> dict[str, nn.Module | None]:
    ctx = BuildContext(model=cfg.model, specs={}, resolve_weights=resolve_weights)
    modules: dict[str, nn.Module | None] = {}
    for slot in SLOTS:
        slot_cfg = getattr(cfg, slot)
        if slot_cfg is None:
            modules[slot] = None
            continue
        module = registry.entry(slot, slot_cfg.kind).build(slot_cfg, ctx)
        modules[slot] = module
        specs = getattr(module, "feature_specs", None)
        if specs is not None:
            ctx = dataclasses.replace(ctx, specs={**ctx.specs, slot: dict(specs)})
    return modules
