"""CPU cost of the ``dino`` encoder at 4 views x 128^2 (resized to 126^2; random init). Not collected by pytest.

Usage: python plugins/dino/benchmarks/bench_forward.py [--threads N] [--repeats R]
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

os.environ.setdefault("HF_HUB_OFFLINE", "1")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()

    import torch
    from spatialactor_core.build import BuildContext
    from spatialactor_core.config.base import ModelConfig

    from spatialactor_dino.config import DinoConfig
    from spatialactor_dino.plugin import build

    torch.set_num_threads(args.threads)
    ctx = BuildContext(model=ModelConfig(image_size=128))
    rgb = torch.rand(4, 3, 128, 128)
    print(f"threads={args.threads} load={os.getloadavg()[0]:.2f}")
    for variant in ("tiny", "vits14", "vitb14"):
        start = time.perf_counter()
        enc = build(DinoConfig(variant=variant), ctx).eval()
        build_s = time.perf_counter() - start
        with torch.no_grad():
            enc(rgb)
            times = []
            for _ in range(args.repeats):
                start = time.perf_counter()
                enc(rgb)
                times.append(time.perf_counter() - start)
        print(f"dino {variant:7s} build {build_s:5.2f} s  image 4x128^2 {statistics.median(times):6.3f} s")


if __name__ == "__main__":
    main()
