"""A small synthetic demonstration set in the on-disk format of `spatialactor demos`, and a
registry entry of tiny test kinds, so that training is tested without the simulator."""

from __future__ import annotations

import json
import textwrap
from pathlib import Path

import numpy as np
import torch
from einops import rearrange

from spatialactor_core import Catalog
from spatialactor_core.rotation import bins_to_euler, euler_to_quat
from spatialactor_core.sim.episode_store import write_keyframes_h5
from spatialactor_core.sim.keyframes import Keyframe
from spatialactor_core.sensors import RawFrame
from spatialactor_core.testing import TESTING_PLUGIN, tiny_batch

TASK = "SA-Synthetic-v1"


def write_dataset(root: Path, *, episodes: int = 3, keyframes: int = 2, views: int = 3, size: int = 32,
                  nan_target: bool = False, nan_proprio: bool = False) -> Path:  # fmt: skip
    """Episodes of ``keyframes`` ray-cast toy scenes each (see ``spatialactor_core.testing.tiny_batch``),
    seen by cameras named ``a``, ``b``, ``c``, ..."""
    names = [chr(ord("a") + v) for v in range(views)]
    for e in range(episodes):
        obs, target = tiny_batch(B=keyframes, V=views, H=size, seed=100 + e, proprio_dim=17)
        ep = root / "episodes" / TASK / f"v00_i{e:04d}_s{e:06d}"
        ep.mkdir(parents=True)
        frames = [
            RawFrame(
                rgb=(rearrange(obs.rgb[k], "v c h w -> v h w c") * 255).round().to(torch.uint8).numpy(),
                depth_mm=(obs.depth[k, :, 0] * 1000).round().to(torch.int16).numpy(),
                intrinsics=obs.intrinsics[k].numpy().astype(np.float32),
                cam_to_base=obs.cam_to_world[k].numpy().astype(np.float32),
                proprio=obs.proprio[k].numpy().astype(np.float32) * (np.nan if nan_proprio else 1.0),
            )
            for k in range(keyframes)
        ]
        quat = euler_to_quat(bins_to_euler(target.rot_bins, 72))
        xyz = target.xyz.clone()
        if nan_target:
            xyz[:] = float("nan")
        kfs = [
            Keyframe(index=k + 1, xyz=xyz[k].numpy(), quat=quat[k].numpy(), gripper_open=bool(target.gripper_open[k]),
                     ignore_collision=bool(target.ignore_collision[k]))  # fmt: skip
            for k in range(keyframes)
        ]
        write_keyframes_h5(ep / "keyframes.h5", kfs, frames, list(range(keyframes)), {"task": TASK, "views": names})
        meta = {"task": TASK, "variation": 0, "episode_id": f"{TASK}/{ep.name}", "instruction": obs.instruction[0],
                "num_keyframes": keyframes, "views": names}  # fmt: skip
        (ep / "meta.json").write_text(json.dumps(meta))
    return root


REGISTRY = """
schema: 1
configs:
  toy:
    paper: {table: none, row: test}
    pipeline:
      semantic: {kind: conv_semantic}
      geometry: {kind: depth_resnet, variant: tiny, out_indices: [1, 2]}
      depth_expert: {kind: frozen_conv_expert}
      fusion: {kind: sgm_gate, mid_channels: 8}
      posenc: {kind: rotary3d}
      head: {kind: heatmap_se3, grid_size: 12, up_hidden: 16, mlp_hidden: 32}
      model: {image_size: 32, views: [a, b, c], width: 48, heads: 2, view_layers: 1, scene_layers: 1,
              ffn_mult: 2, dropout: 0.1, token_stride: 4, neck_width: 32, text_max_length: 24}
    data: {suite: SA-Synthetic-v1}
    train: {steps: 6, batch_size: 4, lr_reference_batch: 4, lr: 1.0e-3, warmup_steps: 2, checkpoint_every: 3}
"""


def toy_catalog(tmp_path: Path, extra: str = "") -> Catalog:
    """The ``toy`` entry, plus ``extra`` entries (YAML at the indentation of ``configs``'s items)."""
    path = tmp_path / "registry.yaml"
    path.write_text(textwrap.dedent(REGISTRY) + textwrap.indent(textwrap.dedent(extra), "  "))
    return Catalog.discover(autoload=False, plugins=[("testing", TESTING_PLUGIN)], registry_path=path)
