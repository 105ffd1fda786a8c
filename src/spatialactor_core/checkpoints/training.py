"""The training checkpoint format: model and optimizer tensors in safetensors, written atomically.

Layout of a run directory::

    checkpoints/step-0000500/{model.safetensors, config.json, optimizer.safetensors, state.json}
    checkpoints/latest          # name of the newest complete checkpoint

The model part is a policy checkpoint (:mod:`.policy`), so every training checkpoint can be
evaluated directly. A checkpoint directory is written under a temporary name and renamed when
complete, and ``latest`` is replaced atomically afterwards, so a run killed at any point leaves
the previous checkpoint intact. ``config.json`` and ``state.json`` record the sha256 of the two
tensor files, checked on load. ``latest`` is a hint (:func:`~.find.latest_checkpoint` finds the
newest complete checkpoint without it), and a complete checkpoint is never overwritten.
"""

from __future__ import annotations

import json
import os
import re
import shutil
from pathlib import Path
from typing import Any

import torch
from safetensors import SafetensorError
from safetensors.torch import load_file, save_file

from ..errors import WeightsError
from .integrity import file_sha256, verify_sha256
from .policy import CONFIG_FILE, WEIGHTS_FILE, save_policy

__all__ = [
    "KEEP", "LATEST_FILE", "OPTIMIZER_FILE", "STATE_FILE", "STEP_DIR", "flatten_optimizer", "has_files", "is_complete",
    "load_training_state", "save_training_state", "unflatten_optimizer",
]  # fmt: skip

KEEP = 2
OPTIMIZER_FILE = "optimizer.safetensors"
STATE_FILE = "state.json"
LATEST_FILE = "latest"
STEP_DIR = re.compile(r"step-(\d{7,})")
"""The name of a checkpoint directory: ``step-`` and the step, zero-padded to seven digits."""


def flatten_optimizer(state: dict[str, Any]) -> tuple[dict[str, torch.Tensor], dict[str, Any]]:
    """An optimizer's ``state_dict()`` as ``(tensors, JSON-able meta)``, to store without pickle;
    :func:`unflatten_optimizer` inverts it exactly."""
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


def unflatten_optimizer(tensors: dict[str, torch.Tensor], meta: dict[str, Any]) -> dict[str, Any]:
    """The ``state_dict()`` that :func:`flatten_optimizer` split into ``(tensors, meta)``."""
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

    An incomplete directory of the same step (a crash, a corrupt file) is replaced; a complete one
    is never overwritten, not even by the same step: a run that reaches a step it already saved
    was not resumed from its newest checkpoint, and its state may differ from the saved one.

    Raises:
        WeightsError: a complete checkpoint of ``step`` exists (the directory is named).
    """
    root = Path(run_dir) / "checkpoints"
    root.mkdir(parents=True, exist_ok=True)
    name = f"step-{step:07d}"
    final, tmp = root / name, root / f".{name}.tmp"
    if final.exists() and is_complete(final):
        raise WeightsError(
            f"{final}: a complete checkpoint of step {step} exists; refusing to overwrite it "
            "(resume the run from its newest checkpoint, or use another runs directory)"
        )
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir()
    save_policy(policy, tmp)
    opt_tensors, opt_meta = flatten_optimizer(optimizer.state_dict())
    save_file(opt_tensors, str(tmp / OPTIMIZER_FILE))
    digests = {OPTIMIZER_FILE: file_sha256(tmp / OPTIMIZER_FILE)}
    (tmp / STATE_FILE).write_text(
        json.dumps({**state, "step": step, "optimizer": opt_meta, "sha256": digests}, indent=1)
    )
    if final.exists():
        shutil.rmtree(final)
    os.replace(tmp, final)
    pointer = root / f".{LATEST_FILE}.tmp"
    pointer.write_text(name)
    os.replace(pointer, root / LATEST_FILE)
    kept = {f"step-{k:07d}" for k in retain}
    for old in sorted(p for p in root.glob("step-*") if p.is_dir())[:-KEEP]:
        if old.name not in kept:
            shutil.rmtree(old, ignore_errors=True)
    return final


def load_training_state(ckpt: Path) -> tuple[dict[str, Any], dict[str, Any]]:
    """``(optimizer state dict, state)`` of a checkpoint directory; the model part loads with
    :func:`~.policy.load_policy_weights`.

    Raises:
        WeightsError: a file is missing or corrupt (the path is named).
    """
    try:
        state = json.loads((ckpt / STATE_FILE).read_text())
        verify_sha256(ckpt, state.pop("sha256", {}), str(ckpt / STATE_FILE))
        opt_tensors = load_file(str(ckpt / OPTIMIZER_FILE))
    except (OSError, SafetensorError, json.JSONDecodeError, ValueError, AttributeError) as exc:
        raise WeightsError(f"{ckpt}: corrupt or incomplete checkpoint: {exc}") from None
    return unflatten_optimizer(opt_tensors, state.pop("optimizer")), state


def has_files(ckpt: Path) -> bool:
    """The four files of a training checkpoint are there."""
    return all((ckpt / f).is_file() for f in (WEIGHTS_FILE, CONFIG_FILE, OPTIMIZER_FILE, STATE_FILE))


def is_complete(ckpt: Path) -> bool:
    """All four files are there, the JSON parses and the tensor files match their recorded sha256
    (checkpoints older than the record: their files exist)."""
    if not has_files(ckpt):
        return False
    try:
        for meta_file in (CONFIG_FILE, STATE_FILE):
            digests = json.loads((ckpt / meta_file).read_text()).get("sha256", {})
            verify_sha256(ckpt, digests, str(ckpt / meta_file))
    except (OSError, ValueError, AttributeError, WeightsError):
        return False
    return True
