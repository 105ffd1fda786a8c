"""Depth expert benchmark: the pretrained expert's depth error and the SGM's premise, per task.

On held-out renders of the suite (evaluation seeds ``episode_seed(s, e)``, the evaluation camera
rig without jitter, default light, reset arm pose; never seen in pretraining), this measures

1. the expert's depth error against the clean sim depth: abs-rel and delta < 1.25, **raw**
   (metric) and after per-image **median scaling**; with a reference that predicts every pixel
   as the image's true median depth (what a scale-only model would get after median scaling);
2. the premise of the SGM: under the paper's Light / Middle / Heavy protocols
   (``spatialactor_core.data.noise.apply_depth_noise``, applied per scene to all views together,
   exactly as ``sim/evaluate.py`` applies evaluation noise), the error of the noisy sensor depth
   against the same clean depth, and the share of pixels where the (raw) expert is closer to the
   truth than the noisy sensor.

Pixels count where the clean depth is valid and below the expert's ``max_depth``; a sensor pixel
that the noise made invalid (0) counts as abs-rel 1 and fails delta.

    python benchmarks/depth_expert.py --expert runs/expert-tiny --suite core --scenes 10 \
        --out benchmarks/results/depth_expert
"""

from __future__ import annotations

import argparse
import json
import platform
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import torch

LEVELS = ("light", "middle", "heavy")


def _cpu() -> str:
    try:
        out = subprocess.run(["lscpu"], capture_output=True, text=True, check=True).stdout
        for line in out.splitlines():
            if line.startswith("Model name"):
                return line.split(":", 1)[1].strip()
    except (OSError, subprocess.CalledProcessError):
        pass
    return platform.processor() or "unknown"


def _mean(x: torch.Tensor) -> float:
    return float(x.nanmean())


def heldout_parser(description: str, *, scenes: int, name: str) -> argparse.ArgumentParser:
    """The options of the held-out expert benchmarks: expert, suite, scenes, render cache, output."""
    ap = argparse.ArgumentParser(description=description)
    ap.add_argument("--expert", type=Path, required=True, help="a pretrain-expert output directory")
    ap.add_argument("--suite", default="core")
    ap.add_argument("--scenes", type=int, default=scenes, help="held-out scenes per task (evaluation seed 0)")
    ap.add_argument("--cache", type=Path, default=Path(f"runs/{name}_heldout"), help="held-out render cache")
    ap.add_argument("--out", type=Path, default=Path(f"benchmarks/results/{name}"), help="writes OUT.md/.json")
    return ap


def load_heldout(args: argparse.Namespace, size: int | None = None, views: tuple[str, ...] | None = None):
    """Render (or re-use) the held-out scenes at ``size`` px of ``views`` (default: the expert's
    training renders) and load the expert: ``(card, data, model, rgb, gt)``, ``rgb`` ``(N, H, W, 3)``
    uint8 and ``gt`` ``(N, H, W)`` metres (0 where invalid)."""
    from spatialactor_depth_anything import load_expert_checkpoint
    from spatialactor_depth_anything.scenes import SceneConfig, load_cache, render_cache

    card = json.loads((args.expert / "expert_card.json").read_text())
    size = int(card["data"]["size"]) if size is None else size
    views = tuple(card["data"]["views"]) if views is None else views
    cfg = SceneConfig(suite=args.suite, scenes=args.scenes, arm_poses=1, size=size, views=views, heldout=True)
    render_cache(args.cache / args.suite, cfg)
    data = load_cache(args.cache / args.suite)
    model = load_expert_checkpoint(args.expert)  # either kind; predict_depth normalises by its model_type
    rgb = torch.from_numpy(data["rgb"])  # (N, H, W, 3)
    gt = torch.from_numpy(data["depth_mm"].astype(np.float32) / 1000.0).clamp_min(0.0)  # (N, H, W)
    return card, data, model, rgb, gt


