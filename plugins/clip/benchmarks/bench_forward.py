"""CPU cost of the ``clip`` encoder at 4 views x 128^2 (random init). Not collected by pytest.

Usage: python plugins/clip/benchmarks/bench_forward.py [--threads N] [--repeats R]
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

    from spatialactor_clip.config import ClipConfig
    from spatialactor_clip.plugin import build

    torch.set_num_threads(args.threads)
    ctx = BuildContext(model=ModelConfig(image_size=128))
    rgb = torch.rand(4, 3, 128, 128)
    instructions = ["pick up the red cube", "stack the blue cube on the green cube"]
    print(f"threads={args.threads} load={os.getloadavg()[0]:.2f}")
    for arch in ("tiny", "ViT-B/16", "RN50", "RN101"):
        start = time.perf_counter()
        enc = build(ClipConfig(arch=arch), ctx).eval()
        build_s = time.perf_counter() - start
        with torch.no_grad():
            wall, cpu = timed(lambda: enc(rgb), args.repeats)
            text_wall, _ = timed(lambda: enc.encode_text(instructions, rgb.device), args.repeats)
        print(f"clip {arch:8s} build {build_s:5.2f} s  image 4x128^2 {wall:6.3f} s wall ({cpu:6.3f} s CPU)  "
              f"text 2x77 {text_wall:6.3f} s")

if __name__ == "__main__":
    main()
