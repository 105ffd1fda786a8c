"""CLIP towers as a spatialactor semantic encoder: transformers CLIP (ViT, text) and timm CLIP ResNets.

Every model is built from its config with random init, or loaded from a local directory with
``local_files_only=True``; nothing is downloaded.
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import torch
from einops import rearrange
from jaxtyping import Bool, Float
from spatialactor_core.errors import ConfigError, WeightsError
from spatialactor_core.pretrained import from_pretrained_strict
from spatialactor_core.interfaces.semantic import SemanticEncoder
from spatialactor_core.interfaces.specs import FeatureSpec
from torch import Tensor, nn
from transformers import CLIPModel, CLIPTextConfig, CLIPTextModel, CLIPVisionConfig, CLIPVisionModel

from .config import CLIP_CONTEXT_LENGTH, ClipArch
from .tokenizer import VOCAB_SIZE, clip_tokenizer

__all__ = [
    "CLIP_MEAN",
    "CLIP_STD",
    "ClipEncoder",
    "ClipResNetTower",
    "ClipTextTower",
    "ClipViTTower",
    "freeze_",
    "make_clip_encoder",
    "make_text_tower",
    "text_config",
    "timm_image_model",
    "vision_config",
]

CLIP_MEAN = (0.48145466, 0.4578275, 0.40821073)
CLIP_STD = (0.26862954, 0.26130258, 0.27577711)

_TIMM_NAMES: dict[str, str] = {"RN50": "resnet50_clip", "RN101": "resnet101_clip", "RN-tiny": "resnet50_clip"}
# RN-tiny: timm's CLIP ResNet-50 (its stem, anti-aliased average-pool downsampling and bottlenecks)
# with one bottleneck per stage and an eighth of the widths: the reference's kind of image tower at
# the tiny preset's size, with colour maps at strides 4 and 8 where the tiny ViT has one 16-px patch.
_TINY_RESNET = {"widths": (32, 64, 128, 256), "stem_chs": (8, 8, 16)}
_VISION_FILES = ("vision.safetensors", "vision.pth", "vision.pt", "vision.bin")
_TEXT_SUBDIR = "text"
# The fields that fix parameter shapes; a checkpoint must agree with the arch on all of them.
_VISION_KEYS = ("hidden_size", "intermediate_size", "num_hidden_layers", "num_attention_heads", "patch_size")
_TEXT_KEYS = ("vocab_size", "hidden_size", "intermediate_size", "num_hidden_layers", "num_attention_heads")


def vision_config(arch: ClipArch) -> CLIPVisionConfig:
    """The transformers config of a ViT arch's image tower (OpenAI CLIP ViT-B/16, or tiny)."""
    if arch == "ViT-B/16":
        return CLIPVisionConfig(
            hidden_size=768, intermediate_size=3072, num_hidden_layers=12, num_attention_heads=12,
            image_size=224, patch_size=16, projection_dim=512, hidden_act="quick_gelu",
        )  # fmt: skip
    if arch == "tiny":
        return CLIPVisionConfig(
            hidden_size=32, intermediate_size=64, num_hidden_layers=2, num_attention_heads=2,
            image_size=64, patch_size=16, projection_dim=32, hidden_act="quick_gelu",
        )  # fmt: skip
    raise ValueError(f"arch {arch!r} has no transformers image tower (ResNet archs use timm)")


def text_config(arch: ClipArch) -> CLIPTextConfig:
    """The transformers config of an arch's text tower (the same transformer for ViT-B/16, RN50, RN101)."""
    common = dict(
        vocab_size=VOCAB_SIZE, max_position_embeddings=CLIP_CONTEXT_LENGTH, hidden_act="quick_gelu",
        bos_token_id=49406, eos_token_id=49407, pad_token_id=49407,
    )  # fmt: skip
    if arch in ("tiny", "RN-tiny"):
        return CLIPTextConfig(hidden_size=32, intermediate_size=64, num_hidden_layers=2, num_attention_heads=2,
                              projection_dim=32, **common)  # fmt: skip
    return CLIPTextConfig(hidden_size=512, intermediate_size=2048, num_hidden_layers=12, num_attention_heads=8,
                          projection_dim=1024 if arch == "RN50" else 512, **common)  # fmt: skip


def freeze_(module: nn.Module) -> nn.Module:
    """Turn off gradients of every parameter and switch to eval mode, in place."""
    module.requires_grad_(False)
    return module.eval()


