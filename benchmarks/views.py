"""Virtual views against real cameras: rendering time per observation, and the training step and
prediction time of the tiny policy on each, side by side in one process.

    OMP_NUM_THREADS=2 .venv/bin/python benchmarks/views.py --data data/smoke-pv16 \\
        --out benchmarks/results/views_speed.md

Rendering: every camera's valid pixels (4 cameras of 128x128: about 65k points) cropped and splatted
into the top, front and side views at each size; medians over ``--repeats`` batches, per
observation. Step and prediction times alternate between the variants in every repeat.
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import torch

VARIANTS: dict[str, list[str]] = {
    "cameras": [],
    "virtual views, one stage": ["model.virtual_views={stages: 1}"],
    "virtual views, two stages": ["model.virtual_views={stages: 2}"],
    "virtual views, two stages, expert on the cameras": ["model.virtual_views={stages: 2, expert_input: cameras}"],
}


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--data", type=Path, required=True, help="A demo directory (e.g. from `spatialactor demos`).")
    p.add_argument("--entry", default="spatialactor")
    p.add_argument("--preset", default="tiny")
    p.add_argument("--batch-size", type=int, default=8)
    p.add_argument("--repeats", type=int, default=10)
    p.add_argument("--sizes", type=int, nargs="+", default=[128, 224])
    p.add_argument("--out", type=Path, default=None, help="Write the markdown report to this file.")
    args = p.parse_args()

    from timm.optim import Lamb

    from spatialactor_core import Catalog
    from spatialactor_core.config.base import VirtualViewsConfig
    from spatialactor_core.data.dataset import KeyframeDataset, collate
    from spatialactor_core.experiments.report import machine as _machine
    from spatialactor_core.render import VirtualViews
    from spatialactor_core.training.targets import make_target
    from spatialactor_core.workspace import DEFAULT_WORKSPACE_BOUNDS

    ds = KeyframeDataset(args.data, in_memory=True)
    gen = torch.Generator().manual_seed(0)
    batches = [
        collate([ds[int(i)] for i in torch.randint(len(ds), (args.batch_size,), generator=gen)])
        for _ in range(args.repeats + 1)
    ]
    points = int((batches[0][0].depth > 0).sum()) / args.batch_size

    render: dict[int, list[float]] = {s: [] for s in args.sizes}
    renderers = {s: VirtualViews(DEFAULT_WORKSPACE_BOUNDS, VirtualViewsConfig(), s) for s in args.sizes}
    for obs, _ in batches[:1]:
        for r in renderers.values():
            r(obs)
    for obs, _ in batches[1:]:
        for s, r in renderers.items():
            t0 = time.perf_counter()
            r(obs)
            render[s].append((time.perf_counter() - t0) / args.batch_size)

    cat = Catalog.discover()
    policies, opts = {}, {}
    for name, sets in VARIANTS.items():
        cfg = cat.config(args.entry, preset=args.preset, sets=sets)
        torch.manual_seed(0)
        policies[name] = cat.build(cfg.pipeline).train()
        opts[name] = Lamb([q for q in policies[name].parameters() if q.requires_grad], lr=1e-4)
    step_t: dict[str, list[float]] = {k: [] for k in VARIANTS}
    pred_t: dict[str, list[float]] = {k: [] for k in VARIANTS}

    def step(name: str, obs, tgt) -> None:
        policy = policies[name]
        loss = policy.loss(obs, make_target(tgt["xyz"], tgt["quat"], tgt, policy.head.rot_bins))["total"]
        opts[name].zero_grad(set_to_none=True)
        loss.backward()
        opts[name].step()

    for name in VARIANTS:  # warm-up
        step(name, *batches[0])
    for obs, tgt in batches[1:]:
        for name in VARIANTS:
            t0 = time.perf_counter()
            step(name, obs, tgt)
            t1 = time.perf_counter()
            policies[name].predict(_first(obs))
            t2 = time.perf_counter()
            step_t[name].append(t1 - t0)
            pred_t[name].append(t2 - t1)

    threads = torch.get_num_threads()
    base = statistics.median(step_t["cameras"])
    lines = [
        f"## Virtual views: speed ({args.entry}, {args.preset}, {threads} torch threads)",
        "",
        f"`OMP_NUM_THREADS={threads} python benchmarks/views.py --data {args.data} --repeats {args.repeats} "
        f"--batch-size {args.batch_size}` on "
        f"{_machine()}; medians of {args.repeats} repeats; {points:.0f} valid camera points per observation.",
        "",
        "| rendering (3 views) | ms per observation |",
        "| --- | --- |",
        *(f"| {s}x{s} | {1000 * statistics.median(v):.1f} |" for s, v in render.items()),
        "",
        f"| policy | training step, batch {args.batch_size} (s) | ratio to cameras | prediction, batch 1 (s) |",
        "| --- | --- | --- | --- |",
        *(
            f"| {name} | {statistics.median(step_t[name]):.3f} | {statistics.median(step_t[name]) / base:.2f} | "
            f"{statistics.median(pred_t[name]):.3f} |"
            for name in VARIANTS
        ),
    ]
    report = "\n".join(lines) + "\n"
    print(report)
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(report)
    return 0


def _first(obs):
    """The first observation of a batch, as a batch of one."""
    from dataclasses import fields, replace

    from torch import Tensor

    return replace(obs, **{f.name: v[:1] for f in fields(obs) if isinstance(v := getattr(obs, f.name), Tensor)},
                   instruction=obs.instruction[:1])  # fmt: skip


if __name__ == "__main__":
    raise SystemExit(main())
