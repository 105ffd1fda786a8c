"""Helpers for tests and benchmarks: a ray-cast toy scene, tiny configs and test-only kinds.

The test-only kinds (``conv_semantic``, a 2-layer conv semantic encoder with a bag-of-bytes text
encoder, and ``frozen_conv_expert``, a small frozen depth expert) are registered only through
:data:`TESTING_PLUGIN`, never by the built-in plugins.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any, Literal

import torch
import torch.nn.functional as F
from einops import rearrange
from jaxtyping import Bool, Float
from pydantic import Field, PositiveInt
from torch import Tensor, nn

from .build import BuildContext
from .config.base import DepthExpertConfig, ModelConfig, PipelineConfig, SemanticEncoderConfig
from .geometry import pixel_grid
from .hookspecs import hookimpl
from .interfaces import ActionTarget, DepthExpert, FeatureSpec, Observation, SemanticEncoder
from .registry import ComponentRegistrar, ComponentRegistry
from .workspace import DEFAULT_WORKSPACE_BOUNDS

__all__ = [
    "TESTING_PLUGIN",
    "ConvSemantic",
    "ConvSemanticConfig",
    "FrozenConvExpert",
    "FrozenConvExpertConfig",
    "look_at",
    "tiny_batch",
    "tiny_model_config",
    "tiny_observation",
    "tiny_pipeline_config",
    "tiny_registry",
]

INSTRUCTIONS = ("pick up the red ball", "touch the ball", "push the red sphere left", "lift the ball")


def look_at(eye: Float[Tensor, "*B 3"], target: Float[Tensor, "*B 3"]) -> Float[Tensor, "*B 4 4"]:
    """OpenCV ``cam_to_world`` (x right, y down, z forward) of a camera at ``eye`` facing ``target``."""
    up = torch.tensor([0.0, 0.0, 1.0], dtype=eye.dtype).expand_as(eye)
    z = F.normalize(target - eye, dim=-1)
    x = F.normalize(torch.linalg.cross(z, up, dim=-1), dim=-1)
    y = torch.linalg.cross(z, x, dim=-1)
    pose = torch.zeros(*eye.shape[:-1], 4, 4, dtype=eye.dtype)
    pose[..., :3, :3] = torch.stack([x, y, z], dim=-1)
    pose[..., :3, 3] = eye
    pose[..., 3, 3] = 1.0
    return pose


def tiny_batch(
    B: int = 2, V: int = 3, H: int = 32, W: int | None = None, seed: int = 0, proprio_dim: int | None = None
) -> tuple[Observation, ActionTarget]:
    """A geometrically consistent toy batch and its target.

    Each scene is a checkered table (``|x - cx| < 0.4``, ``|y| < 0.5``, ``z = 0``) with a red ball on
    it, ray-cast exactly from ``V`` cameras on a circle around the workspace that look at its centre.
    Like real observations it is in the robot-base frame: the table is centred on the default
    workspace (``cx = 0.615``, :data:`~spatialactor_core.workspace.DEFAULT_WORKSPACE_BOUNDS`).
    Pixels that hit nothing, and 3 % dropped at random, have depth 0. The target is the top of the
    ball, with random rotation bins and flags. ``proprio_dim`` defaults to ``ModelConfig``'s.
    """
    W = H if W is None else W
    proprio_dim = ModelConfig.model_fields["proprio_dim"].default if proprio_dim is None else proprio_dim
    g = torch.Generator().manual_seed(seed)
    lo, hi = DEFAULT_WORKSPACE_BOUNDS
    table = torch.tensor([(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, 0.0])  # table centre, robot-base frame
    radius = 0.06 + 0.04 * torch.rand(B, generator=g)  # (B,)
    centre = torch.stack(
        [(torch.rand(B, generator=g) - 0.5) * 0.5, (torch.rand(B, generator=g) - 0.5) * 0.6, radius], dim=-1
    ) + table  # (B, 3)
    azimuth = torch.arange(V) / V * 2 * math.pi + 0.3 * torch.rand(B, V, generator=g)  # (B, V)
    eye = torch.stack([0.8 * azimuth.cos(), 0.8 * azimuth.sin(), 0.8 + 0.2 * torch.rand(B, V, generator=g)], -1) + table
    cam_to_world = look_at(eye, table.expand_as(eye))  # (B, V, 4, 4)
    f = 0.9 * W
    intrinsics = torch.tensor([[f, 0.0, W / 2], [0.0, f, H / 2], [0.0, 0.0, 1.0]]).expand(B, V, 3, 3)

    rays = torch.einsum("bvij,hwj->bvhwi", torch.linalg.inv(intrinsics), pixel_grid(H, W))  # (B, V, H, W, 3), z = 1
    dirs = torch.einsum("bvij,bvhwj->bvhwi", cam_to_world[..., :3, :3], rays)  # (B, V, H, W, 3)
    origin = cam_to_world[..., None, None, :3, 3]  # (B, V, 1, 1, 3)
    t_plane = -origin[..., 2] / dirs[..., 2].clamp(max=-1e-6)  # (B, V, H, W)
    hit = origin + t_plane[..., None] * dirs
    on_table = ((hit[..., 0] - table[0]).abs() < 0.4) & (hit[..., 1].abs() < 0.5) & (dirs[..., 2] < 0)
    t_plane = torch.where(on_table, t_plane, torch.full_like(t_plane, math.inf))
    oc = origin - centre[:, None, None, None]  # (B, V, 1, 1, 3)
    a, b_ = (dirs**2).sum(-1), 2 * (dirs * oc).sum(-1)
    c = (oc**2).sum(-1) - radius[:, None, None, None] ** 2
    disc = b_**2 - 4 * a * c
    t_ball = (-b_ - disc.clamp_min(0).sqrt()) / (2 * a)
    t_ball = torch.where((disc > 0) & (t_ball > 0), t_ball, torch.full_like(t_ball, math.inf))
    depth = torch.minimum(t_plane, t_ball)  # (B, V, H, W): along the optical axis, since rays have z = 1
    ball = t_ball <= t_plane
    dropped = torch.rand(depth.shape, generator=g) < 0.03
    depth = torch.where(torch.isfinite(depth) & ~dropped, depth, torch.zeros_like(depth))

    point = origin + depth[..., None] * dirs  # (B, V, H, W, 3)
    checker = (((point[..., 0] - table[0]) / 0.1).floor() + (point[..., 1] / 0.1).floor()).remainder(2)
    table_rgb = torch.stack([0.4 + 0.3 * checker, 0.4 + 0.3 * checker, 0.35 + 0.3 * checker], dim=-1)
    ball_rgb = torch.tensor([0.9, 0.1, 0.1]) * (0.5 + 0.5 * torch.rand(depth.shape, generator=g))[..., None]
    rgb = torch.where(ball[..., None], ball_rgb, table_rgb) * (depth > 0)[..., None]

    obs = Observation(
        rgb=rearrange(rgb, "b v h w c -> b v c h w").contiguous(),
        depth=depth[:, :, None].contiguous(),
        intrinsics=intrinsics.contiguous(),
        cam_to_world=cam_to_world,
        proprio=torch.randn(B, proprio_dim, generator=g),
        instruction=[INSTRUCTIONS[i % len(INSTRUCTIONS)] for i in range(B)],
    )
    target = ActionTarget(
        xyz=centre + torch.stack([torch.zeros(B), torch.zeros(B), radius], -1),
        rot_bins=torch.randint(0, 72, (B, 3), generator=g),
        gripper_open=torch.randint(0, 2, (B,), generator=g),
        ignore_collision=torch.randint(0, 2, (B,), generator=g),
    )
    return obs, target


def perfect_heatmap(
    obs: Observation, xyz: Float[Tensor, "B 3"], sigma: float = 1.5
) -> Float[Tensor, "B V H W"]:
    """Heatmap logits of a perfect prediction: a Gaussian (``sigma`` pixels) at the projection of
    ``xyz`` in every view, as the head's loss targets them."""
    b, v = obs.batch_size, obs.num_views
    h, w = obs.image_size
    uv, _, _ = obs.project(xyz[:, None, None].expand(b, v, 1, 3).to(obs.cam_to_world))
    centres = pixel_grid(h, w, dtype=uv.dtype)[..., :2]  # (H, W, 2)
    d2 = ((centres - uv[:, :, 0, None, None]) ** 2).sum(-1)  # (B, V, H, W)
    return -d2 / (2 * sigma**2)


