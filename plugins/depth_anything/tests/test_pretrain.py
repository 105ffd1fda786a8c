"""Depth pretraining: losses, a few training steps, save / reload as an expert, resume, the command."""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import pytest
import torch
from spatialactor_core.build import BuildContext
from spatialactor_core.config.base import ModelConfig, WeightsRef
from spatialactor_core.errors import ConfigError, WeightsError
from spatialactor_core.testing import tiny_batch

from spatialactor_depth_anything import plugin
from spatialactor_depth_anything.config import DepthAnythingV2Config, TrainConfig
from spatialactor_depth_anything.losses import depth_errors, gradient_matching_loss, si_log_loss
from spatialactor_depth_anything.pretrain import predict_depth, train_expert

# 28 px inputs: a 2x2 token grid of the tiny DINOv2; a few steps take well under a second each.
CFG = dict(variant="tiny", batch_size=4, lr=1e-2, warmup=1, input_size=28, min_crop=0.9, max_depth=10)


@pytest.fixture(autouse=True)
def one_thread():
    """Tiny models run fastest on one thread, and the suite shares a 2-core machine."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


@pytest.fixture(scope="module")
def rgbd() -> tuple[torch.Tensor, torch.Tensor]:
    """Synthetic RGB-D: the core's ray-cast toy scenes, as uint8 ``(N, H, W, 3)`` and metres ``(N, H, W)``."""
    obs, _ = tiny_batch(B=4, V=2, H=32, seed=3)
    rgb = (obs.rgb.flatten(0, 1).permute(0, 2, 3, 1) * 255).round().to(torch.uint8)  # (8, 32, 32, 3)
    return rgb, obs.depth.flatten(0, 1)[:, 0]  # (8, 32, 32)


def _residual_case() -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    g = torch.Generator().manual_seed(0)
    gt = 0.3 + 2.0 * torch.rand(3, 16, 16, generator=g)
    pred = gt * torch.exp(0.2 * torch.randn(3, 16, 16, generator=g))
    valid = torch.rand(3, 16, 16, generator=g) > 0.2
    gt = torch.where(valid, gt, torch.zeros_like(gt))  # invalid pixels carry 0 depth, as the sim gives
    return pred, gt, valid


def test_si_log_loss_is_scale_invariant_at_full_variance_focus() -> None:
    pred, gt, valid = _residual_case()
    base = si_log_loss(pred, gt, valid, variance_focus=1.0)
    for c in (0.1, 3.0, 17.0):
        torch.testing.assert_close(si_log_loss(pred * c, gt, valid, variance_focus=1.0), base, atol=2e-6, rtol=1e-5)
    # lambda < 1 keeps a scale term: a wrong global scale costs more than the right one.
    assert si_log_loss(pred * 3.0, gt, valid, 0.85) > si_log_loss(pred, gt, valid, 0.85)
    # exact prediction -> ~0; NaN-free although invalid pixels hold gt = 0
    assert float(si_log_loss(gt.clamp_min(0.1), gt, valid, 1.0)) < 1e-2
    assert torch.isfinite(si_log_loss(pred, gt, valid))
    with pytest.raises(ValueError, match="variance_focus"):
        si_log_loss(pred, gt, valid, 1.5)


def test_gradient_matching_loss_is_scale_invariant_and_sees_edges() -> None:
    pred, gt, valid = _residual_case()
    base = gradient_matching_loss(pred, gt, valid)
    torch.testing.assert_close(gradient_matching_loss(pred * 5.0, gt, valid), base, atol=1e-5, rtol=1e-5)
    assert float(gradient_matching_loss(gt.clamp_min(0.1) * 2.0, gt, valid)) < 1e-5  # scaled truth: no edge error
    assert float(base) > 0.0


def test_depth_errors_raw_and_median_scaled() -> None:
    gt = torch.full((2, 4, 4), 2.0)
    valid = torch.ones(2, 4, 4, dtype=torch.bool)
    err = depth_errors(gt * 1.5, gt, valid)
    torch.testing.assert_close(err["abs_rel"], torch.tensor([0.5, 0.5]))
    torch.testing.assert_close(err["delta1"], torch.tensor([0.0, 0.0]))
    med = depth_errors(gt * 1.5, gt, valid, median_scale=True)
    torch.testing.assert_close(med["abs_rel"], torch.tensor([0.0, 0.0]))
    torch.testing.assert_close(med["delta1"], torch.tensor([1.0, 1.0]))
    assert math.isnan(float(depth_errors(gt, gt, torch.zeros_like(valid))["abs_rel"][0]))


