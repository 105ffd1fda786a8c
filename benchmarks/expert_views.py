"""Depth expert with virtual views: virtual RGB in, or camera RGB in and re-projected, per task.

With ``model.virtual_views`` the expert can read (a) the RGB of the orthographic virtual views
(what :class:`~spatialactor_core.pipeline.SpatialActorPolicy` does: it renders the views first and
every encoder reads them), or (b) the real cameras' RGB, its depth then re-projected into the same
views. On held-out renders of the suite (the scenes of ``benchmarks/depth_expert.py``: evaluation
seeds ``episode_seed(0, e)``, the evaluation camera rig without jitter, default light, reset arm
pose; never seen in pretraining) this renders the clean virtual views of every scene from its clean
camera observation (:class:`~spatialactor_core.render.VirtualViews` with the model's default
workspace bounds, views, splat and ``image_size``) and measures against their depth, on the pixels
the clean render fills:

(a) **virtual RGB in**: the expert's depth predicted from each virtual view's RGB;
(b) **camera RGB in, re-projected**: the expert's depth predicted from each camera's RGB put in place
    of the camera depth (same intrinsics and poses, on the pixels where the clean depth is valid),
    and that cloud rendered into the same views by the same renderer (:func:`reproject`); also with
    each camera's prediction first median-scaled to its clean depth;
reference: the clean camera depth re-projected, which is the clean render itself (error 0).

Metrics are ``depth_errors``' abs-rel and delta < 1.25, raw and after per-image median scaling to the
truth; a virtual pixel the re-projected render leaves empty (depth 0) counts as abs-rel 1 and fails
delta, and *empty* is the share of such pixels.

    python benchmarks/expert_views.py --expert runs/expert-tiny --suite core --scenes 5 \
        --out benchmarks/results/expert_views
"""

from __future__ import annotations

import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch
from jaxtyping import Bool, Float
from torch import Tensor

from spatialactor_core.interfaces.types import Observation
from spatialactor_core.render import EmptyCloudError, VirtualViews

sys.path.insert(0, str(Path(__file__).parent))
from depth_expert import HELDOUT_SEEDS, HELDOUT_SETTING, _mean, heldout_parser, load_heldout, report_header, scene_indices  # noqa: E402

METHODS = ("virtual", "reprojected", "reprojected_cam_med", "reference")
LABELS = {
    "virtual": "(a) virtual RGB in",
    "reprojected": "(b) camera RGB in, re-projected",
    "reprojected_cam_med": "(b) per-camera median-scaled, re-projected",
    "reference": "reference: clean camera depth re-projected",
}


def median_scaled(
    pred: Float[Tensor, "N H W"], gt: Float[Tensor, "N H W"], valid: Bool[Tensor, "N H W"]
) -> Float[Tensor, "N H W"]:
    """Each image of ``pred`` times ``median(gt) / median(pred)`` over its valid pixels (1 without any)."""
    scale = torch.stack([g[m].median() / p[m].median() if m.any() else torch.tensor(1.0)
                         for p, g, m in zip(pred, gt, valid)])  # fmt: skip  # (N,)
    return pred * scale[:, None, None]


def reproject(views: VirtualViews, cameras: Observation, depth: Float[Tensor, "B V 1 H W"]) -> Observation:
    """``depth`` in place of the cameras' depth on their valid pixels, rendered into ``views``.

    Intrinsics, poses and RGB stay the cameras'; a pixel without valid depth in ``cameras`` stays
    invalid, so ``reproject(views, cameras, cameras.depth)`` is exactly ``views(cameras)``.

    Raises:
        EmptyCloudError: no point of ``depth`` lies inside the workspace box.
    """
    depth = torch.where(cameras.depth > 0, depth, torch.zeros_like(depth))  # (B, V, 1, H, W)
    return views(replace(cameras, depth=depth, points=None))


def _render_depth(views: VirtualViews, cameras: Observation, depth: Tensor) -> Tensor:
    """:func:`reproject`'s depth ``(V', S, S)`` of one scene; all empty when no point is in the box."""
    try:
        return reproject(views, cameras, depth).depth[0, :, 0]
    except EmptyCloudError:
        return torch.zeros(len(views.cfg.views), views.size, views.size)


