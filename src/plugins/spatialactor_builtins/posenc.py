"""Position encodings: the paper's 3D rotary encoding, a learned 2D grid embedding, and none."""

from __future__ import annotations

import torch
import torch.nn.functional as F
from einops import rearrange, repeat
from jaxtyping import Float
from torch import Tensor, nn

from spatialactor_core.build import BuildContext
from spatialactor_core.interfaces import PositionEncoding, RotaryTables
from spatialactor_core.transformer import apply_rotary

from .config import Learned2DConfig, NoPositionEncodingConfig, Rotary3DConfig

__all__ = [
    "Learned2D",
    "NoPositionEncoding",
    "Rotary3D",
    "build_learned2d",
    "build_none",
    "build_rotary3d",
    "rotary3d_tables",
]


def rotary3d_tables(
    xyz: Float[Tensor, "*B 3"], dim: int, base: float
) -> tuple[Float[Tensor, "*B D"], Float[Tensor, "*B D"]]:
    """``(cos_pos, sin_pos)`` of the paper, each of width ``dim``.

    ``d = dim / 3`` dims per axis; ``omega_k = base^(-2k/d)`` for ``k = 0 .. d/2 - 1``; the angles
    ``omega_k * u`` for ``u`` in x, y, z are concatenated over the axes, and each angle serves one
    feature pair ``(f_2i, f_2i+1)``, so it appears twice in a row. When ``dim`` is not a multiple
    of 6 (the paper's D = 512), ``d`` is ``dim // 3`` rounded down to even and the last
    ``dim - 3d`` features are left unrotated (cos 1, sin 0).

    Raises:
        ValueError: ``dim`` is odd or below 6.
    """
    if dim % 2 or dim < 6:
        raise ValueError(f"rotary3d: width {dim} must be even and at least 6 (D/3 dims per axis, in pairs)")
    d = dim // 3 // 2 * 2
    k = torch.arange(d // 2, device=xyz.device, dtype=xyz.dtype)  # (d/2,)
    omega = base ** (-2.0 * k / d)  # (d/2,)
    angles = rearrange(xyz[..., :, None] * omega, "... u k -> ... (u k)")  # (*B, 3*d/2): x, then y, then z
    angles = repeat(angles, "... a -> ... (a two)", two=2)  # (*B, 3d)
    cos, sin = angles.cos(), angles.sin()
    if dim > 3 * d:
        rest = angles.new_zeros(*angles.shape[:-1], dim - 3 * d)  # (*B, D - 3d): unrotated
        cos, sin = torch.cat([cos, rest + 1], dim=-1), torch.cat([sin, rest], dim=-1)  # (*B, D)
    return cos, sin


class Rotary3D(PositionEncoding):
    """The paper's 3D rotary encoding, on token features (``features``) or on queries/keys (``qk``).

    Args:
        width: token width ``D`` (even, at least 6).
        base: the frequency base lambda.
        on_features: True: rotate the token features in ``forward`` (the reference); False:
            ``forward`` is the identity and :meth:`qk_rotary` returns per-head tables.
        scale: multiplies xyz before encoding.
    """

    def __init__(self, width: int, base: float, on_features: bool, scale: float) -> None:
        super().__init__()
        if width % 2 or width < 6:
            raise ValueError(f"posenc.rotary3d: width={width} must be even and at least 6")
        self.width, self.base, self.on_features, self.scale = width, base, on_features, scale

    def forward(
        self, tokens: Float[Tensor, "N L D"], xyz: Float[Tensor, "N L 3"], grid_hw: tuple[int, int]
    ) -> Float[Tensor, "N L D"]:
        if not self.on_features:
            return tokens
        cos, sin = rotary3d_tables(xyz * self.scale, self.width, self.base)  # (N, L, D)
        return apply_rotary(tokens, cos, sin)

    def qk_rotary(self, xyz: Float[Tensor, "N L 3"], head_dim: int) -> RotaryTables | None:
        if self.on_features:
            return None
        if head_dim % 2 or head_dim < 6:
            raise ValueError(f"posenc.rotary3d (qk): head_dim={head_dim} must be even and at least 6")
        cos, sin = rotary3d_tables(xyz * self.scale, head_dim, self.base)  # (N, L, Dh)
        return RotaryTables(cos=cos, sin=sin)


class Learned2D(PositionEncoding):
    """A learned embedding per token-grid position, added to the tokens (resized if the grid differs)."""

    def __init__(self, width: int, grid: int, init_std: float) -> None:
        super().__init__()
        self.grid = grid
        self.embed = nn.Parameter(torch.empty(1, width, grid, grid))
        nn.init.trunc_normal_(self.embed, std=init_std)

    def forward(
        self, tokens: Float[Tensor, "N L D"], xyz: Float[Tensor, "N L 3"], grid_hw: tuple[int, int]
    ) -> Float[Tensor, "N L D"]:
        embed = self.embed
        if tuple(grid_hw) != (self.grid, self.grid):
            embed = F.interpolate(embed, size=grid_hw, mode="bilinear", align_corners=False)  # (1, D, h, w)
        return tokens + rearrange(embed, "1 d h w -> 1 (h w) d")  # (N, L, D)


class NoPositionEncoding(PositionEncoding):
    """Identity: tokens carry no position information."""

    def forward(
        self, tokens: Float[Tensor, "N L D"], xyz: Float[Tensor, "N L 3"], grid_hw: tuple[int, int]
    ) -> Float[Tensor, "N L D"]:
        return tokens


def build_rotary3d(cfg: Rotary3DConfig, ctx: BuildContext) -> Rotary3D:
    """Build ``posenc.rotary3d``; in ``qk`` mode the head width ``width / heads`` must be even and >= 6."""
    head_dim = ctx.model.width // ctx.model.heads
    if cfg.mode == "qk" and (head_dim % 2 or head_dim < 6):
        raise ValueError(
            f"posenc.rotary3d: mode='qk' needs an even width/heads >= 6, got {ctx.model.width}/{ctx.model.heads}"
        )
    return Rotary3D(ctx.model.width, cfg.base, cfg.mode == "features", cfg.scale)


def build_learned2d(cfg: Learned2DConfig, ctx: BuildContext) -> Learned2D:
    """Build ``posenc.learned2d`` sized to the ``image_size // token_stride`` grid."""
    return Learned2D(ctx.model.width, ctx.model.image_size // ctx.model.token_stride, cfg.init_std)


def build_none(cfg: NoPositionEncodingConfig, ctx: BuildContext) -> NoPositionEncoding:
    """Build ``posenc.none``."""
    return NoPositionEncoding()