def _eval_loss(model, rgb, depth, cfg: TrainConfig) -> float:
    from spatialactor_depth_anything.pretrain import _batch

    from spatialactor_depth_anything.losses import depth_loss

    model.eval()
    with torch.no_grad():
        losses = []
        for step in range(3):  # fixed batches, independent of training
            x, gt, valid = _batch(rgb, depth, torch.arange(len(rgb)), 10_000 + step, cfg)
            losses.append(depth_loss(model(pixel_values=x).predicted_depth, gt, valid)[0].item())
    return sum(losses) / len(losses)


def test_training_a_few_steps_lowers_the_loss(rgbd, tmp_path) -> None:
    from spatialactor_depth_anything.pretrain import build_depth_model

    rgb, depth = rgbd
    cfg = TrainConfig(steps=20, **CFG)
    torch.manual_seed(cfg.seed)
    before = _eval_loss(build_depth_model("tiny", cfg.max_depth), rgb, depth, cfg)
    result = train_expert(rgb, depth, tmp_path / "run", cfg, progress=False)
    after = _eval_loss(result["model"], rgb, depth, cfg)
    assert result["done"] and result["step"] == 20 and len(result["history"]) == 20
    assert after < 0.9 * before, (before, after)


def test_saved_expert_reloads_identically_and_builds_as_depth_anything_v2(rgbd, tmp_path) -> None:
    from spatialactor_depth_anything import load_expert_checkpoint

    rgb, depth = rgbd
    result = train_expert(rgb, depth, tmp_path / "run", TrainConfig(steps=2, **CFG), progress=False)
    out = tmp_path / "run"
    assert (out / "config.json").is_file() and (out / "model.safetensors").is_file()
    loaded = load_expert_checkpoint(out, model_type="depth_anything")
    torch.testing.assert_close(predict_depth(loaded, rgb, 28), predict_depth(result["model"], rgb, 28), atol=0, rtol=0)

    ctx = BuildContext(model=ModelConfig(width=96, heads=8, image_size=32), resolve_weights=lambda ref: ref.path)
    ref = WeightsRef(name="pretrained-expert", path=out)
    expert = plugin.build_depth_anything_v2(DepthAnythingV2Config(variant="tiny", layer_ids=(1, 3), weights=ref), ctx)
    x = rgb[:2].permute(0, 3, 1, 2).float() / 255  # (2, 3, 32, 32)
    feats = expert(x)
    assert set(feats) == {"layer1", "layer3"} and expert.frozen
    with pytest.raises(WeightsError, match=r"another backbone.*hidden_size=32 \(expected 384\).*variant 'tiny'"):
        plugin.build_depth_anything_v2(DepthAnythingV2Config(variant="vits", weights=ref), ctx)


def test_zoedepth_pretrains_and_reloads_as_a_zoedepth_expert(rgbd, tmp_path) -> None:
    """``kind: zoedepth`` trains ZoeDepthForDepthEstimation (metric bins up to max_depth, BEiT's
    normalisation) with the same losses; the saved directory builds as a ``zoedepth`` expert."""
    from spatialactor_depth_anything import load_expert_checkpoint
    from spatialactor_depth_anything.config import ZoeDepthConfig
    from spatialactor_depth_anything.pretrain import build_depth_model

    rgb, depth = rgbd
    cfg = TrainConfig(kind="zoedepth", steps=20, **{**CFG, "input_size": 32, "max_depth": 4})
    assert TrainConfig(kind="zoedepth").input_size == 128 and TrainConfig().input_size == 126
    torch.manual_seed(cfg.seed)
    fresh = build_depth_model("tiny", cfg.max_depth, "zoedepth")
    assert [b["max_depth"] for b in fresh.config.bin_configurations] == [4.0]
    before = _eval_loss(fresh, rgb, depth, cfg)
    result = train_expert(rgb, depth, tmp_path / "zoe", cfg, progress=False)
    after = _eval_loss(result["model"], rgb, depth, cfg)
    assert after < 0.9 * before, (before, after)

    loaded = load_expert_checkpoint(tmp_path / "zoe", model_type="zoedepth")
    for (name, a), b in zip(result["model"].state_dict().items(), loaded.state_dict().values()):
        torch.testing.assert_close(a, b, atol=0, rtol=0, msg=name)
    # equal weights; the outputs of the two model objects agree to float rounding (1e-7 seen)
    torch.testing.assert_close(predict_depth(loaded, rgb, 32), predict_depth(result["model"], rgb, 32), atol=1e-6, rtol=1e-6)
    ctx = BuildContext(model=ModelConfig(width=96, heads=8, image_size=32), resolve_weights=lambda ref: ref.path)
    ref = WeightsRef(name="pretrained-zoe", path=tmp_path / "zoe")
    expert = plugin.build_zoedepth(ZoeDepthConfig(variant="tiny", layer_ids=(0, 4), weights=ref), ctx)
    assert set(expert(rgb[:2].permute(0, 3, 1, 2).float() / 255)) == {"layer0", "layer4"} and expert.frozen
    with pytest.raises(WeightsError, match="holds a 'zoedepth' checkpoint, expected depth_anything"):
        plugin.build_depth_anything_v2(DepthAnythingV2Config(variant="tiny", weights=ref), ctx)


