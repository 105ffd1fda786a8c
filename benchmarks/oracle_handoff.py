"""Where a closed loop leaves the demonstrations: a checkpoint's keyframes in its own loop, and its
predictions when the oracle's keyframes are executed in their place, on evaluation episodes.

    .venv/bin/python benchmarks/oracle_handoff.py --checkpoint RUN/checkpoints/step-0003000 \\
        --task SA-LiftPegUpright-v1 --episodes 0 1 2 --out benchmarks/results/oracle_handoff

For every episode (evaluation seed ``episode_seed(0, e)``, variation ``e mod V``) the oracle's
keyframes are planned first. *Own loop*: the policy's keyframes are executed, as in evaluation, and
each is compared with the oracle's keyframe of the same index (meaningful while the loop stays on
the demonstrated path). *Oracle hand-off*: before every oracle keyframe the policy predicts, then
the oracle's keyframe is executed; the error says whether the policy predicts the next keyframe
from demonstrated states. A policy right in the hand-off and wrong in its own loop is brittle off
the demonstrated states (covariate shift), not broken.
"""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

import numpy as np
import torch


def _xyz(xyz: np.ndarray) -> list[float]:
    return [round(float(v), 3) for v in xyz]


def _euler(quat: np.ndarray) -> list[float]:
    from scipy.spatial.transform import Rotation

    angles = Rotation.from_quat(np.asarray(quat)[[1, 2, 3, 0]]).as_euler("xyz", degrees=True)
    return np.round(angles, 0).tolist()


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--checkpoint", type=Path, required=True)
    p.add_argument("--task", required=True)
    p.add_argument("--episodes", type=int, nargs="+", default=[0, 1, 2])
    p.add_argument("--max-keyframes", type=int, default=8)
    p.add_argument("--out", type=Path, default=None, help="Write OUT.md and OUT.json.")
    args = p.parse_args(argv)

    from spatialactor_core import Catalog
    from spatialactor_core.experiments.report import command_line, write_report
    from spatialactor_core.policy_io import LearnedPolicy
    from spatialactor_core.seeds import episode_seed
    from spatialactor_core.sim.demos import make_env, plan_keyframes
    from spatialactor_core.sim.executor import KeyframeExecutor
    from spatialactor_core.sim.observation import capture
    from spatialactor_core.sim.recording import StepLog
    from spatialactor_core.sim.tasks import TASKS

    policy = LearnedPolicy.load(args.checkpoint, Catalog.discover(), device="cpu")
    env = StepLog(make_env(args.task))
    executor = KeyframeExecutor(env)
    episodes = []
    for ep in args.episodes:
        seed, variation = episode_seed(0, ep), ep % TASKS[args.task].NUM_VARIATIONS
        oracle = plan_keyframes(env, seed, variation)
        record: dict = {"episode": ep, "oracle": [{"xyz": _xyz(k.xyz), "euler": _euler(k.quat),
                                                   "open": bool(k.gripper_open)} for k in oracle]}  # fmt: skip
        for mode in ("own", "handoff"):
            env.reset(seed=seed, options={"variation": variation})
            executor.reset()
            policy.reset(args.task, env.unwrapped.instruction)
            gripper_open, steps, status = True, [], "keyframe_limit"
            for k in range(len(oracle) if mode == "handoff" else args.max_keyframes):
                with torch.no_grad():
                    act = policy.act(capture(env, gripper_open=gripper_open))
                xyz = act.xyz[0].numpy()
                step = {"xyz": _xyz(xyz), "euler": _euler(act.quat[0].numpy()),
                        "open": bool(act.gripper_open[0])}  # fmt: skip
                if k < len(oracle):
                    step["error_cm"] = round(float(np.linalg.norm(xyz - np.asarray(oracle[k].xyz))) * 100, 1)
                if mode == "handoff":
                    kf = oracle[k]
                    act = dataclasses.replace(
                        act, xyz=torch.tensor(np.asarray(kf.xyz, dtype=np.float32))[None],
                        quat=torch.tensor(np.asarray(kf.quat, dtype=np.float32))[None],
                        gripper_open=torch.tensor([bool(kf.gripper_open)]),
                        ignore_collision=torch.tensor([bool(kf.ignore_collision)]),
                    )  # fmt: skip
                res = executor.execute(act)
                gripper_open = bool(act.gripper_open[0])
                step["result"] = res.status
                steps.append(step)
                if env.success_once:
                    status = "success"
                    break
                if not res.ok:
                    status = res.status
                    break
            record[mode] = {"keyframes": steps, "status": "success" if env.success_once else status}
        episodes.append(record)

    command = command_line("benchmarks/oracle_handoff.py", argv)
    lines = [f"# Oracle hand-off: {args.task}", "", f"`{command}`", ""]
    for r in episodes:
        lines += [f"## Episode {r['episode']}: own loop {r['own']['status']}, hand-off {r['handoff']['status']}", "",
                  "| k | oracle | own loop (error cm) | hand-off prediction (error cm) |",
                  "| --- | --- | --- | --- |"]  # fmt: skip
        for k in range(max(len(r["oracle"]), len(r["own"]["keyframes"]))):
            cells = []
            for part in (r["oracle"], r["own"]["keyframes"], r["handoff"]["keyframes"]):
                s = part[k] if k < len(part) else None
                cells.append("" if s is None else f"{s['xyz']} {s['euler']} {'open' if s['open'] else 'closed'}"
                             + (f" ({s['error_cm']})" if "error_cm" in s else ""))  # fmt: skip
            lines.append(f"| {k} | " + " | ".join(cells) + " |")
        lines.append("")
    report = "\n".join(lines)
    print(report)
    if args.out is not None:
        write_report(args.out, {"command": command, "episodes": episodes}, report)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
