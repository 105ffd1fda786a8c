"""Training step time of the tiny preset on real demos: the dataset read from h5 for every sample
(before) against kept in memory (after), side by side in one process, plus where a step's time goes.

    OMP_NUM_THREADS=2 .venv/bin/python benchmarks/train_step.py --data data/smoke-pv8 --repeats 20

Each repeat times one full step (sample a batch, collate, augment, forward, backward, LAMB) in each
mode, alternating, and the medians are reported. The breakdown times the frozen depth expert and
the text encoder alone on the same batch, to show what caching their outputs could save.
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import torch


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--data", type=Path, required=True)
    p.add_argument("--entry", default="spatialactor")
    p.add_argument("--preset", default="tiny")
    p.add_argument("--batch-size", type=int, default=8)
    p.add_argument("--repeats", type=int, default=20)
    p.add_argument("--out", type=Path, default=None, help="Append the markdown report to this file.")
    args = p.parse_args()

    from timm.optim import Lamb

    from spatialactor_core import Catalog
    from spatialactor_core.data.dataset import KeyframeDataset, collate
    from spatialactor_core.experiments.report import machine as _machine
    from spatialactor_core.training.augment import SE3Augmentation
    from spatialactor_core.training.targets import make_target

    cat = Catalog.discover()
    cfg = cat.config(args.entry, preset=args.preset)
    torch.manual_seed(0)
    policy = cat.build(cfg.pipeline).train()
    opt = Lamb([q for q in policy.parameters() if q.requires_grad], lr=1e-4)
    aug = SE3Augmentation(cfg.train.aug_translation, cfg.train.aug_yaw_deg, cfg.pipeline.model.workspace_bounds)
    datasets = {"h5 per sample (before)": KeyframeDataset(args.data, in_memory=False),
                "in memory (after)": KeyframeDataset(args.data, in_memory=True)}  # fmt: skip
    gen = torch.Generator().manual_seed(0)

    def step(ds: KeyframeDataset) -> tuple[float, float]:
        t0 = time.perf_counter()
        idx = torch.randint(len(ds), (args.batch_size,), generator=gen)
        obs, tgt = collate([ds[int(i)] for i in idx])
        t_data = time.perf_counter() - t0
        obs, xyz, quat, _ = aug(obs, tgt["xyz"], tgt["quat"], gen)
        loss = policy.loss(obs, make_target(xyz, quat, tgt, policy.head.rot_bins))["total"]
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        return time.perf_counter() - t0, t_data

    for ds in datasets.values():  # warm-up (and the in-memory set's first read)
        for i in range(len(ds)):
            ds[i]
        step(ds)
    times: dict[str, list[tuple[float, float]]] = {k: [] for k in datasets}
    for _ in range(args.repeats):
        for name, ds in datasets.items():
            times[name].append(step(ds))

    obs, _ = collate([datasets["in memory (after)"][i] for i in range(args.batch_size)])
    rgb = obs.rgb.flatten(0, 1)
    parts: dict[str, list[float]] = {"depth expert (frozen, forward)": [], "text encoder (forward)": [],
                                     "observation checks (Observation.validated)": []}  # fmt: skip
    with torch.no_grad():
        for _ in range(args.repeats):
            t = time.perf_counter()
            obs.validated()
            parts["observation checks (Observation.validated)"].append(time.perf_counter() - t)
            t0 = time.perf_counter()
            if policy.depth_expert is not None:
                policy.depth_expert(rgb)
            t1 = time.perf_counter()
            policy.semantic.encode_text(obs.instruction, rgb.device)
            t2 = time.perf_counter()
            parts["depth expert (frozen, forward)"].append(t1 - t0)
            parts["text encoder (forward)"].append(t2 - t1)

    threads = torch.get_num_threads()
    lines = [
        f"## Training step, {args.entry} ({args.preset}), batch {args.batch_size}, {threads} torch threads",
        "",
        f"`OMP_NUM_THREADS={threads} python benchmarks/train_step.py --data {args.data} --repeats {args.repeats}` "
        f"on {_machine()}; {len(datasets['in memory (after)'])} keyframes; medians of {args.repeats} alternating repeats.",
        "",
        "| dataset | step (s) | of which data (s) |",
        "| --- | --- | --- |",
    ]
    med = {k: (statistics.median(a for a, _ in v), statistics.median(b for _, b in v)) for k, v in times.items()}
    for name, (total, data) in med.items():
        lines.append(f"| {name} | {total:.3f} | {data:.3f} |")
    after = med["in memory (after)"][0]
    lines += ["", "| part of the in-memory step | seconds | share of the step |", "| --- | --- | --- |"]
    for name, v in parts.items():
        lines.append(f"| {name} | {statistics.median(v):.4f} | {100 * statistics.median(v) / after:.1f} % |")
    report = "\n".join(lines) + "\n"
    print(report)
    if args.out is not None:
        with open(args.out, "a") as f:
            f.write(report + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
