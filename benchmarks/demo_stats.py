"""Per-task demo statistics of the ManiSkill suite, the source of the numbers in docs/tasks.md.

For every task: the motion-planning demo success rate and median seconds per successful demo
(solution + keyframe extraction + 4-camera rendering of every keyframe observation) over
``--demos`` seeds, and the keyframe-replay success rate: the oracle policy (the demo's keyframes
executed by the keyframe executor in a fresh episode of the same seed) over ``--replays``
episodes. Writes a markdown table to ``--out`` (default benchmarks/results/demo_stats.md).

    PYTHONPATH=src .venv/bin/python benchmarks/demo_stats.py --suite core --demos 20 --replays 10
"""

from __future__ import annotations

import argparse
import json
import platform
import tempfile
import time
from pathlib import Path

import numpy as np


def demo_stats(task: str, n: int, scratch: Path) -> dict:
    from spatialactor_core.sim.demos import DemoEnv
    from spatialactor_core.sim.keyframes import extract_keyframes

    demo = DemoEnv.create(task, scratch)
    ok, secs, nkf = 0, [], []
    for seed in range(n):
        t0 = time.perf_counter()
        success = demo.run(1_000 + seed, seed % demo.env.unwrapped.num_variations)
        if success:
            kfs = extract_keyframes(demo.log.log.arrays())
            demo.render_keyframes(kfs)
            secs.append(time.perf_counter() - t0)
            nkf.append(len(kfs))
            ok += 1
        demo.discard()
    demo.close()
    return {"demo_success": ok / n, "sec_per_demo": float(np.median(secs)) if secs else float("nan"),
            "keyframes": float(np.mean(nkf)) if nkf else float("nan")}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--suite", default="core")
    ap.add_argument("--demos", type=int, default=20)
    ap.add_argument("--replays", type=int, default=10)
    ap.add_argument("--out", default="benchmarks/results/demo_stats.md")
    args = ap.parse_args()

    from spatialactor_core.sim.evaluate import evaluate
    from spatialactor_core.sim.policies import OraclePolicy
    from spatialactor_core.suites import suite_task_ids
    from spatialactor_core.sim.tasks import TASKS

    rows = {}
    load0 = __import__("os").getloadavg()[0]
    with tempfile.TemporaryDirectory() as tmp:
        for task in suite_task_ids(args.suite):
            stats = demo_stats(task, args.demos, Path(tmp) / "scratch")
            summ = evaluate(OraclePolicy, task, episodes=args.replays, seeds=[0], out_dir=Path(tmp) / task,
                            policy_name="oracle", progress=False)
            stats["replay_success"] = summ["tasks"][task]["mean"]
            stats["sec_per_eval_episode"] = summ["tasks"][task]["seconds_per_episode"]
            rows[task] = stats
            print(task, json.dumps(stats), flush=True)
    cmd = f"PYTHONPATH=src .venv/bin/python benchmarks/demo_stats.py --suite {args.suite} --demos {args.demos} --replays {args.replays}"
    lines = [
        "# Demo statistics", "",
        f"Command: `{cmd}`  ", f"Machine: {platform.processor() or platform.machine()}, {__import__('os').cpu_count()} CPUs, "
        f"Python {platform.python_version()}, ManiSkill CPU sim + CPU (lavapipe) rendering.  ",
        f"1-minute load average at start / end: {load0:.1f} / {__import__('os').getloadavg()[0]:.1f} (above 1: shared cores, "
        "pessimistic times).", "",
        "| task | instruction template | variations | demo success | s / demo (with keyframe renders) | keyframes | keyframe-replay success | s / oracle episode |",
        "| --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for task, r in rows.items():
        cls = TASKS[task]
        lines.append(
            f"| {task} | {cls.INSTRUCTION_TEMPLATE} | {cls.NUM_VARIATIONS}: {cls.VARIATION_DOC} | "
            f"{100 * r['demo_success']:.0f}% ({args.demos}) | {r['sec_per_demo']:.2f} | {r['keyframes']:.1f} | "
            f"{100 * r['replay_success']:.0f}% ({args.replays}) | {r['sec_per_eval_episode']:.2f} |"
        )
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
