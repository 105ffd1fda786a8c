"""The semantic pre-training probe: crops centred on the named object, and a short run that writes a
``clip`` RN-tiny weights directory the encoder loads."""

from __future__ import annotations

import json
from pathlib import Path
from types import ModuleType

import pytest
import torch

from spatialactor_core.build import BuildContext
from spatialactor_core.config.base import ModelConfig, WeightsRef
from spatialactor_core.data.dataset import KeyframeDataset
from spatialactor_core.geometry import project_points

from .synthetic import write_dataset

@pytest.fixture
def bench(load_benchmark) -> ModuleType:
    return load_benchmark("semantic_pretrain")


def test_crops_are_centred_on_the_second_keyframes_target(bench: ModuleType, tmp_path: Path) -> None:
    root = write_dataset(tmp_path / "demos", episodes=3, keyframes=2, views=3, size=32)
    crops, texts = bench.crops_from_demos(root, crop=8)
    ds = KeyframeDataset(root)
    expected, centres = [], []
    for i in range(0, len(ds), 2):  # two keyframes per episode
        first, second = ds[i], ds[i + 1]
        uv, _, front = project_points(second["target_xyz"].expand(3, 1, 3), first["intrinsics"], first["cam_to_world"])
        for v in range(3):
            u, w = (int(c) for c in uv[v, 0].floor())
            if bool(front[v, 0]) and 0 <= u < 32 and 0 <= w < 32:
                expected.append(first["instruction"])
                centres.append(first["rgb"][v, :, w, u])
    assert expected, "the synthetic targets should project into some view"
    assert texts == expected and crops.shape == (len(expected), 3, 8, 8)
    torch.testing.assert_close(crops[:, :, 4, 4], torch.stack(centres), rtol=0, atol=0)


def test_a_short_run_writes_weights_the_clip_encoder_loads(bench: ModuleType, tmp_path: Path) -> None:
    from safetensors.torch import load_file

    from spatialactor_clip import plugin
    from spatialactor_clip.config import ClipConfig
    from spatialactor_clip.model import CLIP_MEAN, CLIP_STD

    root = write_dataset(tmp_path / "demos", episodes=3, keyframes=2, views=3, size=32)
    out = tmp_path / "sim-clip"
    assert bench.main(["--data", str(root), "--out", str(out), "--steps", "2", "--batch-size", "4", "--jitter", "0"]) == 0
    assert json.loads((out / "card.json").read_text())["steps"] == 2
    ctx = BuildContext(model=ModelConfig(width=96, heads=8, image_size=64, token_stride=8, text_max_length=16),
                       resolve_weights=lambda ref: ref.path)  # fmt: skip
    enc = plugin.build(ClipConfig(arch="RN-tiny", weights=WeightsRef(name="sim-clip", path=out)), ctx).eval()
    trained = bench.Towers().image.eval()
    trained.load_state_dict(load_file(out / "vision.safetensors"))
    rgb = torch.rand(1, 3, 64, 64)
    x = (rgb - torch.tensor(CLIP_MEAN).view(1, 3, 1, 1)) / torch.tensor(CLIP_STD).view(1, 3, 1, 1)
    with torch.no_grad():
        (want,) = trained.forward_intermediates(x, indices=[2], intermediates_only=True)
        torch.testing.assert_close(enc(rgb)["stride8"], want)