def scene_indices(data: dict) -> list[np.ndarray]:
    """The render indices of each held-out scene (all its views), scenes in first-seen order."""
    keys = list(zip(data["task"].tolist(), data["scene"].tolist()))
    return [np.array([i for i, k in enumerate(keys) if k == key]) for key in dict.fromkeys(keys)]


def report_header(script: str, args: argparse.Namespace, argv: list[str] | None, card: dict) -> dict:
    """The command, machine and expert fields both expert benchmarks' reports open with."""
    from spatialactor_core.experiments.report import command_line

    return {
        "command": command_line(f"benchmarks/{script}", argv),
        "machine": {"cpu": _cpu(), "torch": torch.__version__, "threads": torch.get_num_threads()},
        "expert": str(args.expert),
        "expert_card": {k: card[k] for k in ("kind", "variant", "metrics", "command") if k in card},
        "expert_training_data": {k: card["data"].get(k) for k in ("suite", "renders", "scenes_per_task", "arm_poses",
                                                                     "views", "size", "pose_jitter", "seeds_rule")},
    }  # fmt: skip


HELDOUT_SEEDS = "evaluation seeds episode_seed(0, e) = 10,000,000 + e, e < scenes; variation e mod V"
HELDOUT_SETTING = "evaluation camera rig (no jitter), default light, reset arm pose"