def tiny_observation(B: int = 2, V: int = 3, H: int = 32, W: int | None = None, seed: int = 0) -> Observation:
    """The observation of :func:`tiny_batch`."""
    return tiny_batch(B, V, H, W, seed)[0]


class ConvSemanticConfig(SemanticEncoderConfig):
    """Test-only semantic encoder: two convs (strides 4 and 8) and bag-of-bytes text tokens."""

    kind: Literal["conv_semantic"] = "conv_semantic"
    channels: PositiveInt = Field(16, description="Channels of the stride-4 map (the stride-8 map has twice).")
    text_dim: PositiveInt = Field(32, description="Width of the byte embeddings.")

    @classmethod
    def tiny(cls) -> ConvSemanticConfig:
        return cls()


class ConvSemantic(SemanticEncoder):
    """A 4x4/4 patchify conv then a 3x3/2 conv; text = embedding of each UTF-8 byte."""

    def __init__(self, channels: int, text_dim: int, max_length: int, image_features: bool) -> None:
        super().__init__()
        self.max_length, self._text_dim = max_length, text_dim
        self.image_features = image_features
        if image_features:
            self.conv1 = nn.Conv2d(3, channels, kernel_size=4, stride=4)
            self.conv2 = nn.Conv2d(channels, 2 * channels, kernel_size=3, stride=2, padding=1)
        self.bytes = nn.Embedding(256, text_dim)
        self.position = nn.Parameter(torch.zeros(max_length, text_dim))
        self._specs = {"s4": FeatureSpec(channels, 4), "s8": FeatureSpec(2 * channels, 8)} if image_features else {}

    @property
    def feature_specs(self) -> Mapping[str, FeatureSpec]:
        return self._specs

    @property
    def text_dim(self) -> int:
        return self._text_dim

    def forward(self, rgb: Float[Tensor, "N 3 H W"]) -> dict[str, Float[Tensor, "N C h w"]]:
        if not self.image_features:
            return {}
        s4 = F.relu(self.conv1(rgb * 2 - 1))  # (N, C, H/4, W/4)
        return {"s4": s4, "s8": F.relu(self.conv2(s4))}  # (N, 2C, H/8, W/8)

    def encode_text(
        self, instruction: list[str], device: torch.device
    ) -> tuple[Float[Tensor, "B L D"], Bool[Tensor, "B L"]]:
        ids = torch.zeros(len(instruction), self.max_length, dtype=torch.long, device=device)
        mask = torch.zeros(len(instruction), self.max_length, dtype=torch.bool, device=device)
        for i, text in enumerate(instruction):
            data = list(text.encode("utf-8"))[: self.max_length]
            ids[i, : len(data)] = torch.tensor(data, dtype=torch.long)
            mask[i, : len(data)] = True
        return self.bytes(ids) + self.position, mask  # (B, L, D)


