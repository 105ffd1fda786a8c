"""CPU cost of any registered image component at V views x 128^2 (random init). Not collected by pytest.

Every kind is reached through the plugin registry, so one script serves the built-in kinds and
those of plugin distributions alike:

    python benchmarks/components.py semantic.clip arch=tiny arch=ViT-B/16 arch=RN50 arch=RN101
    python benchmarks/components.py semantic.dino variant=tiny variant=vits14 variant=vitb14
    python benchmarks/components.py depth_expert.depth_anything_v2 variant=vits variant=vitb
    python benchmarks/components.py depth_expert.zoedepth variant=nk

Each ``FIELD=VALUE`` (YAML value) is one configuration of the kind; the median wall and process CPU
seconds of the image forward (and, for semantic encoders, of encoding two instructions) are printed
with the machine's load average.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
from collections.abc import Callable

os.environ.setdefault("HF_HUB_OFFLINE", "1")

IMAGE_SLOTS = ("semantic", "geometry", "depth_expert")
INSTRUCTIONS = ["pick up the red cube", "stack the blue cube on the green cube"]


def timed(fn: Callable[[], object], repeats: int) -> tuple[float, float]:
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
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("kind", help="SLOT.KIND, e.g. semantic.clip or depth_expert.depth_anything_v2")
    parser.add_argument("configs", nargs="*", default=[], metavar="FIELD=VALUE", help="One configuration each.")
    parser.add_argument("--views", type=int, default=4)
    parser.add_argument("--size", type=int, default=128)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()

    import torch
    import yaml

    from spatialactor_core import Catalog
    from spatialactor_core.build import BuildContext
    from spatialactor_core.config.base import ModelConfig
    from spatialactor_core.geometry import unproject_depth
    from spatialactor_core.testing import tiny_batch

    slot, _, kind = args.kind.partition(".")
    if slot not in IMAGE_SLOTS:
        parser.error(f"slot {slot!r}: this benchmark times image components ({', '.join(IMAGE_SLOTS)})")
    torch.set_num_threads(args.threads)
    cat = Catalog.discover()
    obs = tiny_batch(B=1, V=args.views, H=args.size, proprio_dim=17)[0]
    rgb, depth = obs.rgb[0], obs.depth[0]  # (V, 3, H, W), (V, 1, H, W)
    xyz = unproject_depth(depth, obs.intrinsics[0], obs.cam_to_world[0])  # (V, 3, H, W)
    ctx = BuildContext(model=ModelConfig(image_size=args.size))
    print(f"{args.kind}: {args.views} views x {args.size}^2, threads={args.threads}, load={os.getloadavg()[0]:.2f}")
    for text in args.configs or [""]:
        fields = dict(yaml.safe_load(f"{{{text.replace('=', ': ', 1)}}}") or {}) if text else {}
        cfg = cat.components.parse(slot, {"kind": kind, **fields})
        start = time.perf_counter()
        module = cat.components.entry(slot, kind).build(cfg, ctx).eval()
        build_s = time.perf_counter() - start
        forward = (lambda: module(depth, xyz, rgb)) if slot == "geometry" else (lambda: module(rgb))
        with torch.no_grad():
            wall, cpu = timed(forward, args.repeats)
            line = f"  {text or '(defaults)':24s} build {build_s:5.2f} s  image {wall:6.3f} s wall ({cpu:6.3f} s CPU)"
            if slot == "semantic":
                text_wall, _ = timed(lambda: module.encode_text(INSTRUCTIONS, rgb.device), args.repeats)
                line += f"  text 2 instructions {text_wall:6.3f} s"
        print(line)


if __name__ == "__main__":
    main()
