"""Checks behind a clean-trained model's zeros under depth noise (the noise_clean_trained table).

For held-out keyframes this reports (1) each checkpoint's keyframe errors without noise (did it
learn?), (2) the lift of a perfect heatmap, a Gaussian at the target's projection in every view,
under each noise level (does the decoder see the noise?), and (3) the share of depth pixels each
level moves by more than 1 mm and by more than 5 cm (how far the input is from what a clean-trained
model has seen).

    python benchmarks/noise_checks.py --heldout data/replayable-pv1-heldout \\
        --checkpoint runs/c/spatialactor-e85b1f296397-d02ca0003/checkpoints/step-0001000 \\
        --checkpoint runs/c/rvt2-baseline-01462438556a-d02ca0003/checkpoints/step-0001000 \\
        --out benchmarks/results/noise_checks
"""

from __future__ import annotations

import argparse
from pathlib import Path

import torch

LEVELS = ("none", "light", "middle", "heavy")


def main(argv: list[str] | None = None) -> None:
    from spatialactor_core import Catalog
    from spatialactor_core.checkpoints import load_policy
    from spatialactor_core.data.dataset import KeyframeDataset, collate
    from spatialactor_core.data.noise import apply_depth_noise
    from spatialactor_core.experiments.report import command_line, write_report
    from spatialactor_core.offline import keyframe_errors
    from spatialactor_core.testing import perfect_heatmap

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--heldout", type=Path, required=True, help="held-out demo set")
    p.add_argument("--checkpoint", type=Path, action="append", default=[], help="a trained checkpoint (repeatable)")
    p.add_argument("--keyframes", type=int, default=48, help="keyframes of the lift and pixel checks")
    p.add_argument("--out", type=Path, required=True, help="report path without suffix")
    args = p.parse_args(argv)
    torch.set_num_threads(1)
    catalog = Catalog.discover()

    learned = {}
    for ckpt in args.checkpoint:
        policy = load_policy(ckpt, catalog.components, catalog.resolve_weights)
        dataset = KeyframeDataset(args.heldout, views=policy.config.model.views)
        learned[str(ckpt)] = {k: v for k, v in keyframe_errors(policy, dataset, None).items() if isinstance(v, float)}

    dataset = KeyframeDataset(args.heldout)
    policy = catalog.build(catalog.config("spatialactor", preset="tiny").pipeline)  # its head's lift only
    indices = list(range(0, len(dataset), max(1, len(dataset) // args.keyframes)))[: args.keyframes]
    obs, tgt = collate([dataset[i] for i in indices])
    generator = torch.Generator().manual_seed(0)
    levels = {}
    for level in LEVELS:
        seen = obs if level == "none" else apply_depth_noise(obs, level, generator)
        with torch.no_grad():
            lifted = policy.head.lift(perfect_heatmap(seen, tgt["xyz"]), seen)
        cm = (lifted - tgt["xyz"]).norm(dim=-1) * 100
        moved = (seen.depth - obs.depth).abs()
        levels[level] = {"lift_median_cm": cm.median().item(), "lift_max_cm": cm.max().item(),
                         "pixels_moved_1mm": (moved > 1e-3).float().mean().item(),
                         "pixels_moved_5cm": (moved > 0.05).float().mean().item()}  # fmt: skip

    md = ["# Checks behind the clean-trained models' zeros under noise", "",
          f"Command: `{command_line('benchmarks/noise_checks.py', argv)}`", "",
          f"Held-out demos `{args.heldout.name}`.", "",
          "| checkpoint | translation (cm) | within 5 cm (%) | first keyframe within 5 cm (%) | rotation (deg) |",
          "| --- | --- | --- | --- | --- |"]  # fmt: skip
    for ckpt, e in learned.items():
        md.append(f"| {ckpt} | {e['trans_cm']:.2f} | {100 * e['within_5cm']:.1f} | {100 * e['first_within_5cm']:.1f} "
                  f"| {e['rot_deg']:.1f} |")  # fmt: skip
    md += ["", f"A perfect heatmap on {len(indices)} keyframes through the tiny SpatialActor head's lift, and the depth "
           "pixels each noise level moves:", "",
           "| noise | lift median (cm) | lift worst (cm) | pixels moved > 1 mm (%) | > 5 cm (%) |",
           "| --- | --- | --- | --- | --- |"]  # fmt: skip
    for level, r in levels.items():
        md.append(f"| {level} | {r['lift_median_cm']:.2f} | {r['lift_max_cm']:.2f} | {100 * r['pixels_moved_1mm']:.0f} "
                  f"| {100 * r['pixels_moved_5cm']:.0f} |")  # fmt: skip
    write_report(args.out, {"checkpoints": learned, "levels": levels, "keyframes": len(indices)}, "\n".join(md))
    print("\n".join(md))


if __name__ == "__main__":
    main()