class FrozenConvExpertConfig(DepthExpertConfig):
    """Test-only depth expert: a stride-8 patchify conv, then ``levels`` 3x3 convs, one level each."""

    kind: Literal["frozen_conv_expert"] = "frozen_conv_expert"
    channels: PositiveInt = Field(12, description="Channels of every level.")
    levels: PositiveInt = Field(2, description="Number of output levels (all at stride 8, like ViT taps).")

    @classmethod
    def tiny(cls) -> FrozenConvExpertConfig:
        return cls()


class FrozenConvExpert(DepthExpert):
    """Small conv stand-in for Depth-Anything's encoder; frozen unless ``freeze`` is False."""

    def __init__(self, channels: int, levels: int, freeze: bool) -> None:
        super().__init__()
        self.stem = nn.Conv2d(3, channels, kernel_size=8, stride=8)
        self.blocks = nn.ModuleList(nn.Conv2d(channels, channels, 3, padding=1) for _ in range(levels))
        self._frozen = freeze
        self.requires_grad_(not freeze)
        self._specs = {f"layer{i}": FeatureSpec(channels, 8) for i in range(levels)}

    @property
    def feature_specs(self) -> Mapping[str, FeatureSpec]:
        return self._specs

    @property
    def frozen(self) -> bool:
        return self._frozen

    def forward(self, rgb: Float[Tensor, "N 3 H W"]) -> dict[str, Float[Tensor, "N C h w"]]:
        x = self.stem(rgb)  # (N, C, H/8, W/8)
        out = {}
        for name, block in zip(self._specs, self.blocks, strict=True):
            x = F.gelu(block(x))
            out[name] = x
        return out


