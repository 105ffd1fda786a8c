"""Does a policy read its instruction? Each keyframe predicted again under the task's other instructions.

For the first keyframe of every demo of a demo set (held-out ones, typically), the policy predicts
the target point from the recorded observation with the demo's own instruction and with each other
instruction of the same task found in the set ("pick up the blue cube" for a scene whose demo picked
the red one). A policy that grounds the instruction moves its point to another object; one that
ignores it predicts the same point whatever it is told, and can only succeed where the scene alone
gives the target away. Reported per task: the own instruction's error against the demo, the median
distance the other instructions move the point, and the share of them that leave it within 2 cm.

    python benchmarks/language_probe.py --checkpoint RUN --data data/replayable-pv1-heldout \\
        --out benchmarks/results/language_probe
"""

from __future__ import annotations

import argparse
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch


def probe(policy, dataset, keyframe: int = 0, batch_size: int = 8) -> dict[str, dict[str, float]]:
    """Per task with more than one instruction: ``keyframes``, ``own_error_cm`` (median),
    ``moved_cm`` (median over keyframes of the median move under the other instructions) and
    ``unmoved`` (share of (keyframe, other instruction) pairs within 2 cm of the own prediction)."""
    from spatialactor_core.data.dataset import collate

    by_task: dict[str, list[int]] = {}
    told: dict[str, set[str]] = {}
    for i, (task, instruction, k) in enumerate(dataset.keyframe_index()):
        told.setdefault(task, set()).add(instruction)
        if k == keyframe:
            by_task.setdefault(task, []).append(i)
    rows = {}
    with torch.no_grad():
        for task, indices in sorted(by_task.items()):
            instructions = sorted(told[task])
            if len(instructions) < 2:
                continue  # one instruction: nothing to swap
            own_err, moved, unmoved = [], [], []
            for start in range(0, len(indices), batch_size):
                obs, tgt = collate([dataset[i] for i in indices[start : start + batch_size]])
                own = policy.predict(obs).xyz  # (B, 3)
                own_err += (own - tgt["xyz"]).norm(dim=-1).tolist()
                moves = torch.full((len(obs.instruction), len(instructions)), float("nan"))
                for j, text in enumerate(instructions):
                    told_b = [text] * len(obs.instruction)
                    other = policy.predict(replace(obs, instruction=told_b)).xyz
                    keep = torch.tensor([text != mine for mine in obs.instruction])
                    moves[keep, j] = (other - own).norm(dim=-1)[keep]
                for row in moves:
                    row = row[~row.isnan()]
                    moved.append(float(row.median()))
                    unmoved += (row <= 0.02).tolist()
            rows[task] = {"keyframes": len(indices), "instructions": len(instructions),
                          "own_error_cm": 100 * float(np.median(own_err)), "moved_cm": 100 * float(np.median(moved)),
                          "unmoved": float(np.mean(unmoved))}  # fmt: skip
    return rows


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--checkpoint", type=Path, required=True, help="A checkpoint or run directory.")
    p.add_argument("--data", type=Path, required=True, help="A demo set (held-out demos, typically).")
    p.add_argument("--keyframe", type=int, default=0, help="Which keyframe of every demo (default 0: the first).")
    p.add_argument("--out", type=Path, default=Path("benchmarks/results/language_probe"))
    args = p.parse_args(argv)

    from spatialactor_core import Catalog
    from spatialactor_core.checkpoints import find_checkpoint, load_policy
    from spatialactor_core.data.dataset import KeyframeDataset
    from spatialactor_core.experiments.report import command_line, machine, write_report

    cat = Catalog.discover()
    checkpoint = find_checkpoint(args.checkpoint)
    policy = load_policy(checkpoint, cat.components, cat.resolve_weights).eval()
    dataset = KeyframeDataset(args.data, views=policy.config.model.views)
    rows = probe(policy, dataset, args.keyframe)
    if not rows:
        raise SystemExit(f"{args.data}: no task with more than one instruction to swap")
    command = command_line("benchmarks/language_probe.py", argv)
    report = {"command": command, "machine": machine(), "checkpoint": str(checkpoint), "data": str(args.data),
              "keyframe": args.keyframe, "rows": rows}  # fmt: skip
    lines = [
        f"# Language probe: keyframe {args.keyframe} under the task's other instructions", "",
        f"`{command}` on {report['machine']}.", "",
        "| task | keyframes | instructions | own instruction: error (median, cm) | others move the point by (median, cm) | "
        "others within 2 cm of it |",
        "| --- | --- | --- | --- | --- | --- |",
        *(f"| {t} | {r['keyframes']} | {r['instructions']} | {r['own_error_cm']:.1f} | {r['moved_cm']:.1f} | {r['unmoved']:.0%} |"
          for t, r in rows.items()),
    ]  # fmt: skip
    write_report(args.out, report, "\n".join(lines))
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