def _checkpoint_type(path: Path, owner: str) -> str:
    config_file = path / "config.json"
    if not config_file.is_file():
        raise WeightsError(f"{owner}: {path} is not a transformers checkpoint directory (no config.json)")
    try:
        return str(json.loads(config_file.read_text()).get("model_type"))
    except (OSError, ValueError) as exc:
        raise WeightsError(f"{owner}: cannot read {config_file}: {exc}") from None


def _check_dims(config: Any, reference: Any, keys: Sequence[str], *, path: Path, owner: str, expected: str) -> None:
    got = {k: getattr(config, k, None) for k in keys}
    diff = {k: (got[k], getattr(reference, k)) for k in keys if got[k] != getattr(reference, k)}
    if diff:
        shown = ", ".join(f"{k}={got} (expected {want})" for k, (got, want) in diff.items())
        raise WeightsError(f"{owner}: {path} holds another architecture than {expected}: {shown}")


def _load_clip_hf(path: Path, arch: ClipArch, *, vision: bool, owner: str) -> tuple[Any, Any]:
    """(vision tower or None, text tower) from a CLIPModel / CLIPVisionModel / CLIPTextModel directory."""
    expected = f"CLIP {arch}"
    kind = _checkpoint_type(path, owner)
    if kind == "clip":
        full = from_pretrained_strict(CLIPModel, path, owner=owner, expected=expected)
        vis, txt = (full.vision_model if vision else None), full.text_model
    elif kind == "clip_text_model" and not vision:
        vis, txt = None, from_pretrained_strict(CLIPTextModel, path, owner=owner, expected=expected)
    else:
        want = "'clip'" if vision else "'clip' or 'clip_text_model'"
        raise WeightsError(f"{owner}: {path} holds a {kind!r} checkpoint, expected {want} ({expected})")
    _check_dims(txt.config, text_config(arch), _TEXT_KEYS, path=path, owner=owner, expected=expected)
    if vis is not None:
        _check_dims(vis.config, vision_config(arch), _VISION_KEYS, path=path, owner=owner, expected=expected)
    return vis, txt


class ClipTextTower(nn.Module):
    """CLIP's text transformer with the offline tokenizer: instructions -> tokens and mask.

    Tokens are the last hidden state (after the final layer norm, before CLIP's projection), padded
    or truncated to ``max_length``, as RVT-2 feeds them to its transformer.
    """

    def __init__(self, model: CLIPTextModel, *, max_length: int, freeze: bool) -> None:
        super().__init__()
        if max_length > model.config.max_position_embeddings:
            raise ConfigError(
                f"text max_length={max_length} exceeds the CLIP text tower's "
                f"{model.config.max_position_embeddings} positions"
            )
        self.model, self.max_length, self.frozen = model, max_length, freeze
        self.tokenizer = clip_tokenizer()
        if freeze:
            freeze_(self.model)

    @property
    def dim(self) -> int:
        """Width D of the tokens."""
        return int(self.model.config.hidden_size)

    def train(self, mode: bool = True) -> ClipTextTower:
        """Set the mode; a frozen tower stays in eval mode."""
        return super().train(mode and not self.frozen)

    def forward(
        self, instruction: list[str], device: torch.device
    ) -> tuple[Float[Tensor, "B L D"], Bool[Tensor, "B L"]]:
        """Tokens ``(B, max_length, D)`` and their mask (True = a real token, start and end included)."""
        enc = self.tokenizer(
            list(instruction), padding="max_length", truncation=True, max_length=self.max_length, return_tensors="pt"
        )
        ids, attn = enc["input_ids"].to(device), enc["attention_mask"].to(device)  # (B, L)
        with torch.set_grad_enabled(torch.is_grad_enabled() and not self.frozen):
            tokens = self.model(input_ids=ids, attention_mask=attn).last_hidden_state  # (B, L, D)
        return tokens, attn.bool()


