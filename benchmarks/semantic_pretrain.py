"""Contrastive pre-training of the tiny CLIP towers on demo crops (a probe of what a pre-trained,
aligned semantic encoder gives the tiny preset).

    .venv/bin/python benchmarks/semantic_pretrain.py --data runs/qs-b/demos --out runs/sim-clip-rn-tiny

The paper's semantic encoder is CLIP, pre-trained on image-text pairs: its image features of a red
cube lie near its text features of "red". The tiny preset builds CLIP from its config with random
init, so the policy has to learn that binding itself, and on the quickstart it is what it learns
last (``benchmarks/results/quickstart_data.md``). This script pre-trains the ``RN-tiny`` image tower
and the tiny text tower with CLIP's symmetric contrastive loss on pairs taken from demonstrations:
the first observation of every demo, cropped in every view around the projection of the object the
instruction names (its grasp point, the second keyframe's target), paired with the instruction.
The crop's embedding is the image tower's stride-8 map at the crop centre, projected; the
instruction's is the text tower's end-of-text token, projected (CLIP's pooling). Crops of one batch
whose instructions are equal are positives of each other.

Writes ``OUT/vision.safetensors`` (the whole timm model) and ``OUT/text/`` (a ``CLIPTextModel``): a
``clip`` weights directory for ``arch: RN-tiny`` (``--set pipeline.semantic.arch=RN-tiny --set
"pipeline.semantic.weights={name: sim-clip, path: OUT}"``).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import time
from pathlib import Path

import torch
import torch.nn.functional as F
from torch import nn

CROP = 32  # pixels; the stride-8 map of a crop is 4 x 4 and its centre 2 x 2 is read


def crops_from_demos(root: Path, crop: int = CROP) -> tuple[torch.Tensor, list[str]]:
    """``(N, 3, crop, crop)`` crops in [0, 1] and their instructions: per demo and view, the first
    observation around the projection of the second keyframe's target (skipped when it falls
    outside the image)."""
    from spatialactor_core.data.dataset import KeyframeDataset
    from spatialactor_core.geometry import project_points

    ds = KeyframeDataset(root)
    images, texts = [], []
    half = crop // 2
    second = ds[0]
    for i in range(1, len(ds)):  # consecutive items: each keyframe is decoded once
        first, second = second, ds[i]
        if first["keyframe_index"] != 0 or second["episode_id"] != first["episode_id"]:
            continue
        rgb = first["rgb"]  # (V, 3, H, W)
        uv, _, front = project_points(second["target_xyz"].expand(rgb.shape[0], 1, 3), first["intrinsics"],
                                      first["cam_to_world"])  # fmt: skip
        padded = F.pad(rgb, (half, half, half, half))
        for v in range(rgb.shape[0]):
            u, w = (int(c) for c in uv[v, 0].floor())
            if not bool(front[v, 0]) or not (0 <= u < rgb.shape[-1] and 0 <= w < rgb.shape[-2]):
                continue
            images.append(padded[v, :, w : w + crop, u : u + crop])
            texts.append(first["instruction"])
    if not images:
        raise SystemExit(f"{root}: no crops (no demo with two keyframes whose target projects into a view)")
    return torch.stack(images), texts


class Towers(nn.Module):
    """The RN-tiny image tower and the tiny text tower with CLIP-style projections."""

    def __init__(self, dim: int = 32) -> None:
        super().__init__()
        from spatialactor_clip.model import CLIP_MEAN, CLIP_STD, text_config, timm_image_model
        from spatialactor_clip.tokenizer import clip_tokenizer
        from transformers import CLIPTextModel

        self.image = timm_image_model("RN-tiny")
        self.text = CLIPTextModel(text_config("RN-tiny"))
        self.tokenizer = clip_tokenizer()
        self.image_proj = nn.Linear(self.image.feature_info[2]["num_chs"], dim, bias=False)
        self.text_proj = nn.Linear(self.text.config.hidden_size, dim, bias=False)
        self.logit_scale = nn.Parameter(torch.tensor(2.659))  # log(1 / 0.07), CLIP's initial temperature
        self.register_buffer("mean", torch.tensor(CLIP_MEAN).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("std", torch.tensor(CLIP_STD).view(1, 3, 1, 1), persistent=False)

    def embed_images(self, rgb: torch.Tensor) -> torch.Tensor:
        (fmap,) = self.image.forward_intermediates((rgb - self.mean) / self.std, indices=[2], intermediates_only=True)
        c = fmap.shape[-1] // 2
        return F.normalize(self.image_proj(fmap[..., c - 1 : c + 1, c - 1 : c + 1].mean(dim=(-2, -1))), dim=-1)

    def embed_texts(self, texts: list[str]) -> torch.Tensor:
        enc = self.tokenizer(texts, padding=True, return_tensors="pt")
        return F.normalize(self.text_proj(self.text(**enc).pooler_output), dim=-1)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--data", type=Path, required=True, help="demo directory (spatialactor demos)")
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--steps", type=int, default=600)
    p.add_argument("--batch-size", type=int, default=64)
    p.add_argument("--lr", type=float, default=1e-3)
    p.add_argument("--jitter", type=int, default=4, help="random shift of the crops, pixels")
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args(argv)

    from safetensors.torch import save_file

    torch.manual_seed(args.seed)
    images, texts = crops_from_demos(args.data, CROP + 2 * args.jitter)
    names = sorted(set(texts))
    labels = torch.tensor([names.index(t) for t in texts])
    print(f"{len(texts)} crops, {len(names)} instructions", flush=True)
    model = Towers()
    opt = torch.optim.AdamW(model.parameters(), lr=args.lr, weight_decay=0.01)
    sched = torch.optim.lr_scheduler.OneCycleLR(opt, max_lr=args.lr, total_steps=args.steps, pct_start=0.1)
    t0, j = time.monotonic(), args.jitter
    for step in range(args.steps):
        idx = torch.randint(len(texts), (args.batch_size,))
        dx, dy = (int(d) for d in torch.randint(0, 2 * j + 1, (2,)))
        batch = images[idx, :, dy : dy + CROP, dx : dx + CROP]
        img = model.embed_images(batch)  # (B, dim)
        txt = model.embed_texts(names)  # (K, dim): every instruction of the data
        logits = model.logit_scale.exp().clamp(max=100) * img @ txt.T  # (B, K)
        # image -> text over the instructions, and text -> image over the crops of the batch
        loss_i = F.cross_entropy(logits, labels[idx])
        present = labels[idx].unique()
        same = (labels[idx][None, :] == present[:, None]).float()  # (K', B)
        loss_t = -(logits.T[present].log_softmax(-1) * same / same.sum(-1, keepdim=True)).sum(-1).mean()
        loss = (loss_i + loss_t) / 2
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        sched.step()
        if step % 50 == 0 or step == args.steps - 1:
            acc = float((logits.detach().argmax(-1) == labels[idx]).float().mean())
            print(f"step {step}: loss {loss.item():.3f}, crop -> instruction accuracy {acc:.2f} "
                  f"({time.monotonic() - t0:.0f} s)", flush=True)  # fmt: skip
    with torch.no_grad():
        logits = model.embed_images(images[:, :, j : j + CROP, j : j + CROP]) @ model.embed_texts(names).T
        acc = float((logits.argmax(-1) == labels).float().mean())
    # written beside OUT and moved into place whole: a killed run leaves no half weights directory
    tmp = args.out.with_name(f".{args.out.name}.tmp-{os.getpid()}")
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    save_file({k: v.contiguous() for k, v in model.image.state_dict().items()}, tmp / "vision.safetensors")
    model.text.save_pretrained(tmp / "text")
    (tmp / "card.json").write_text(json.dumps({
        "data": str(args.data), "crops": len(texts), "instructions": names, "steps": args.steps,
        "batch_size": args.batch_size, "lr": args.lr, "seed": args.seed, "train_accuracy": acc,
    }, indent=2))  # fmt: skip
    shutil.rmtree(args.out, ignore_errors=True)
    os.replace(tmp, args.out)
    print(f"wrote {args.out} (crop -> instruction accuracy on all crops {acc:.3f})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
