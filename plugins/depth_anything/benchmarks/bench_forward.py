"""CPU cost of the depth experts at 4 views x 128^2 (random init, frozen). Not collected by pytest.

Usage: python plugins/depth_anything/benchmarks/bench_forward.py [--threads N] [--repeats R]
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

os.environ.setdefault("HF_HUB_OFFLINE", "1")


def timed(fn, repeats: int) -> tuple[float, float]:
    """Median wall seconds and median process CPU seconds of ``fn()`` (after one warm-up call)."""
    fn()
    wall, cpu = [], []
    for _ in range(repeats):
        w, c = time.perf_counter(), time.process_time()
        fn()
        wall.append(time.perf_counter() - w)
        cpu.append(time.process_time() - c)
    return statistics.median(wall), statistics.median(cpu)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()

    import torch
    from spatialactor_core.build import BuildContext
    from spatialactor_core.config.base import ModelConfig

    from spatialactor_depth_anything import plugin
    from spatialactor_depth_anything.config import DepthAnythingV1Config, DepthAnythingV2Config, ZoeDepthConfig

    torch.set_num_threads(args.threads)
    ctx = BuildContext(model=ModelConfig(image_size=128))
    rgb = torch.rand(4, 3, 128, 128)
    cases = [
        (plugin.build_depth_anything_v2, DepthAnythingV2Config(variant=v)) for v in ("tiny", "vits", "vitb", "vitl")
    ] + [
        (plugin.build_depth_anything_v1, DepthAnythingV1Config(variant="vits")),
        (plugin.build_zoedepth, ZoeDepthConfig(variant="tiny")),
        (plugin.build_zoedepth, ZoeDepthConfig(variant="nk")),
    ]
    print(f"threads={args.threads} load={os.getloadavg()[0]:.2f}")
    for build, cfg in cases:
        start = time.perf_counter()
        expert = build(cfg, ctx)
        build_s = time.perf_counter() - start
        wall, cpu = timed(lambda: expert(rgb), args.repeats)
        grid = next(iter(expert(rgb).values())).shape[-1]
        print(f"{cfg.kind:17s} {cfg.variant:5s} build {build_s:5.2f} s  4x128^2 {wall:6.3f} s wall "
              f"({cpu:6.3f} s CPU)  grid {grid}x{grid}")

if __name__ == "__main__":
    main()
