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
from .geometry import unproject_depth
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

    Build it with :func:`build_policy`; the constructor takes already-built modules.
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
    ) -> None:
        super().__init__()
        m = config.model
        self.config = config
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

    def encode(self, obs: Observation) -> Float[Tensor, "B V D h w"]:
        """Refined tokens of every view, on the ``image_size // token_stride`` grid."""
        b, v = obs.batch_size, obs.num_views
        rgb = rearrange(obs.rgb, "b v c h w -> (b v) c h w")  # (B*V, 3, H, W)
        depth = rearrange(obs.depth, "b v c h w -> (b v) c h w")  # (B*V, 1, H, W)
        intrinsics = rearrange(obs.intrinsics, "b v i j -> (b v) i j")  # (B*V, 3, 3)
        cam_to_world = rearrange(obs.cam_to_world, "b v i j -> (b v) i j")  # (B*V, 4, 4)
        xyz = unproject_depth(depth, intrinsics, cam_to_world)  # (B*V, 3, H, W)

        semantic = self.semantic(rgb)
        geometry = self.geometry(depth, xyz, rgb)
        expert = None
        if self.depth_expert is not None:
            frozen = self.depth_expert.frozen
            with torch.no_grad() if frozen else contextlib.nullcontext():
                expert = self.depth_expert(rgb)
        fused = self.fusion(geometry, expert)
        grid = self.neck(semantic, fused)  # (B*V, D, h, w)
        h, w = grid.shape[-2:]

        tokens = rearrange(grid, "n d h w -> n (h w) d")  # (B*V, L, D)
        points = token_points(xyz, depth > 0, (h, w))  # (B*V, L, 3)
        prop = self.proprio(obs.proprio)  # (B, D)
        tokens = tokens + prop.repeat_interleave(v, dim=0)[:, None]  # (B*V, L, D)
        tokens = self.posenc(tokens, points, (h, w))  # (B*V, L, D)
        rotary = self.posenc.qk_rotary(points, self.transformer.head_dim)

        text, text_mask = self.semantic.encode_text(obs.instruction, obs.rgb.device)  # (B, T, Dt)
        limit = self.config.model.text_max_length
        text, text_mask = self.text_proj(text[:, :limit]), text_mask[:, :limit]  # (B, T, D)

        tokens = rearrange(tokens, "(b v) l d -> b v l d", b=b)  # (B, V, L, D)
        tokens = self.transformer(tokens, text, text_mask, rotary)  # (B, V, L, D)
        return rearrange(tokens, "b v (h w) d -> b v d h w", h=h)  # (B, V, D, h, w)

    def forward(self, obs: Observation, target_xyz: Float[Tensor, "B 3"] | None = None) -> HeadOutput:
        """Raw head predictions; with ``target_xyz`` (training) rotation and flags read features there."""
        return self.head(self.encode(obs), obs, target_xyz)

    def loss(self, obs: Observation, target: ActionTarget) -> dict[str, Float[Tensor, ""]]:
        """The head's named losses (``"total"`` included) for a batch and its targets."""
        return self.head.loss(self(obs, target.xyz), target, obs)

    @torch.no_grad()
    def predict(self, obs: Observation) -> Action:
        """The action to execute, computed in eval mode without autograd (the mode is restored)."""
        was_training = self.training
        self.eval()
        try:
            return self.head.decode(self(obs))
        finally:
            self.train(was_training)


def build_policy(
    cfg: PipelineConfig,
    registry: ComponentRegistry,
    resolve_weights: Callable[[WeightsRef], Path] | None = None,
) -> SpatialActorPolicy:
    """Build every slot in order (semantic, geometry, depth_expert, fusion, posenc, head) and wire them.

    Each builder sees the feature specs of the slots built before it in ``ctx.specs``.

    Raises:
        RegistryError: a slot's kind is not registered.
        ValueError: feature specs do not fit together (raised by the builders, naming the slot).
    """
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
    return SpatialActorPolicy(cfg, **modules)
