"""Training-step time of an entry under config variants, side by side in one process.

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/step_variants.py --repeats 5 \
        "" "model.image_size=96" "model.views=[front,left_shoulder,right_shoulder]" "model.token_stride=16"

Each argument is one variant: ``--set`` overrides separated by spaces ("" is the entry as it is).
Every variant trains on a synthetic batch of its own views and image size
(``spatialactor_core.testing.tiny_batch``): the cost of a step does not depend on what the pixels
show. Repeats alternate between the variants and the medians are printed; ``--profile`` adds a torch
profile of the first variant's steps, the operators sorted by their own CPU time.
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("variants", nargs="+", help='space-separated PATH=VALUE overrides per variant ("" for none)')
    p.add_argument("--entry", default="spatialactor")
    p.add_argument("--preset", default="tiny")
    p.add_argument("--batch-size", type=int, default=8)
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--profile", action="store_true", help="torch profile of 3 steps of the first variant")
    args = p.parse_args()

    from timm.optim import Lamb

    from spatialactor_core import Catalog
    from spatialactor_core.experiments.report import machine
    from spatialactor_core.testing import tiny_batch

    cat = Catalog.discover()
    steps = {}
    for variant in args.variants:
        cfg = cat.resolve(args.entry, preset=args.preset, sets=variant.split()).config
        m = cfg.pipeline.model
        torch.manual_seed(0)
        policy = cat.build(cfg.pipeline).train()
        opt = Lamb([q for q in policy.parameters() if q.requires_grad], lr=1e-4)
        obs, target = tiny_batch(B=args.batch_size, V=len(m.views), H=m.image_size, seed=0, proprio_dim=17)

        def step(policy=policy, opt=opt, obs=obs, target=target) -> float:
            t0 = time.perf_counter()
            loss = policy.loss(obs, target)["total"]
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            return time.perf_counter() - t0

        step()  # warm-up
        steps[variant or "(as registered)"] = step
    times: dict[str, list[float]] = {k: [] for k in steps}
    for _ in range(args.repeats):
        for name, step in steps.items():
            times[name].append(step())
    print(f"{args.entry} ({args.preset}), batch {args.batch_size}, {torch.get_num_threads()} torch threads, "
          f"on {machine()}; medians of {args.repeats} alternating repeats")  # fmt: skip
    for name, t in times.items():
        print(f"| {name} | {statistics.median(t):.3f} s |")
    if args.profile:
        from torch.profiler import ProfilerActivity, profile

        first = next(iter(steps.values()))
        with profile(activities=[ProfilerActivity.CPU]) as prof:
            for _ in range(3):
                first()
        print(prof.key_averages().table(sort_by="self_cpu_time_total", row_limit=15))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