def main(argv: list[str] | None = None) -> int:
    args = heldout_parser(__doc__.splitlines()[0], scenes=5, name="expert_views").parse_args(argv)

    from spatialactor_core.config.base import ModelConfig, VirtualViewsConfig
    from spatialactor_core.experiments.report import write_report
    from spatialactor_core.sensors import raw_to_observation

    from spatialactor_depth_anything.losses import depth_errors
    from spatialactor_depth_anything.pretrain import predict_depth

    model_cfg, views_cfg = ModelConfig(), VirtualViewsConfig()  # the pipeline's defaults
    views = VirtualViews(model_cfg.workspace_bounds, views_cfg, model_cfg.image_size)
    t0 = time.perf_counter()
    card, data, model, rgb, gt = load_heldout(args, model_cfg.image_size, model_cfg.views)
    train = card["training"]
    size = int(train["input_size"])
    t1 = time.perf_counter()
    pred_cam = predict_depth(model, rgb, size)  # (N, H, W)
    cam_s = (time.perf_counter() - t1) / len(rgb)
    stats = (gt > 0) & (gt < float(train["max_depth"]))  # the pixels of depth_expert.py's median scaling
    pred_cam_med = median_scaled(pred_cam, gt, stats)  # (N, H, W)

    # One camera observation per scene (all its views, in rig order), converted as the pipeline does.
    virt_rgb, truth, rendered, task_of, view_of = [], [], {m: [] for m in METHODS[1:]}, [], []
    render_s = 0.0
    for scene in scene_indices(data):
        idx = scene[np.argsort(data["view"][scene])]
        cams = raw_to_observation(data["rgb"][idx][None], data["depth_mm"][idx][None], data["intrinsics"][idx][None],
                                  data["cam_to_world"][idx][None], np.zeros((1, model_cfg.proprio_dim), np.float32),
                                  instruction=[""])  # fmt: skip
        t2 = time.perf_counter()
        clean = views(cams)  # the pipeline's input with virtual views
        render_s += time.perf_counter() - t2
        virt_rgb.append((clean.rgb[0] * 255).round().to(torch.uint8).permute(0, 2, 3, 1))  # (V', S, S, 3)
        truth.append(clean.depth[0, :, 0])  # (V', S, S)
        for method, depth in (("reprojected", pred_cam[idx]), ("reprojected_cam_med", pred_cam_med[idx]),
                              ("reference", cams.depth[0, :, 0])):  # fmt: skip
            rendered[method].append(_render_depth(views, cams, depth[None, :, None]))
        task_of += [data["task"][idx[0]].item()] * len(views_cfg.views)
        view_of += list(range(len(views_cfg.views)))
    virt_rgb_t, truth_t = torch.cat(virt_rgb), torch.cat(truth)  # (M, S, S, 3), (M, S, S)
    t3 = time.perf_counter()
    preds = {"virtual": predict_depth(model, virt_rgb_t, size)}  # (M, S, S)
    virt_s = (time.perf_counter() - t3) / len(virt_rgb_t)
    preds.update({m: torch.cat(v) for m, v in rendered.items()})
    valid = truth_t > 0  # (M, S, S)

    n_valid = valid.flatten(1).sum(1).clamp_min(1)  # (M,)
    errs = {}
    for m, p in preds.items():
        raw, med = depth_errors(p, truth_t, valid), depth_errors(p, truth_t, valid, median_scale=True)
        errs[m] = {"raw_abs_rel": raw["abs_rel"], "raw_delta1": raw["delta1"], "med_abs_rel": med["abs_rel"],
                   "med_delta1": med["delta1"], "empty": ((p <= 0) & valid).flatten(1).sum(1) / n_valid}  # fmt: skip
        if m.startswith("reprojected"):  # the same, over the pixels the re-projected render fills
            filled = depth_errors(p, truth_t, valid & (p > 0))
            errs[m].update({"filled_abs_rel": filled["abs_rel"], "filled_delta1": filled["delta1"]})
    const = torch.stack([torch.where(m, g[m].median(), g) if m.any() else g for g, m in zip(truth_t, valid)])
    const_err = depth_errors(const, truth_t, valid)

    def row(mask: Tensor) -> dict[str, float]:
        r: dict[str, float] = {"virtual_images": int(mask.sum()), "valid_pixels": int(valid[mask].sum())}
        for m in METHODS:
            r.update({f"{m}_{k}": _mean(v[mask]) for k, v in errs[m].items()})
        r["median_const_abs_rel"] = _mean(const_err["abs_rel"][mask])
        r["median_const_delta1"] = _mean(const_err["delta1"][mask])
        return r

    # Context: the same camera predictions against the camera depth (depth_expert.py's section 1).
    cam_raw, cam_med = depth_errors(pred_cam, gt, stats), depth_errors(pred_cam, gt, stats, median_scale=True)
    cam_task = torch.from_numpy(data["task"])

    def cam_row(mask: Tensor) -> dict[str, float]:
        return {"camera_images": int(mask.sum()),
                **{f"raw_{k}": _mean(v[mask]) for k, v in cam_raw.items()},
                **{f"med_{k}": _mean(v[mask]) for k, v in cam_med.items()}}  # fmt: skip

    camera_space = {t: cam_row(cam_task == i) for i, t in enumerate(data["tasks"])}
    camera_space["all tasks"] = cam_row(torch.ones(len(gt), dtype=torch.bool))
    task_ids, view_ids = torch.tensor(task_of), torch.tensor(view_of)
    per_task = {t: row(task_ids == i) for i, t in enumerate(data["tasks"])}
    per_view = {v: row(view_ids == i) for i, v in enumerate(views_cfg.views)}
    overall = row(torch.ones(len(truth_t), dtype=torch.bool))
    result = {
        **report_header("expert_views.py", args, argv, card),
        "heldout": {"suite": args.suite, "scenes_per_task": args.scenes, "camera_renders": len(rgb),
                    "cameras": list(model_cfg.views), "camera_size": model_cfg.image_size,
                    "seeds": HELDOUT_SEEDS, "setting": HELDOUT_SETTING},
        "virtual_views": {"views": list(views_cfg.views), "image_size": model_cfg.image_size, "splat": views_cfg.splat,
                          "workspace_bounds": model_cfg.workspace_bounds, "side_m": views.side,
                          "images": len(truth_t)},
        "expert_seconds_per_camera_image": cam_s,
        "expert_seconds_per_virtual_image": virt_s,
        "render_seconds_per_observation": render_s / max(1, len(truth_t) // len(views_cfg.views)),
        "seconds": time.perf_counter() - t0,
        "overall": overall, "per_task": per_task, "per_view": per_view, "camera_space": camera_space,
    }  # fmt: skip
    write_report(args.out, result, _markdown(result))
    print(_markdown(result))
    return 0


def _markdown(r: dict) -> str:
    card = r["expert_card"]
    m = card.get("metrics", {})
    d = r["expert_training_data"]
    h, vv = r["heldout"], r["virtual_views"]
    lines = [
        "# Depth expert with virtual views: virtual RGB in vs camera RGB in, re-projected",
        "",
        f"Command: `{r['command']}`  ",
        f"Machine: {r['machine']['cpu']} (torch {r['machine']['torch']}, {r['machine']['threads']} threads)  ",
        f"Expert: `{r['expert']}`, variant `{card.get('variant')}`, **{m.get('steps_done')} training steps**, "
        f"{m.get('train_seconds')} s of training; trained by `{card.get('command')}`  ",
        f"Expert training data: suite `{d['suite']}`, {d['renders']} renders ({d['scenes_per_task']} scenes per task x "
        f"{d['arm_poses']} arm poses x {len(d['views'])} views, {d['size']} px, camera jitter {d['pose_jitter']} m) "
        f"of the real cameras; {d['seeds_rule']}  ",
        f"Held-out: {h['scenes_per_task']} scenes per task, cameras {', '.join(h['cameras'])} at {h['camera_size']} px "
        f"({h['camera_renders']} camera images); {h['seeds']}; {h['setting']}.  ",
        f"Virtual views: {', '.join(vv['views'])}, {vv['image_size']} px, splat {vv['splat']}, the model's default "
        f"workspace box {vv['workspace_bounds']} (cube side {vv['side_m']:.2f} m); {vv['images']} virtual images.  ",
        f"Cost: expert {1000 * r['expert_seconds_per_camera_image']:.1f} ms per camera image, "
        f"{1000 * r['expert_seconds_per_virtual_image']:.1f} ms per virtual image (batched); rendering "
        f"{1000 * r['render_seconds_per_observation']:.1f} ms per observation.",
        "",
        "Truth: the depth of the clean virtual views (rendered from the clean camera depth), along each view "
        "from its camera plane 0.05 m outside the cube, over the pixels the clean render fills. abs-rel (lower "
        "is better) / delta<1.25 (higher is better); *raw*: as predicted (metric), *med*: after per-image "
        "median scaling of the virtual depth to the truth; *empty*: share of those pixels the re-projected "
        "render leaves empty (counted as abs-rel 1, failing delta).",
        "",
        "- **(a) virtual RGB in**: the expert reads each virtual view's RGB (the pipeline today).",
        "- **(b) camera RGB in, re-projected**: the expert reads each camera's RGB; its depth replaces the camera "
        "depth on the clean-valid pixels and that cloud is rendered into the same views (`reproject`).",
        "- **(b) cam-med**: the same, each camera's prediction first median-scaled to that camera's clean depth "
        "(an oracle scale, as *med*).",
        "- **ref**: the clean camera depth re-projected: the clean render itself, so 0 / 1 / 0 % by construction.",
        "- **const**: every pixel at the virtual image's true median (what knowing only the scale gives).",
        "",
        "| | (a) raw | (a) med | (b) raw | (b) med | (b) empty | (b) cam-med raw | (b) cam-med med | (b) cam-med empty "
        "| ref | const |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]

    def q(x: dict) -> str:
        def e(k: str) -> str:
            return f"{x[f'{k}_abs_rel']:.3f} / {x[f'{k}_delta1']:.3f}"

        a, b, c, f = "virtual", "reprojected", "reprojected_cam_med", "reference"
        return " | ".join([
            e(f"{a}_raw"), e(f"{a}_med"), e(f"{b}_raw"), e(f"{b}_med"), f"{100 * x[f'{b}_empty']:.1f}%",
            e(f"{c}_raw"), e(f"{c}_med"), f"{100 * x[f'{c}_empty']:.1f}%",
            f"{e(f'{f}_raw')} / {100 * x[f'{f}_empty']:.1f}%", e("median_const"),
        ])  # fmt: skip

    groups = [*r["per_task"].items(), ("**all tasks**", r["overall"]),
              *((f"view {v}", x) for v, x in r["per_view"].items())]  # fmt: skip
    lines += [f"| {name} | {q(x)} |" for name, x in groups]
    o = r["overall"]
    lines += [
        "",
        f"Over the pixels the re-projected render fills (the JSON's `*_filled_*`), all tasks: (b) "
        f"{o['reprojected_filled_abs_rel']:.3f} / {o['reprojected_filled_delta1']:.3f}, (b) cam-med "
        f"{o['reprojected_cam_med_filled_abs_rel']:.3f} / {o['reprojected_cam_med_filled_delta1']:.3f}.",
        "",
        "## Context: the same camera predictions against the camera depth",
        "",
        "As `benchmarks/depth_expert.py` section 1 (pixels with valid clean depth below the expert's max_depth).",
        "",
        "| | camera raw abs-rel / d1 | camera med abs-rel / d1 |",
        "| --- | --- | --- |",
    ]
    lines += [f"| {name} | {x['raw_abs_rel']:.3f} / {x['raw_delta1']:.3f} | {x['med_abs_rel']:.3f} / "
              f"{x['med_delta1']:.3f} |" for name, x in r["camera_space"].items()]  # fmt: skip
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    sys.exit(main())