def test_pretraining_config_refuses_a_variant_of_another_kind() -> None:
    from pydantic import ValidationError

    with pytest.raises(ValidationError, match="variant='nk' is not a depth_anything_v2 variant; known: tiny, vits"):
        TrainConfig(variant="nk")
    with pytest.raises(ValidationError, match="variant='vits' is not a zoedepth variant; known: tiny, nk"):
        TrainConfig(kind="zoedepth", variant="vits")
    with pytest.raises(ValidationError, match="input_size=126 is not a multiple of the patch size 16"):
        TrainConfig(kind="zoedepth", input_size=126)


def test_a_save_killed_half_way_leaves_no_half_written_model(tmp_path) -> None:
    """The final model is moved into the run directory file by file, config.json last: a save that
    dies after writing part of the model leaves the directory as it was, and no temporary files."""
    from spatialactor_depth_anything.pretrain import _save_model, build_depth_model

    model = build_depth_model("tiny", 10)
    real = type(model).save_pretrained

    def dies_after_the_config(self, path, **kw):
        real(self, path, **kw)
        (Path(path) / "model.safetensors").unlink()
        raise OSError("disk full")

    out = tmp_path / "run"
    out.mkdir()
    model.save_pretrained = dies_after_the_config.__get__(model)
    with pytest.raises(OSError, match="disk full"):
        _save_model(model, out)
    assert list(out.iterdir()) == []
    del model.save_pretrained
    _save_model(model, out)
    assert sorted(p.name for p in out.iterdir()) == ["config.json", "model.safetensors"]


def test_a_checkpoint_of_another_architecture_is_refused(tmp_path) -> None:
    from transformers import ZoeDepthForDepthEstimation

    from spatialactor_depth_anything.model import zoedepth_config

    ZoeDepthForDepthEstimation(zoedepth_config("tiny")).save_pretrained(tmp_path / "zoe")
    ctx = BuildContext(model=ModelConfig(width=96, heads=8, image_size=32), resolve_weights=lambda ref: ref.path)
    cfg = DepthAnythingV2Config(variant="tiny", weights=WeightsRef(name="zoe", path=tmp_path / "zoe"))
    with pytest.raises(WeightsError, match=r"holds a 'zoedepth' checkpoint, expected depth_anything"):
        plugin.build_depth_anything_v2(cfg, ctx)


def test_resume_after_interruption_continues_without_redoing_steps(rgbd, tmp_path) -> None:
    rgb, depth = rgbd
    cfg = TrainConfig(steps=6, **CFG)
    straight = train_expert(rgb, depth, tmp_path / "a", cfg, progress=False)
    first = train_expert(rgb, depth, tmp_path / "b", cfg, stop_after=3, progress=False)
    assert first["step"] == 3 and not first["done"] and not (tmp_path / "b" / "config.json").exists()
    with pytest.raises(ConfigError, match="pass --resume"):
        train_expert(rgb, depth, tmp_path / "b", cfg, progress=False)
    with pytest.raises(ConfigError, match=r"another config: lr=0\.01 \(saved\) vs 0\.001"):
        train_expert(rgb, depth, tmp_path / "b", TrainConfig(steps=6, **{**CFG, "lr": 1e-3}), resume=True)
    second = train_expert(rgb, depth, tmp_path / "b", cfg, resume=True, progress=False)
    assert second["done"] and [h["step"] for h in second["history"]] == [1, 2, 3, 4, 5, 6]
    assert [h["loss"] for h in second["history"]] == [h["loss"] for h in straight["history"]]
    for (name, a), b in zip(straight["model"].state_dict().items(), second["model"].state_dict().values()):
        torch.testing.assert_close(a, b, atol=0, rtol=0, msg=name)


