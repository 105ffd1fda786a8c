"""Where a two-stage virtual-views policy's keyframe error comes from: the first stage, or the second.

For keyframes of a demo set this reports the translation error of the first (coarse) stage's
point, of the second stage centred there (the policy's prediction), and of the second stage
centred on the true target (what it would give after a perfect first stage). A second stage that
is precise around the truth but not around the first stage's point says the first stage is what
fails; the share beyond half the zoomed cube (12.5 cm at zoom 4 over 1 m) is the target the second
stage could not even see.

    python benchmarks/two_stage_errors.py --checkpoint RUN/checkpoints/step-0000800 --data data/smoke-pv16 \\
        --keyframes 96 --out benchmarks/results/two_stage_errors
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch


def errors(policy, dataset, indices: list[int], batch_size: int = 8) -> dict[str, list[float]]:
    """Per keyframe: metres from the target of the coarse point, the fine point centred on it, and
    the fine point centred on the target."""
    from spatialactor_core.data.dataset import collate

    if policy.fine is None:
        raise SystemExit("the checkpoint is a one-stage policy: model.virtual_views.stages is not 2")
    views = policy.fine.views
    out: dict[str, list[float]] = {"coarse": [], "fine": [], "fine_true_centre": []}
    with torch.no_grad():
        for start in range(0, len(indices), batch_size):
            obs, tgt = collate([dataset[i] for i in indices[start : start + batch_size]])
            obs = policy.check_observation(obs)
            coarse = policy.stage(obs)[0].xyz  # (B, 3)
            for name, centre in (("fine", coarse), ("fine_true_centre", tgt["xyz"])):
                zoomed = policy.fine.stage(obs, None, centre)[0].xyz
                point = views.unzoom(zoomed, centre).clamp(views.lo, views.hi)
                out[name] += (point - tgt["xyz"]).norm(dim=-1).tolist()
            out["coarse"] += (coarse - tgt["xyz"]).norm(dim=-1).tolist()
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--checkpoint", type=Path, required=True)
    p.add_argument("--data", type=Path, required=True, help="A demo set (the training demos, or held-out ones).")
    p.add_argument("--keyframes", type=int, default=96, help="Evenly spaced keyframes of the set.")
    p.add_argument("--out", type=Path, default=Path("benchmarks/results/two_stage_errors"))
    args = p.parse_args(argv)

    from spatialactor_core import Catalog
    from spatialactor_core.checkpoints import load_policy
    from spatialactor_core.data.dataset import KeyframeDataset
    from spatialactor_core.experiments.report import command_line, machine, write_report

    cat = Catalog.discover()
    policy = load_policy(args.checkpoint, cat.components, cat.resolve_weights).eval()
    dataset = KeyframeDataset(args.data)
    step = max(1, len(dataset) // args.keyframes)
    indices = list(range(0, len(dataset), step))[: args.keyframes]
    half = 0.5 * float((policy.fine.views.hi - policy.fine.views.lo).max()) / policy.config.model.virtual_views.zoom
    rows = {}
    for name, values in errors(policy, dataset, indices).items():
        e = np.asarray(values)
        rows[name] = {"mean_cm": 100 * e.mean(), "median_cm": 100 * np.median(e), "within_2cm": float((e <= 0.02).mean()),
                      "beyond_5cm": float((e > 0.05).mean()), "beyond_half_zoom": float((e > half).mean())}  # fmt: skip
    command = command_line("benchmarks/two_stage_errors.py", argv)
    report = {"command": command, "machine": machine(), "checkpoint": str(args.checkpoint), "data": str(args.data),
              "keyframes": len(indices), "half_zoom_m": half, "rows": rows}  # fmt: skip
    labels = {"coarse": "first stage", "fine": "second stage, centred on the first (the prediction)",
              "fine_true_centre": "second stage, centred on the target"}  # fmt: skip
    lines = [
        "# Two-stage keyframe errors: first stage against second", "",
        f"`{command}` on {report['machine']}; {len(indices)} keyframes of `{args.data}`.", "",
        f"| point | mean (cm) | median (cm) | within 2 cm | beyond 5 cm | beyond {100 * half:.1f} cm (outside the zoomed cube) |",
        "| --- | --- | --- | --- | --- | --- |",
        *(f"| {labels[k]} | {r['mean_cm']:.1f} | {r['median_cm']:.1f} | {r['within_2cm']:.0%} | {r['beyond_5cm']:.0%} | "
          f"{r['beyond_half_zoom']:.0%} |" for k, r in rows.items()),
    ]  # fmt: skip
    write_report(args.out, report, "\n".join(lines))
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
