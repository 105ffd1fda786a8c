"""The Spatial Transformer: view-level blocks inside each view, then scene-level blocks over all
views' tokens and the text tokens.

Blocks are pre-norm (``x + Drop(Attn(LN(x)))``, ``x + Drop(GEGLU(LN(x)))``) and use
:func:`torch.nn.functional.scaled_dot_product_attention`. Optional per-token rotary tables rotate
queries and keys inside every attention (the ``qk`` variant of the 3D rotary encoding); text tokens
get the identity rotation.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from einops import rearrange
from jaxtyping import Bool, Float
from timm.layers import GluMlp
from torch import Tensor, nn

from .interfaces.posenc import RotaryTables

__all__ = ["Attention", "SpatialTransformer", "TransformerBlock", "apply_rotary", "rotate_pairs"]


def rotate_pairs(x: Float[Tensor, "*B D"]) -> Float[Tensor, "*B D"]:
    """``rot``: each feature pair ``(f_2i, f_2i+1)`` becomes ``(-f_2i+1, f_2i)``."""
    pairs = rearrange(x, "... (d two) -> ... d two", two=2)  # (*B, D/2, 2)
    rotated = torch.stack([-pairs[..., 1], pairs[..., 0]], dim=-1)  # (*B, D/2, 2)
    return rearrange(rotated, "... d two -> ... (d two)")  # (*B, D)


def apply_rotary(
    x: Float[Tensor, "*B D"], cos: Float[Tensor, "*#B D"], sin: Float[Tensor, "*#B D"]
) -> Float[Tensor, "*B D"]:
    """``x * cos + rot(x) * sin`` (the paper's rotary equation; tables broadcast against ``x``)."""
    return x * cos + rotate_pairs(x) * sin


class Attention(nn.Module):
    """Multi-head self-attention with an optional key mask and optional q/k rotary tables."""

    def __init__(self, width: int, heads: int, dropout: float) -> None:
        super().__init__()
        self.heads, self.dropout = heads, dropout
        self.qkv = nn.Linear(width, 3 * width)
        self.proj = nn.Linear(width, width)
        self.proj_drop = nn.Dropout(dropout)

    def forward(
        self,
        x: Float[Tensor, "N L D"],
        key_mask: Bool[Tensor, "N L"] | None = None,
        rotary: RotaryTables | None = None,
    ) -> Float[Tensor, "N L D"]:
        """Attend over the ``L`` tokens; ``key_mask`` is True for keys that may be attended."""
        q, k, v = rearrange(self.qkv(x), "n l (three h d) -> three n h l d", three=3, h=self.heads)  # (N, h, L, Dh)
        if rotary is not None:
            cos, sin = rotary.cos[:, None], rotary.sin[:, None]  # (N, 1, L, Dh)
            q, k = apply_rotary(q, cos, sin), apply_rotary(k, cos, sin)
        mask = None if key_mask is None else key_mask[:, None, None, :]  # (N, 1, 1, L)
        out = F.scaled_dot_product_attention(
            q, k, v, attn_mask=mask, dropout_p=self.dropout if self.training else 0.0
        )  # (N, h, L, Dh)
        out = rearrange(out, "n h l d -> n l (h d)")  # (N, L, D)
        return self.proj_drop(self.proj(out))


class TransformerBlock(nn.Module):
    """Pre-norm self-attention + GEGLU feed-forward block."""

    def __init__(self, width: int, heads: int, ffn_mult: int, dropout: float) -> None:
        super().__init__()
        self.norm1 = nn.LayerNorm(width)
        self.attn = Attention(width, heads, dropout)
        self.norm2 = nn.LayerNorm(width)
        # GluMlp splits its hidden layer in two halves: value * GELU(gate).
        self.ffn = GluMlp(width, hidden_features=2 * ffn_mult * width, act_layer=nn.GELU, drop=dropout)
        self.drop = nn.Dropout(dropout)

    def forward(
        self,
        x: Float[Tensor, "N L D"],
        key_mask: Bool[Tensor, "N L"] | None = None,
        rotary: RotaryTables | None = None,
    ) -> Float[Tensor, "N L D"]:
        x = x + self.drop(self.attn(self.norm1(x), key_mask, rotary))
        return x + self.drop(self.ffn(self.norm2(x)))


class SpatialTransformer(nn.Module):
    """View-level blocks per view, then scene-level blocks over all views plus text.

    Args:
        width: token width ``D``.
        heads: attention heads (``D`` divisible by ``heads``).
        view_layers: blocks applied inside each view.
        scene_layers: blocks applied over the concatenation of all views' tokens and the text.
        ffn_mult: GEGLU hidden width as a multiple of ``D``.
        dropout: dropout in attention, feed-forward and residual branches.
    """

    def __init__(
        self, width: int, heads: int, view_layers: int, scene_layers: int, ffn_mult: int, dropout: float
    ) -> None:
        super().__init__()
        if width % heads:
            raise ValueError(f"SpatialTransformer: width={width} is not divisible by heads={heads}")
        self.width, self.heads = width, heads
        self.view_blocks = nn.ModuleList(TransformerBlock(width, heads, ffn_mult, dropout) for _ in range(view_layers))
        self.scene_blocks = nn.ModuleList(
            TransformerBlock(width, heads, ffn_mult, dropout) for _ in range(scene_layers)
        )
        self.norm = nn.LayerNorm(width)

    @property
    def head_dim(self) -> int:
        """Width of one attention head (the size q/k rotary tables must have)."""
        return self.width // self.heads

    def forward(
        self,
        tokens: Float[Tensor, "B V L D"],
        text: Float[Tensor, "B T D"],
        text_mask: Bool[Tensor, "B T"],
        rotary: RotaryTables | None = None,
    ) -> Float[Tensor, "B V L D"]:
        """Refine the visual tokens.

        Args:
            tokens: visual tokens of every view.
            text: text tokens, already projected to width ``D``.
            text_mask: True for real text tokens; padded ones are never attended.
            rotary: per-token q/k tables of the visual tokens, with leading dim ``B*V`` (i.e.
                ``cos`` is ``(B*V, L, Dh)``), or None.

        Returns:
            The refined visual tokens (the text tokens are dropped after the scene-level blocks).
        """
        b, v, l, _ = tokens.shape
        x = rearrange(tokens, "b v l d -> (b v) l d")  # (B*V, L, D)
        for block in self.view_blocks:
            x = block(x, None, rotary)

        x = rearrange(x, "(b v) l d -> b (v l) d", b=b)  # (B, V*L, D)
        x = torch.cat([x, text], dim=1)  # (B, V*L + T, D)
        visual_mask = torch.ones(b, v * l, dtype=torch.bool, device=x.device)
        key_mask = torch.cat([visual_mask, text_mask.to(torch.bool)], dim=1)  # (B, V*L + T)
        scene_rotary = None if rotary is None else _scene_tables(rotary, b, text.shape[1])
        for block in self.scene_blocks:
            x = block(x, key_mask, scene_rotary)

        x = self.norm(x[:, : v * l])  # (B, V*L, D)
        return rearrange(x, "b (v l) d -> b v l d", v=v)  # (B, V, L, D)


def _scene_tables(rotary: RotaryTables, batch: int, text_len: int) -> RotaryTables:
    """Per-view tables ``(B*V, L, Dh)`` -> scene tables ``(B, V*L + T, Dh)``; text is unrotated."""
    cos = rearrange(rotary.cos, "(b v) l d -> b (v l) d", b=batch)  # (B, V*L, Dh)
    sin = rearrange(rotary.sin, "(b v) l d -> b (v l) d", b=batch)  # (B, V*L, Dh)
    ones = cos.new_ones(batch, text_len, cos.shape[-1])  # (B, T, Dh)
    return RotaryTables(cos=torch.cat([cos, ones], dim=1), sin=torch.cat([sin, torch.zeros_like(ones)], dim=1))