def main(argv: list[str] | None = None) -> int:
    args = heldout_parser(__doc__.splitlines()[0], scenes=10, name="depth_expert").parse_args(argv)

    from spatialactor_core.data.noise import apply_depth_noise
    from spatialactor_core.experiments.report import write_report
    from spatialactor_core.interfaces.types import Observation

    from spatialactor_depth_anything.losses import depth_errors
    from spatialactor_depth_anything.pretrain import predict_depth

    t0 = time.perf_counter()
    card, data, model, rgb, gt = load_heldout(args)
    train, views = card["training"], tuple(card["data"]["views"])
    valid = (gt > 0) & (gt < float(train["max_depth"]))
    t1 = time.perf_counter()
    pred = predict_depth(model, rgb, int(train["input_size"]))  # (N, H, W)
    predict_s = (time.perf_counter() - t1) / len(rgb)
    raw = depth_errors(pred, gt, valid)
    med = depth_errors(pred, gt, valid, median_scale=True)
    const = torch.stack([torch.where(m, g[m].median(), g) if m.any() else g for g, m in zip(gt, valid)])
    ref = depth_errors(const, gt, valid)

    # Sensor noise, one Observation per scene (all its views), seeded per scene.
    noisy = {lvl: torch.zeros_like(gt) for lvl in LEVELS}
    for scene in scene_indices(data):
        idx = torch.from_numpy(scene)
        obs = Observation(
            rgb=rgb[idx].permute(0, 3, 1, 2).float()[None] / 255, depth=gt[idx][None, :, None],
            intrinsics=torch.from_numpy(data["intrinsics"][idx.numpy()])[None],
            cam_to_world=torch.from_numpy(data["cam_to_world"][idx.numpy()])[None],
            proprio=torch.zeros(1, 17), instruction=[""],
        )  # fmt: skip
        for li, lvl in enumerate(LEVELS):
            g = torch.Generator().manual_seed(int(data["seed"][idx[0]]) * 10 + li)
            noisy[lvl][idx] = apply_depth_noise(obs, lvl, g).depth[0, :, 0]
    sensor = {lvl: depth_errors(noisy[lvl], gt, valid) for lvl in LEVELS}
    aligned, closer, closer_raw, const_at, const_closer = {}, {}, {}, {}, {}
    n_valid = valid.flatten(1).sum(1).clamp_min(1)  # (N,)
    for lvl in LEVELS:
        # Deployable scale: the expert scaled to the median of the *noisy* sensor depth of its image.
        ok = valid & (noisy[lvl] > 0)
        scale = torch.stack([noisy[lvl][i][ok[i]].median() / pred[i][ok[i]].median() if ok[i].any()
                             else torch.tensor(1.0) for i in range(len(pred))])  # fmt: skip
        pa = pred * scale[:, None, None]  # (N, H, W)
        aligned[lvl] = depth_errors(pa, gt, valid)
        closer[lvl] = (((pa - gt).abs() < (noisy[lvl] - gt).abs()) & valid).flatten(1).sum(1) / n_valid
        closer_raw[lvl] = (((pred - gt).abs() < (noisy[lvl] - gt).abs()) & valid).flatten(1).sum(1) / n_valid
        # Reference: every pixel at the noisy sensor's median (what the expert must beat to add anything).
        pc = torch.stack([torch.full_like(pred[i], float(noisy[lvl][i][ok[i]].median() if ok[i].any() else 1.0))
                          for i in range(len(pred))])  # fmt: skip  # (N, H, W)
        const_at[lvl] = depth_errors(pc, gt, valid)
        const_closer[lvl] = (((pc - gt).abs() < (noisy[lvl] - gt).abs()) & valid).flatten(1).sum(1) / n_valid

    def row(mask: torch.Tensor) -> dict[str, float]:
        r = {
            "images": int(mask.sum()),
            "expert_raw_abs_rel": _mean(raw["abs_rel"][mask]), "expert_raw_delta1": _mean(raw["delta1"][mask]),
            "expert_med_abs_rel": _mean(med["abs_rel"][mask]), "expert_med_delta1": _mean(med["delta1"][mask]),
            "median_const_abs_rel": _mean(ref["abs_rel"][mask]), "median_const_delta1": _mean(ref["delta1"][mask]),
        }  # fmt: skip
        for lvl in LEVELS:
            r[f"sensor_{lvl}_abs_rel"] = _mean(sensor[lvl]["abs_rel"][mask])
            r[f"sensor_{lvl}_delta1"] = _mean(sensor[lvl]["delta1"][mask])
            r[f"expert_at_sensor_median_{lvl}_abs_rel"] = _mean(aligned[lvl]["abs_rel"][mask])
            r[f"expert_at_sensor_median_{lvl}_delta1"] = _mean(aligned[lvl]["delta1"][mask])
            r[f"expert_closer_{lvl}"] = _mean(closer[lvl][mask])
            r[f"expert_raw_closer_{lvl}"] = _mean(closer_raw[lvl][mask])
            r[f"const_at_sensor_median_{lvl}_abs_rel"] = _mean(const_at[lvl]["abs_rel"][mask])
            r[f"const_at_sensor_median_{lvl}_delta1"] = _mean(const_at[lvl]["delta1"][mask])
            r[f"const_closer_{lvl}"] = _mean(const_closer[lvl][mask])
        return r

    task_ids = torch.from_numpy(data["task"])
    view_ids = torch.from_numpy(data["view"])
    per_task = {t: row(task_ids == i) for i, t in enumerate(data["tasks"])}
    per_view = {v: row(view_ids == i) for i, v in enumerate(views)}
    overall = row(torch.ones(len(rgb), dtype=torch.bool))
    result = {
        **report_header("depth_expert.py", args, argv, card),
        "heldout": {"suite": args.suite, "scenes_per_task": args.scenes, "renders": len(rgb),
                    "seeds": HELDOUT_SEEDS, "setting": HELDOUT_SETTING},
        "expert_seconds_per_image": predict_s,
        "seconds": time.perf_counter() - t0,
        "overall": overall, "per_task": per_task, "per_view": per_view,
    }  # fmt: skip
    write_report(args.out, result, _markdown(result))
    print(_markdown(result))
    return 0