class _ImageTower(nn.Module):
    """Common part of the image towers: CLIP normalisation and freezing."""

    def __init__(self, freeze: bool) -> None:
        super().__init__()
        self.frozen = freeze
        self.register_buffer("mean", torch.tensor(CLIP_MEAN).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("std", torch.tensor(CLIP_STD).view(1, 3, 1, 1), persistent=False)
        self.specs: dict[str, FeatureSpec] = {}

    def _finish(self) -> None:
        if self.frozen:
            freeze_(self)

    def train(self, mode: bool = True) -> _ImageTower:
        """Set the mode; a frozen tower stays in eval mode."""
        return super().train(mode and not self.frozen)

    def normalize(self, rgb: Float[Tensor, "N 3 H W"]) -> Float[Tensor, "N 3 H W"]:
        """Images in ``[0, 1]`` -> CLIP's input normalisation."""
        return (rgb - self.mean) / self.std

    def features(self, x: Tensor) -> dict[str, Tensor]:
        raise NotImplementedError

    def forward(self, rgb: Float[Tensor, "N 3 H W"]) -> dict[str, Float[Tensor, "N C h w"]]:
        with torch.set_grad_enabled(torch.is_grad_enabled() and not self.frozen):
            return self.features(self.normalize(rgb))


class ClipViTTower(_ImageTower):
    """transformers ``CLIPVisionModel``; tapped blocks reshaped to maps of stride = patch size.

    Position embeddings are interpolated to the input size (e.g. 8x8 patches at 128x128).
    Maps are the raw residual stream after each tapped block (no extra norm), CLS token dropped.
    The blocks after the deepest tap and the pooled-output norm are removed from ``model``.
    """

    def __init__(self, model: CLIPVisionModel, layer_ids: Sequence[int], *, freeze: bool) -> None:
        super().__init__(freeze)
        # Blocks after the deepest tap and the pooled-output norm never reach an output: drop them, so
        # that every trainable parameter gets a gradient (and the unused blocks cost nothing).
        model.encoder.layers = model.encoder.layers[: max(layer_ids) + 1]
        model.post_layernorm = nn.Identity()
        self.model, self.layer_ids = model, tuple(layer_ids)
        self.patch = int(model.config.patch_size)
        width = int(model.config.hidden_size)
        self.specs = {f"layer{i}": FeatureSpec(width, self.patch) for i in self.layer_ids}
        self._finish()

    def features(self, x: Tensor) -> dict[str, Tensor]:
        h, w = x.shape[-2] // self.patch, x.shape[-1] // self.patch
        out = self.model(pixel_values=x, output_hidden_states=True, interpolate_pos_encoding=True)
        hidden = out.hidden_states  # [embeddings, block 0, block 1, ...], each (N, 1 + h*w, C)
        return {
            f"layer{i}": rearrange(hidden[i + 1][:, 1:], "n (h w) c -> n c h w", h=h, w=w)  # (N, C, h, w)
            for i in self.layer_ids
        }


class ClipResNetTower(_ImageTower):
    """timm ``resnet50_clip`` / ``resnet101_clip``; the tapped feature levels as maps named ``stride{s}``.

    Levels index timm's ``feature_info`` (0: stem, stride 2 ... 4: last stage, stride 32). The layers
    after the deepest tap and the attention-pool head are pruned from ``model``.
    """

    def __init__(self, model: nn.Module, layer_ids: Sequence[int], *, freeze: bool) -> None:
        super().__init__(freeze)
        self.layer_ids = tuple(layer_ids)
        info = [model.feature_info[i] for i in self.layer_ids]
        model.prune_intermediate_layers(indices=list(self.layer_ids), prune_head=True)
        self.model = model
        self.specs = {f"stride{d['reduction']}": FeatureSpec(int(d["num_chs"]), int(d["reduction"])) for d in info}
        self._finish()

    def features(self, x: Tensor) -> dict[str, Tensor]:
        maps = self.model.forward_intermediates(x, indices=list(self.layer_ids), intermediates_only=True)
        return dict(zip(self.specs, maps, strict=True))  # each (N, C, H/s, W/s)


class ClipEncoder(SemanticEncoder):
    """CLIP as the semantic slot: an optional image tower (``forward(rgb) -> maps`` and ``specs``; CLIP's, or
    another backbone's such as DINOv2's) and the text tower."""

    def __init__(self, image: nn.Module | None, text: ClipTextTower) -> None:
        super().__init__()
        self.image, self.text = image, text

    @property
    def feature_specs(self) -> Mapping[str, FeatureSpec]:
        """Image features by name (``layer{i}`` for ViTs, ``stride{s}`` for ResNets); empty if text-only."""
        return dict(self.image.specs) if self.image is not None else {}

    @property
    def text_dim(self) -> int:
        """Width of the text tokens."""
        return self.text.dim

    def forward(self, rgb: Float[Tensor, "N 3 H W"]) -> dict[str, Float[Tensor, "N C h w"]]:
        """Multi-level features of images in ``[0, 1]``; ``{}`` for a text-only encoder."""
        return self.image(rgb) if self.image is not None else {}

    def encode_text(
        self, instruction: list[str], device: torch.device
    ) -> tuple[Float[Tensor, "B L D"], Bool[Tensor, "B L"]]:
        """Text tokens ``(B, L, D)`` and their validity mask."""
        return self.text(instruction, device)


def timm_image_model(arch: ClipArch, file: Path | None = None, *, owner: str = "clip") -> nn.Module:
    """timm's CLIP ResNet (whole model), random init or strictly loaded from a state-dict file.

    The file may hold timm's own keys or OpenAI CLIP's (``visual.*``, converted by timm's filter).

    Raises:
        WeightsError: the file does not load strictly into the arch.
    """
    import timm
    from timm.models import load_checkpoint
    from timm.models.byobnet import checkpoint_filter_fn

    name = _TIMM_NAMES[arch]
    if arch == "RN-tiny":
        from dataclasses import replace

        from timm.models.byobnet import ByoBlockCfg, ByobNet, model_cfgs

        blocks = tuple(ByoBlockCfg(type="bottle", d=1, c=c, s=1 if i == 0 else 2, br=0.25)
                       for i, c in enumerate(_TINY_RESNET["widths"]))  # fmt: skip
        cfg = replace(model_cfgs[name], blocks=blocks, stem_chs=_TINY_RESNET["stem_chs"], head_type="classifier")
        model = ByobNet(cfg, num_classes=0)
        name = f"{name} shrunk to RN-tiny"
    else:
        model = timm.create_model(name, pretrained=False)
    if file is not None:
        try:
            load_checkpoint(model, str(file), strict=True, filter_fn=checkpoint_filter_fn)
        except Exception as exc:  # noqa: BLE001 - timm / torch raise RuntimeError, KeyError, OSError
            raise WeightsError(
                f"{owner}: cannot load {file} as timm {name} (CLIP {arch}): {type(exc).__name__}: {str(exc)[:300]}"
            ) from None
    return model.eval()


def make_text_tower(arch: ClipArch, path: Path | None, *, max_length: int, freeze: bool, owner: str) -> ClipTextTower:
    """The text tower of ``arch``: random init, or from a CLIP / CLIP-text checkpoint directory ``path``."""
    if path is None:
        model = CLIPTextModel(text_config(arch)).eval()
    else:
        _, model = _load_clip_hf(_existing_dir(path, owner), arch, vision=False, owner=owner)
    return ClipTextTower(model, max_length=max_length, freeze=freeze)


def _existing_dir(path: Path, owner: str) -> Path:
    path = Path(path)
    if not path.is_dir():
        raise WeightsError(f"{owner}: weights directory {path} does not exist")
    return path


def make_clip_encoder(
    arch: ClipArch,
    *,
    layer_ids: Sequence[int],
    image_features: bool,
    weights: Path | None,
    max_length: int,
    freeze_text: bool,
    freeze_vision: bool,
    owner: str = "clip",
) -> ClipEncoder:
    """Build the encoder from its arch, random init or from the local directory ``weights``.

    Raises:
        WeightsError: ``weights`` is missing, incomplete or of another architecture.
        ConfigError: ``max_length`` exceeds CLIP's context length.
    """
    image: _ImageTower | None = None
    if arch in _TIMM_NAMES:
        text_dir = None
        vision_file = None
        if weights is not None:
            root = _existing_dir(weights, owner)
            text_dir = root / _TEXT_SUBDIR
            if not text_dir.is_dir():
                raise WeightsError(f"{owner}: {root} has no {_TEXT_SUBDIR}/ (the CLIP text checkpoint of {arch})")
            if image_features:
                found = [root / f for f in _VISION_FILES if (root / f).is_file()]
                if not found:
                    raise WeightsError(f"{owner}: {root} has none of {list(_VISION_FILES)} (the {arch} image tower)")
                vision_file = found[0]
        if image_features:
            image = ClipResNetTower(timm_image_model(arch, vision_file, owner=owner), layer_ids, freeze=freeze_vision)
        text = make_text_tower(arch, text_dir, max_length=max_length, freeze=freeze_text, owner=owner)
        return ClipEncoder(image, text)

    if weights is None:
        vis = CLIPVisionModel(vision_config(arch)).eval() if image_features else None
        txt = CLIPTextModel(text_config(arch)).eval()
    else:
        vis, txt = _load_clip_hf(_existing_dir(weights, owner), arch, vision=image_features, owner=owner)
    if vis is not None:
        image = ClipViTTower(vis, layer_ids, freeze=freeze_vision)
    return ClipEncoder(image, ClipTextTower(txt, max_length=max_length, freeze=freeze_text))
