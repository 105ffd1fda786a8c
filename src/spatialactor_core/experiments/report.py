"""A table's report: the markdown of its rows and keyframe errors, its plot, and the machine it ran on."""

from __future__ import annotations

import json
import os
import platform
import shlex
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from ..atomic import atomic_write_text
from .rows import RowResult

__all__ = ["command_line", "format_offline", "format_rows", "machine", "plot_rows", "write_report"]


def _one_seed(r: RowResult, noise: str) -> bool:
    """True when ``r``'s value at ``noise`` comes from one training seed: a std of 0 that says nothing."""
    seeds = r.per_seed.get(noise, {})
    return len(seeds) == 1 and None not in seeds


def _mean_std(pair: tuple[float, float], one_seed: bool, scale: float = 1.0) -> str:
    """``mean ± std`` (times ``scale``), or the mean alone when one seed stands behind it."""
    mean, std = pair
    return f"{scale * mean:.1f}" if one_seed else f"{scale * mean:.1f} ± {scale * std:.1f}"


def format_rows(rows: list[RowResult], noises: tuple[str, ...], paper: dict[str, tuple[float, ...]] | None = None) -> str:
    """Success rates per row and noise level (and the paper's numbers) as a markdown table; a value
    of one training seed is shown without its (zero) spread."""
    head = "| config | hash | toggles off | " + " | ".join(f"success @ {n} noise (%)" for n in noises)
    head += " | paper (%) |" if paper else " |"
    lines = [head, "|" + " --- |" * (3 + len(noises) + (1 if paper else 0))]
    for r in rows:
        cells = [_mean_std(r.success[n], _one_seed(r, n), 100.0) for n in noises]
        line = f"| {r.name} | {r.hash} | {', '.join(r.toggles) or '-'} | " + " | ".join(cells) + " |"
        if paper:
            line += f" {' / '.join(str(v) for v in paper.get(r.name, [])) or '-'} |"
        lines.append(line)
    return "\n".join(lines)


def format_offline(rows: list[RowResult], noises: tuple[str, ...]) -> str:
    """Held-out keyframe errors per row and noise level as a markdown table."""
    head = ("| config | noise | translation (cm) | within 5 cm (%) | first keyframe within 5 cm (%) | rotation (deg) "
            "| gripper (%) |")  # fmt: skip
    lines = [head, "| --- | --- | --- | --- | --- | --- | --- |"]
    for r in rows:
        for n in noises:
            if n not in r.offline:
                continue
            m, one = r.offline[n], _one_seed(r, n)
            first = _mean_std(m["first_within_5cm"], one, 100.0) if "first_within_5cm" in m else "-"
            lines.append(
                f"| {r.name} | {n} | {_mean_std(m['trans_cm'], one)} | {_mean_std(m['within_5cm'], one, 100.0)} "
                f"| {first} | {_mean_std(m['rot_deg'], one)} | {_mean_std(m['gripper_acc'], one, 100.0)} |"
            )
    return "\n".join(lines)


def machine() -> str:
    """``<cpu model>, <n> cores``: where a table (or a benchmark) was measured."""
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return f"{cpu}, {os.cpu_count()} cores"


def command_line(script: str, argv: Sequence[str] | None = None) -> str:
    """``python SCRIPT ARGS``: the command a benchmark's report quotes (``argv`` None: this process's)."""
    return "python " + shlex.join([script, *(sys.argv[1:] if argv is None else argv)])


def write_report(out: Path, payload: dict[str, Any], markdown: str) -> None:
    """A benchmark's report: ``OUT.json`` (``payload``) and ``OUT.md``, each written atomically, the
    folder created."""
    out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out.with_suffix(".json"), json.dumps(payload, indent=2, sort_keys=True) + "\n")
    atomic_write_text(out.with_suffix(".md"), markdown if markdown.endswith("\n") else markdown + "\n")


def plot_rows(rows: list[RowResult], noises: tuple[str, ...], path: Path, *, title: str, reference_cm: float | None = None) -> None:
    """Success per row and noise level; beside it the held-out translation error when measured,
    with the task-mean reference as a dashed line."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    panels = [("success (%)", lambda r, n: r.success.get(n), 100.0)]
    if all(r.offline for r in rows):
        panels.append(("held-out keyframe translation error (cm)", lambda r, n: r.offline.get(n, {}).get("trans_cm"), 1.0))
    x = np.arange(len(rows))
    width = 0.8 / len(noises)
    fig, axes = plt.subplots(1, len(panels), figsize=(len(panels) * max(4, 1.6 * len(rows)), 3.4), squeeze=False)
    for ax, (label, value, factor) in zip(axes[0], panels, strict=True):
        for i, noise in enumerate(noises):
            vals = [value(r, noise) or (float("nan"), 0.0) for r in rows]
            ax.bar(x + i * width, [factor * v[0] for v in vals], width, yerr=[factor * v[1] for v in vals],
                   label=f"{noise} noise")  # fmt: skip
        ax.set_xticks(x + width * (len(noises) - 1) / 2, [r.name for r in rows], rotation=20, ha="right", fontsize=7)
        ax.set_ylabel(label, fontsize=8)
        if factor == 100.0:
            ax.set_ylim(0, 100)
        elif reference_cm is not None:
            ax.axhline(reference_cm, color="k", linestyle="--", linewidth=1, label="task-mean reference")
        ax.legend(fontsize=7)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