def _markdown(r: dict) -> str:
    card = r["expert_card"]
    m = card.get("metrics", {})
    d = r["expert_training_data"]
    lines = [
        "# Depth expert: depth error on held-out renders and the SGM premise",
        "",
        f"Command: `{r['command']}`  ",
        f"Machine: {r['machine']['cpu']} (torch {r['machine']['torch']}, {r['machine']['threads']} threads)  ",
        f"Expert: `{r['expert']}`, kind `{card.get('kind', 'depth_anything_v2')}`, variant `{card.get('variant')}`, "
        f"{m.get('steps_done')} steps, "
        f"{m.get('train_seconds')} s of training; trained by `{card.get('command')}`  ",
        f"Expert training data: suite `{d['suite']}`, {d['renders']} renders ({d['scenes_per_task']} scenes per task x "
        f"{d['arm_poses']} arm poses x {len(d['views'])} views, {d['size']} px, camera jitter {d['pose_jitter']} m); "
        f"{d['seeds_rule']}  ",
        f"Held-out: {r['heldout']['renders']} renders, {r['heldout']['scenes_per_task']} scenes per task; "
        f"{r['heldout']['seeds']}; {r['heldout']['setting']}.  ",
        f"Expert inference: {1000 * r['expert_seconds_per_image']:.1f} ms per image (batched).",
        "",
        "abs-rel (lower is better) and delta<1.25 (higher is better) against the clean sim depth, over pixels "
        "with valid clean depth below the expert's max_depth.",
        "",
        "## 1. Expert depth error (clean RGB in, no sensor)",
        "",
        "*raw*: the expert's metric output; *med*: after per-image median scaling to the truth; *median const*: "
        "every pixel set to the image's true median, the floor that a predictor knowing only the scale reaches.",
        "",
        "| | expert raw abs-rel / d1 | expert med abs-rel / d1 | median const abs-rel / d1 |",
        "| --- | --- | --- | --- |",
    ]

    def q(x: dict) -> str:
        return (f"{x['expert_raw_abs_rel']:.3f} / {x['expert_raw_delta1']:.3f} | "
                f"{x['expert_med_abs_rel']:.3f} / {x['expert_med_delta1']:.3f} | "
                f"{x['median_const_abs_rel']:.3f} / {x['median_const_delta1']:.3f}")  # fmt: skip

    def p(x: dict) -> str:
        return " | ".join(
            f"{x[f'sensor_{lv}_abs_rel']:.3f} / {x[f'sensor_{lv}_delta1']:.2f} | "
            f"{x[f'expert_at_sensor_median_{lv}_abs_rel']:.3f} / {x[f'expert_at_sensor_median_{lv}_delta1']:.2f} | "
            f"{100 * x[f'expert_closer_{lv}']:.0f}%"
            for lv in LEVELS
        )

    groups = [*r["per_task"].items(), ("**all tasks**", r["overall"]), *((f"view {v}", x) for v, x in r["per_view"].items())]
    lines += [f"| {name} | {q(x)} |" for name, x in groups]
    lines += [
        "",
        "## 2. The SGM premise: noisy sensor depth vs the expert",
        "",
        "*sensor*: clean depth after the paper's protocol (`apply_depth_noise(obs, level)`, per scene over all its "
        "views, sigma relative to the per-axis extent of all valid points, no workspace crop: as `sim/evaluate.py` "
        "applies evaluation noise). *expert*: its prediction scaled per image to the median of the noisy sensor "
        "depth (deployable: no clean depth used). *closer*: share of pixels where that expert is nearer the "
        "truth than the noisy sensor (the raw metric expert's share is in the JSON, `expert_raw_closer_*`).",
        "",
        "| | light: sensor | light: expert | light: closer | middle: sensor | middle: expert | middle: closer "
        "| heavy: sensor | heavy: expert | heavy: closer |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    lines += [f"| {name} | {p(x)} |" for name, x in groups]
    o = r["overall"]
    ref = {**o, **{f"expert_at_sensor_median_{lv}_{m}": o[f"const_at_sensor_median_{lv}_{m}"]
                   for lv in LEVELS for m in ("abs_rel", "delta1")},
           **{f"expert_closer_{lv}": o[f"const_closer_{lv}"] for lv in LEVELS}}  # fmt: skip
    lines += [f"| reference, all tasks: a constant at the noisy sensor's median instead of the expert | {p(ref)} |"]
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    sys.exit(main())
