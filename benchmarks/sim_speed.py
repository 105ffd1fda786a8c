"""Simulation speed per task on this machine: seconds per demo and per evaluated episode.

* seconds per demo: median over successful demos of the motion-planning solution, keyframe
  extraction and the 4-camera rendering of every keyframe observation (128^2);
* seconds per evaluated episode: median over oracle-policy episodes of reset, keyframe
  captures, keyframe execution with the planner and success checks, excluding the policy's own
  compute (``act``) and the oracle's demo planning. Goal: under 3 s each on 2 CPU cores.

    PYTHONPATH=src .venv/bin/python benchmarks/sim_speed.py --suite core --demos 5 --episodes 3

Prints a markdown table and writes it, with the command and machine, to
benchmarks/results/sim_speed.md.
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))

from demo_stats import demo_stats  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--suite", default="core")
    ap.add_argument("--demos", type=int, default=5)
    ap.add_argument("--episodes", type=int, default=3)
    ap.add_argument("--out", default="benchmarks/results/sim_speed.md")
    args = ap.parse_args()

    from spatialactor_core.sim.evaluate import evaluate
    from spatialactor_core.sim.policies import OraclePolicy
    from spatialactor_core.suites import suite_task_ids

    rows = []
    load0 = os.getloadavg()[0]
    with tempfile.TemporaryDirectory() as tmp:
        for task in suite_task_ids(args.suite):
            d = demo_stats(task, args.demos, Path(tmp) / "scratch")
            s = evaluate(OraclePolicy, task, episodes=args.episodes, seeds=[0], out_dir=Path(tmp) / task,
                         policy_name="oracle", progress=False)
            t = s["tasks"][task]
            rows.append((task, d["sec_per_demo"], t["seconds_per_episode"]))
            print(rows[-1], flush=True)
    cmd = f"PYTHONPATH=src .venv/bin/python benchmarks/sim_speed.py --suite {args.suite} --demos {args.demos} --episodes {args.episodes}"
    lines = [
        "# Simulation speed", "",
        f"Command: `{cmd}`  ",
        f"Machine: {platform.machine()}, {os.cpu_count()} CPU cores, no GPU; ManiSkill 3.0.1 physx_cpu + "
        "SAPIEN CPU renderer (Mesa lavapipe); 4 cameras at 128x128.  ",
        f"1-minute load average at start / end: {load0:.1f} / {os.getloadavg()[0]:.1f} "
        "(above 1 means other processes shared the 2 cores and the times are pessimistic).", "",
        "| task | s / demo (median, incl. keyframe renders) | s / oracle episode (median, excl. policy) | under 3 s |",
        "| --- | --- | --- | --- |",
    ]
    for task, sd, se in rows:
        lines.append(f"| {task} | {sd:.2f} | {se:.2f} | {'yes' if max(sd, se) < 3 else 'no'} |")
    text = "\n".join(lines) + "\n"
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(text)
    print(text)


if __name__ == "__main__":
    main()
