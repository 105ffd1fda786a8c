"""Training checkpoints: model and optimizer tensors in safetensors, written atomically.

Layout of a run directory::

    checkpoints/step-0000500/{model.safetensors, config.json, optimizer.safetensors, state.json}
    checkpoints/latest          # name of the newest complete checkpoint

A checkpoint directory is written under a temporary name and renamed when complete, and
``latest`` is replaced atomically afterwards, so a run killed at any point leaves the previous
checkpoint intact.
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path
from typing import Any

import torch
from safetensors import SafetensorError
from safetensors.torch import load_file, save_file

from ..checkpoint import save_policy
from ..errors import WeightsError

__all__ = ["latest_checkpoint", "load_training_state", "save_training_state"]

KEEP = 2


def _flatten_optimizer(state: dict[str, Any]) -> tuple[dict[str, torch.Tensor], dict[str, Any]]:
    tensors: dict[str, torch.Tensor] = {}
    scalars: dict[str, Any] = {}
    for pid, slots in state["state"].items():
        for name, value in slots.items():
            key = f"{pid}.{name}"
            if isinstance(value, torch.Tensor):
                tensors[key] = value.detach().cpu().contiguous()
            else:
                scalars[key] = value
    groups = []
    for i, group in enumerate(state["param_groups"]):
        plain = {}
        for name, value in group.items():
            if isinstance(value, torch.Tensor):
                tensors[f"group{i}.{name}"] = value.detach().cpu().contiguous()
            else:
                plain[name] = value
        groups.append(plain)
    return tensors, {"scalars": scalars, "param_groups": groups}


def _unflatten_optimizer(tensors: dict[str, torch.Tensor], meta: dict[str, Any]) -> dict[str, Any]:
    state: dict[int, dict[str, Any]] = {}
    groups = [dict(g) for g in meta["param_groups"]]
    for key, value in [*tensors.items(), *meta["scalars"].items()]:
        pid, name = key.split(".", 1)
        if pid.startswith("group"):
            groups[int(pid[5:])][name] = value
        else:
            state.setdefault(int(pid), {})[name] = value
    return {"state": state, "param_groups": groups}


def save_training_state(
    run_dir: Path,
    step: int,
    policy: torch.nn.Module,
    optimizer: torch.optim.Optimizer,
    state: dict[str, Any],
    *,
    retain: frozenset[int] = frozenset(),
) -> Path:
    """Write checkpoint ``step`` and point ``latest`` at it; keep the newest ``KEEP`` checkpoints
    and those of the steps in ``retain``.

    The model part is a policy checkpoint (:func:`~spatialactor_core.checkpoint.save_policy`), so
    every training checkpoint can be evaluated directly.
    """
    root = Path(run_dir) / "checkpoints"
    root.mkdir(parents=True, exist_ok=True)
    name = f"step-{step:07d}"
    final, tmp = root / name, root / f".{name}.tmp"
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir()
    save_policy(policy, tmp)
    opt_tensors, opt_meta = _flatten_optimizer(optimizer.state_dict())
    save_file(opt_tensors, str(tmp / "optimizer.safetensors"))
    (tmp / "state.json").write_text(json.dumps({**state, "step": step, "optimizer": opt_meta}, indent=1))
    if final.exists():
        shutil.rmtree(final)
    os.replace(tmp, final)
    pointer = root / ".latest.tmp"
    pointer.write_text(name)
    os.replace(pointer, root / "latest")
    kept = {f"step-{k:07d}" for k in retain}
    for old in sorted(p for p in root.glob("step-*") if p.is_dir())[:-KEEP]:
        if old.name not in kept:
            shutil.rmtree(old, ignore_errors=True)
    return final


def latest_checkpoint(run_dir: Path) -> Path | None:
    """The newest complete checkpoint directory of ``run_dir``, or None."""
    pointer = Path(run_dir) / "checkpoints" / "latest"
    if not pointer.is_file():
        return None
    path = pointer.parent / pointer.read_text().strip()
    return path if path.is_dir() else None


def load_training_state(ckpt: Path) -> tuple[dict[str, Any], dict[str, Any]]:
    """``(optimizer state dict, state)`` of a checkpoint directory; the model part loads with
    :func:`~spatialactor_core.checkpoint.load_policy_weights`.

    Raises:
        WeightsError: a file is missing or corrupt (the path is named).
    """
    try:
        opt_tensors = load_file(str(ckpt / "optimizer.safetensors"))
        state = json.loads((ckpt / "state.json").read_text())
    except (OSError, SafetensorError, json.JSONDecodeError, ValueError) as exc:
        raise WeightsError(f"{ckpt}: corrupt or incomplete checkpoint: {exc}") from None
    return _unflatten_optimizer(opt_tensors, state.pop("optimizer")), state
