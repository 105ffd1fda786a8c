"""Network benchmark: parameters, batch-1 forward latency and batch-8 train-step time per preset.

    python benchmarks/network.py [--presets tiny paper] [--device cpu] [--repeats 10]

Presets are the ``spatialactor`` registry entry under the ``tiny`` and ``paper`` presets when the
CLIP and Depth-Anything plugins are installed; otherwise the same pipeline with the test-only
stand-ins of :mod:`spatialactor_core.testing` in the semantic and depth-expert slots (marked in the
table). Writes ``benchmarks/results/network.md`` (or ``--out``).
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import torch

from spatialactor_core.config.base import ModelConfig, PipelineConfig
from spatialactor_core.pipeline import SpatialActorPolicy, build_policy
from spatialactor_core.registry import ComponentRegistry
from spatialactor_core.testing import ConvSemanticConfig, FrozenConvExpertConfig, tiny_batch, tiny_registry

ROOT = Path(__file__).resolve().parents[1]
TINY_MODEL = dict(width=96, heads=4, view_layers=2, scene_layers=2, ffn_mult=2, neck_width=48, dropout=0.0)


def standin_config(preset: str) -> PipelineConfig:
    """The ``spatialactor`` pipeline with stand-ins for CLIP and Depth-Anything (built-in kinds elsewhere)."""
    from spatialactor_builtins.config import DepthResNetConfig, HeatmapSE3Config, Rotary3DConfig, SGMGateConfig

    if preset == "tiny":
        return PipelineConfig(
            semantic=ConvSemanticConfig(channels=32, text_dim=64),
            geometry=DepthResNetConfig(depth=50, variant="tiny"),
            depth_expert=FrozenConvExpertConfig(channels=32, levels=5),
            fusion=SGMGateConfig(mid_channels=16),
            posenc=Rotary3DConfig(),
            head=HeatmapSE3Config(grid_size=24, mlp_hidden=64),
            model=ModelConfig(**TINY_MODEL),
        )
    return PipelineConfig(
        semantic=ConvSemanticConfig(channels=256, text_dim=512),
        geometry=DepthResNetConfig(depth=50),
        depth_expert=FrozenConvExpertConfig(channels=768, levels=5),
        fusion=SGMGateConfig(),
        posenc=Rotary3DConfig(),
        head=HeatmapSE3Config(),
        model=ModelConfig(),
    )


def policy_for(preset: str, sets: tuple[str, ...] = ()) -> tuple[SpatialActorPolicy, str]:
    """The policy of a preset and a note on where its config came from."""
    try:
        from spatialactor_core import Catalog

        cat = Catalog.discover()
        if "clip" in cat.components.kinds("semantic") and "depth_anything_v2" in cat.components.kinds("depth_expert"):
            cfg = cat.config("spatialactor", preset=preset, sets=sets)
            where = "registry entry `spatialactor`" + (f" with `--set {' '.join(sets)}`" if sets else "")
            return cat.build(cfg), where
    except Exception as exc:  # noqa: BLE001 - fall back to stand-ins, but say why
        print(f"[{preset}] registry entry unavailable ({type(exc).__name__}: {exc}); using stand-ins", file=sys.stderr)
    registry: ComponentRegistry = tiny_registry()
    return build_policy(standin_config(preset), registry), "stand-ins: conv_semantic, frozen_conv_expert"


def _median_time(fn: Any, repeats: int, warmup: int, device: torch.device) -> float:
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(repeats):
        if device.type == "cuda":
            torch.cuda.synchronize()
        start = time.perf_counter()
        fn()
        if device.type == "cuda":
            torch.cuda.synchronize()
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def bench(preset: str, device: torch.device, repeats: int, sets: tuple[str, ...] = ()) -> dict[str, Any]:
    torch.manual_seed(0)
    policy, source = policy_for(preset, sets)
    policy.to(device)
    m = policy.config.model
    views = len(m.views)
    total = sum(p.numel() for p in policy.parameters())
    trainable = sum(p.numel() for p in policy.trainable_parameters())

    obs1, _ = tiny_batch(B=1, V=views, H=m.image_size, seed=0, proprio_dim=m.proprio_dim)
    obs1 = obs1.to(device)
    policy.eval()

    def forward() -> None:
        with torch.no_grad():
            policy(obs1)

    fwd = _median_time(forward, repeats, 2, device)

    obs8, target8 = tiny_batch(B=8, V=views, H=m.image_size, seed=1, proprio_dim=m.proprio_dim)
    obs8 = obs8.to(device)
    target8 = type(target8)(*(t.to(device) for t in (target8.xyz, target8.rot_bins, target8.gripper_open,
                                                      target8.ignore_collision)))
    policy.train()
    opt = torch.optim.AdamW(policy.trainable_parameters(), lr=1e-4)

    def step() -> None:
        opt.zero_grad(set_to_none=True)
        policy.loss(obs8, target8)["total"].backward()
        opt.step()

    train_repeats = max(3, repeats // 3) if preset == "paper" and device.type == "cpu" else repeats
    step_s = _median_time(step, train_repeats, 1, device)
    return {"preset": preset, "source": source, "total": total, "trainable": trainable, "views": views,
            "image": m.image_size, "tokens": (m.image_size // m.token_stride) ** 2 * views,
            "forward_ms": 1000 * fwd, "step_s": step_s, "repeats": repeats, "train_repeats": train_repeats}


def machine(device: torch.device) -> str:
    if device.type == "cuda":
        return f"{torch.cuda.get_device_name(device)} (CUDA {torch.version.cuda})"
    try:
        out = subprocess.run(["lscpu"], capture_output=True, text=True, check=True).stdout
        model = next(line.split(":", 1)[1].strip() for line in out.splitlines() if line.startswith("Model name"))
    except (OSError, subprocess.CalledProcessError, StopIteration):
        model = platform.processor() or "unknown CPU"
    load = ", ".join(f"{x:.1f}" for x in os.getloadavg())
    return f"{model}, {torch.get_num_threads()} torch threads ({os.cpu_count()} cores visible; load average {load})"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--presets", nargs="+", default=["tiny", "paper"], choices=["tiny", "paper"])
    p.add_argument("--device", default="cpu")
    p.add_argument("--repeats", type=int, default=10, help="Timed repetitions (median reported).")
    p.add_argument("--threads", type=int, default=2, help="torch CPU threads.")
    p.add_argument("--set", dest="sets", action="append", default=[], metavar="PATH=VALUE",
                   help="Applied to the registry entry of every preset, e.g. geometry.out_indices=[2,3].")
    p.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results" / "network.md")
    args = p.parse_args(argv)
    torch.set_num_threads(args.threads)
    device = torch.device(args.device)
    rows = [bench(preset, device, args.repeats, tuple(args.sets)) for preset in args.presets]
    lines = [
        "| preset | params total | trainable | views x image | tokens | forward, batch 1 (ms) "
        "| train step, batch 8 (s) | config |",
        "| --- | ---: | ---: | --- | ---: | ---: | ---: | --- |",
    ]
    for r in rows:
        lines.append(
            f"| {r['preset']} | {r['total'] / 1e6:.2f} M | {r['trainable'] / 1e6:.2f} M "
            f"| {r['views']} x {r['image']}^2 | {r['tokens']} | {r['forward_ms']:.0f} | {r['step_s']:.2f} "
            f"| {r['source']} |"
        )
    table = "\n".join(lines)
    print(table)
    command = "python benchmarks/network.py " + " ".join(argv if argv is not None else sys.argv[1:])
    text = (
        "# Network benchmark\n\n"
        f"Command: `{command.strip()}`  \nMachine: {machine(device)}; torch {torch.__version__}  \n"
        f"Forward: eval mode, no grad, median of {args.repeats}. Train step: forward + backward + AdamW at "
        "batch 8, median (fewer repeats for the paper preset on CPU). Inputs: the ray-cast toy scene of "
        "`spatialactor_core.testing`.\n\n" + table + "\n"
    )
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(text)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