def test_command_is_contributed_and_refuses_bad_input(tmp_path, capsys) -> None:
    from spatialactor_core.cli import main

    parser = argparse.ArgumentParser()
    plugin.spatialactor_add_commands(subparsers=parser.add_subparsers())
    args = parser.parse_args(["pretrain-expert", "--suite", "core", "--out", str(tmp_path), "--steps", "7"])
    assert args.steps == 7 and args.variant == "tiny" and args.kind == "depth_anything_v2" and callable(args.func)
    assert main(["pretrain-expert", "--suite", "smoke", "--out", str(tmp_path), "--kind", "zoedepth", "--variant", "vits"]) == 2
    assert "variant='vits' is not a zoedepth variant" in capsys.readouterr().err
    assert main(["pretrain-expert", "--suite", "nope", "--out", str(tmp_path)]) == 2
    assert "unknown suite 'nope'" in capsys.readouterr().err
    assert main(["pretrain-expert", "--suite", "smoke", "--out", str(tmp_path), "--views", "front,top"]) == 2
    assert "unknown cameras ['top']" in capsys.readouterr().err
    (tmp_path / "expert_card.json").write_text("{}")
    assert main(["pretrain-expert", "--suite", "smoke", "--out", str(tmp_path)]) == 2
    assert "pass --resume" in capsys.readouterr().err


def test_training_seeds_stay_below_the_evaluation_seeds() -> None:
    from spatialactor_core.seeds import EVAL_SEED_BASE, episode_seed

    from spatialactor_depth_anything.scenes import heldout_seeds, training_seeds

    seeds = training_seeds(num_variations=3, scenes=1000)
    assert len({s for s, _ in seeds}) == 1000 and max(s for s, _ in seeds) < EVAL_SEED_BASE
    assert [v for _, v in seeds[:4]] == [0, 1, 2, 0]
    assert heldout_seeds(3, 2) == [(episode_seed(0, 0), 0), (episode_seed(0, 1), 1)]


@pytest.mark.sim
def test_render_two_scenes_through_the_sim(tmp_path) -> None:
    pytest.importorskip("mani_skill")
    from spatialactor_depth_anything.config import SceneConfig
    from spatialactor_depth_anything.scenes import load_cache, render_cache

    cfg = SceneConfig(suite="SA-PickColorCube-v1", scenes=2, arm_poses=2, views=("front", "wrist"), size=64)
    render_cache(tmp_path, cfg, progress=False)
    data = load_cache(tmp_path)
    assert data["rgb"].shape == (8, 64, 64, 3) and data["depth_mm"].shape == (8, 64, 64)
    assert (data["depth_mm"] > 0).mean() > 0.9 and data["seed"].max() < 10_000_000
    assert list(data["arm"][:4]) == [0, 0, 1, 1] and list(data["view"][:2]) == [0, 1]
    # the random arm pose moves the wrist camera; the static front camera sees the arm move
    assert (data["rgb"][1] != data["rgb"][3]).any()
    render_cache(tmp_path, cfg, progress=False)  # cached: no re-render
    with pytest.raises(ValueError, match="another configuration"):
        render_cache(tmp_path, SceneConfig(suite="SA-PickColorCube-v1", scenes=3), progress=False)


def test_the_training_state_is_safetensors_and_a_pickled_or_corrupt_one_is_refused(rgbd, tmp_path) -> None:
    from safetensors import safe_open

    from spatialactor_depth_anything.pretrain import LEGACY_STATE_FILE, STATE_FILE

    rgb, depth = rgbd
    cfg = TrainConfig(steps=4, **CFG)
    train_expert(rgb, depth, tmp_path / "run", cfg, stop_after=1, progress=False)
    with safe_open(str(tmp_path / "run" / STATE_FILE), framework="pt") as f:
        assert '"step": 1' in f.metadata()["state"] and any(k.startswith("optimizer/") for k in f.keys())
    (tmp_path / "run" / STATE_FILE).write_bytes(b"\x08" + b"\0" * 7 + b"not json")
    with pytest.raises(WeightsError, match=rf"^{tmp_path / 'run' / STATE_FILE}: corrupt training state"):
        train_expert(rgb, depth, tmp_path / "run", cfg, resume=True, progress=False)
    legacy = tmp_path / "old" / LEGACY_STATE_FILE
    legacy.parent.mkdir(parents=True)
    legacy.write_bytes(b"\x80\x04 a pickle")
    with pytest.raises(ConfigError, match=rf"^{legacy}: a pickled training state of an older version, not loaded"):
        train_expert(rgb, depth, tmp_path / "old", cfg, resume=True, progress=False)


def test_scene_cache_files_honour_the_umask(tmp_path) -> None:
    import os
    import stat

    import numpy as np

    from spatialactor_depth_anything.scenes import _atomic_savez

    before = os.umask(0o022)
    try:
        _atomic_savez(tmp_path / "t.npz", {"a": np.arange(3)})
    finally:
        os.umask(before)
    assert stat.S_IMODE((tmp_path / "t.npz").stat().st_mode) == 0o644 and sorted(os.listdir(tmp_path)) == ["t.npz"]
    with np.load(tmp_path / "t.npz") as z:
        assert z["a"].tolist() == [0, 1, 2]
