"""DINOv2 (transformers ``Dinov2Model``) as a semantic encoder, with spatialactor-clip's text tower.

Built from ``Dinov2Config`` with random init, or loaded from a local directory with
``local_files_only=True``; nothing is downloaded.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path

import torch
import torch.nn.functional as F
from einops import rearrange
from jaxtyping import Float
from spatialactor_clip.model import ClipEncoder, freeze_
from spatialactor_core.errors import WeightsError
from spatialactor_core.pretrained import from_pretrained_strict
from spatialactor_core.interfaces.specs import FeatureSpec
from torch import Tensor, nn
from transformers import Dinov2Config, Dinov2Model

from .config import DINO_VARIANTS

__all__ = ["IMAGENET_MEAN", "IMAGENET_STD", "DinoEncoder", "DinoImageTower", "dinov2_config", "load_dinov2"]

IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)


def dinov2_config(variant: str) -> Dinov2Config:
    """The transformers config of a DINOv2 variant (ViT-S/14, ViT-B/14 at 518, or tiny)."""
    size = DINO_VARIANTS[variant]
    return Dinov2Config(
        hidden_size=size.hidden, num_hidden_layers=size.blocks, num_attention_heads=size.heads, patch_size=size.patch,
        image_size=28 if variant == "tiny" else 518, mlp_ratio=4, layerscale_value=1.0,
    )  # fmt: skip


def load_dinov2(path: Path, variant: str, *, owner: str) -> Dinov2Model:
    """A ``Dinov2Model`` from a local directory, refused unless it is DINOv2 of ``variant``.

    Raises:
        WeightsError: the directory is missing, of another model type or of another size.
    """
    path = Path(path)
    if not (path / "config.json").is_file():
        raise WeightsError(f"{owner}: {path} is not a transformers checkpoint directory (expected DINOv2 {variant})")
    found = json.loads((path / "config.json").read_text()).get("model_type")
    if found != "dinov2":
        raise WeightsError(f"{owner}: {path} holds a {found!r} checkpoint, expected 'dinov2' (DINOv2 {variant})")
    model = from_pretrained_strict(Dinov2Model, path, owner=owner, expected=f"DINOv2 {variant}")
    size = DINO_VARIANTS[variant]
    want = {"hidden_size": size.hidden, "num_hidden_layers": size.blocks, "num_attention_heads": size.heads,
            "patch_size": size.patch}  # fmt: skip
    diff = {k: (getattr(model.config, k), v) for k, v in want.items() if getattr(model.config, k) != v}
    if diff:
        shown = ", ".join(f"{k}={got} (expected {v})" for k, (got, v) in diff.items())
        raise WeightsError(f"{owner}: {path} holds another architecture than DINOv2 {variant}: {shown}")
    return model


class DinoImageTower(nn.Module):
    """Tapped DINOv2 blocks (after the final layer norm, CLS and registers dropped) as maps ``layer{i}``.

    The declared stride is ``round(image_size / grid)`` for the token grid of an ``image_size`` input.
    Blocks after the deepest tap and the mask token are removed from ``model``.
    """

    def __init__(
        self, model: Dinov2Model, layer_ids: Sequence[int], *, image_size: int, input_size: int | None, freeze: bool
    ) -> None:
        super().__init__()
        model.encoder.layer = model.encoder.layer[: max(layer_ids) + 1]
        model.embeddings.mask_token = None
        self.model, self.layer_ids, self.input_size, self.frozen = model, tuple(layer_ids), input_size, freeze
        self.patch, width = int(model.config.patch_size), int(model.config.hidden_size)
        self.register_buffer("pixel_mean", torch.tensor(IMAGENET_MEAN).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("pixel_std", torch.tensor(IMAGENET_STD).view(1, 3, 1, 1), persistent=False)
        grid = self._resized(image_size) // self.patch
        self.specs = {f"layer{i}": FeatureSpec(width, max(1, round(image_size / grid))) for i in self.layer_ids}
        if freeze:
            freeze_(self)

    def train(self, mode: bool = True) -> DinoImageTower:
        """Set the mode; a frozen tower stays in eval mode."""
        return super().train(mode and not self.frozen)

    def _resized(self, side: int) -> int:
        return self.input_size or max(self.patch, round(side / self.patch) * self.patch)

    def forward(self, rgb: Float[Tensor, "N 3 H W"]) -> dict[str, Float[Tensor, "N C h w"]]:
        """Per-block maps of images in ``[0, 1]``."""
        size = (self._resized(rgb.shape[-2]), self._resized(rgb.shape[-1]))
        if size != tuple(rgb.shape[-2:]):
            rgb = F.interpolate(rgb, size=size, mode="bilinear", align_corners=False)  # (N, 3, H', W')
        x = (rgb - self.pixel_mean) / self.pixel_std
        h, w = size[0] // self.patch, size[1] // self.patch
        with torch.set_grad_enabled(torch.is_grad_enabled() and not self.frozen):
            hidden = self.model(pixel_values=x, output_hidden_states=True).hidden_states  # [embeddings, block 0, ...]
            out = {}
            for i in self.layer_ids:
                tokens = self.model.layernorm(hidden[i + 1])  # (N, prefix + h*w, C)
                tokens = tokens[:, tokens.shape[1] - h * w :]  # (N, h*w, C)
                out[f"layer{i}"] = rearrange(tokens, "n (h w) c -> n c h w", h=h, w=w)  # (N, C, h, w)
        return out


class DinoEncoder(ClipEncoder):
    """DINOv2 image maps (optional) and CLIP text tokens: the CLIP encoder with another image tower."""