def _build_conv_semantic(cfg: ConvSemanticConfig, ctx: BuildContext) -> ConvSemantic:
    return ConvSemantic(cfg.channels, cfg.text_dim, ctx.model.text_max_length, cfg.image_features)


def _build_frozen_conv_expert(cfg: FrozenConvExpertConfig, ctx: BuildContext) -> FrozenConvExpert:
    return FrozenConvExpert(cfg.channels, cfg.levels, cfg.freeze)


class _TestingPlugin:
    """Registers the test-only kinds; pass it as ``extra=[("testing", TESTING_PLUGIN)]``."""

    @hookimpl
    def spatialactor_register_components(self, registry: ComponentRegistrar) -> None:
        registry.add(ConvSemanticConfig, build=_build_conv_semantic, tiny=ConvSemanticConfig.tiny)
        registry.add(FrozenConvExpertConfig, build=_build_frozen_conv_expert, tiny=FrozenConvExpertConfig.tiny)


TESTING_PLUGIN = _TestingPlugin()


def tiny_registry() -> ComponentRegistry:
    """A registry with the built-in kinds and the test-only kinds (no entry points loaded), filled
    through the ``spatialactor_register_components`` hook like a Catalog's."""
    from .plugins import make_plugin_manager

    pm, _ = make_plugin_manager(autoload=False, extra=[("testing", TESTING_PLUGIN)])
    registry = ComponentRegistry()
    for impl in pm.hook.spatialactor_register_components.get_hookimpls():
        impl.function(registry=registry.scoped(impl.plugin_name))
    return registry


def tiny_model_config(**overrides: Any) -> ModelConfig:
    """32x32 images, 3 views, width 48, 2 heads, 1 view + 1 scene layer, 8x8 tokens per view."""
    fields: dict[str, Any] = dict(
        image_size=32,
        views=("front", "left", "right"),
        width=48,
        heads=2,
        view_layers=1,
        scene_layers=1,
        ffn_mult=2,
        dropout=0.0,
        token_stride=4,
        neck_width=32,
        text_max_length=24,
    )
    return ModelConfig(**{**fields, **overrides})


def tiny_pipeline_config(**slots: Any) -> PipelineConfig:
    """The full SpatialActor (SGM gate, 3D rotary, heatmap head) at tiny size; ``slots`` replace
    slot configs (or ``model``) by name, e.g. ``tiny_pipeline_config(depth_expert=None, fusion=...)``."""
    registry = tiny_registry()
    fields: dict[str, Any] = dict(
        semantic=ConvSemanticConfig.tiny(),
        geometry=registry.entry("geometry", "depth_resnet").tiny(),
        depth_expert=FrozenConvExpertConfig.tiny(),
        fusion=registry.entry("fusion", "sgm_gate").tiny(),
        posenc=registry.entry("posenc", "rotary3d").tiny(),
        head=registry.entry("head", "heatmap_se3").tiny(),
        model=tiny_model_config(),
    )
    return PipelineConfig(**{**fields, **slots})
