"""Policy checkpoints: ``model.safetensors`` (the state dict) + ``config.json`` (the resolved
pipeline config and its hash), each written atomically (temporary file, then ``os.replace``)."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import torch
from safetensors import SafetensorError
from safetensors.torch import load_file, save_file

from .atomic import atomic_write
from .config.base import PipelineConfig, WeightsRef, config_hash
from .errors import WeightsError
from .pipeline import SpatialActorPolicy, build_policy
from .registry import ComponentRegistry

__all__ = [
    "CONFIG_FILE",
    "WEIGHTS_FILE",
    "load_policy",
    "load_policy_weights",
    "read_checkpoint_config",
    "save_policy",
]

WEIGHTS_FILE = "model.safetensors"
CONFIG_FILE = "config.json"


def save_policy(policy: SpatialActorPolicy, directory: str | Path) -> Path:
    """Write ``policy``'s weights and resolved config to ``directory`` (created if needed).

    Returns:
        The directory.
    """
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    tensors = {k: v.detach().to("cpu").contiguous() for k, v in policy.state_dict().items()}
    meta = {"config_hash": config_hash(policy.config), "pipeline": policy.config.model_dump(mode="json")}
    atomic_write(
        directory / WEIGHTS_FILE, lambda p: save_file(tensors, str(p), metadata={"config_hash": meta["config_hash"]})
    )
    atomic_write(directory / CONFIG_FILE, lambda p: p.write_text(json.dumps(meta, indent=2, sort_keys=True) + "\n"))
    return directory


def read_checkpoint_config(directory: str | Path) -> tuple[dict[str, Any], str]:
    """The raw resolved pipeline config of a checkpoint and its recorded hash.

    Raises:
        WeightsError: ``config.json`` is missing or malformed.
    """
    path = Path(directory) / CONFIG_FILE
    try:
        meta = json.loads(path.read_text())
        return meta["pipeline"], meta["config_hash"]
    except OSError as exc:
        raise WeightsError(f"{path}: cannot read checkpoint config: {exc.strerror}") from None
    except (json.JSONDecodeError, KeyError, TypeError) as exc:
        raise WeightsError(f"{path}: malformed checkpoint config ({type(exc).__name__}: {exc})") from None


def _config_diff(saved: dict[str, Any], current: dict[str, Any], prefix: str = "") -> list[str]:
    """Dotted paths whose values differ between two config dicts."""
    out = []
    for key in sorted(set(saved) | set(current)):
        a, b = saved.get(key), current.get(key)
        if isinstance(a, dict) and isinstance(b, dict):
            out += _config_diff(a, b, f"{prefix}{key}.")
        elif a != b:
            out.append(f"{prefix}{key}: {a!r} (checkpoint) != {b!r} (policy)")
    return out


def load_policy_weights(policy: SpatialActorPolicy, directory: str | Path, *, check_config: bool = True) -> None:
    """Load a checkpoint's weights into ``policy``, which must have the same architecture.

    Args:
        policy: the policy to load into, in place.
        directory: a directory written by :func:`save_policy`.
        check_config: refuse a checkpoint whose config hash differs from ``policy.config``'s.

    Raises:
        WeightsError: files missing or corrupt, the config hash differs, or tensor names or shapes
            differ; the message names the path and the first mismatches.
    """
    directory = Path(directory)
    if check_config:
        saved, saved_hash = read_checkpoint_config(directory)
        current_hash = config_hash(policy.config)
        if saved_hash != current_hash:
            diff = _config_diff(saved, policy.config.model_dump(mode="json"))
            shown = "; ".join(diff[:5]) + (f"; ... {len(diff) - 5} more" if len(diff) > 5 else "")
            raise WeightsError(
                f"{directory}: checkpoint is of another architecture (config hash {saved_hash}, "
                f"policy {current_hash}): {shown or 'configs differ'}"
            )
    path = directory / WEIGHTS_FILE
    try:
        tensors = load_file(str(path))
    except (OSError, SafetensorError) as exc:
        raise WeightsError(f"{path}: cannot read weights: {exc}") from None
    expected = policy.state_dict()
    problems = [f"missing {k} {tuple(v.shape)}" for k, v in expected.items() if k not in tensors]
    problems += [f"unexpected {k} {tuple(v.shape)}" for k, v in tensors.items() if k not in expected]
    problems += [
        f"{k}: checkpoint {tuple(tensors[k].shape)} != policy {tuple(v.shape)}"
        for k, v in expected.items()
        if k in tensors and tensors[k].shape != v.shape
    ]
    if problems:
        shown = "; ".join(problems[:5]) + (f"; ... {len(problems) - 5} more" if len(problems) > 5 else "")
        raise WeightsError(f"{path}: tensors do not match the policy ({len(problems)} mismatches): {shown}")
    with torch.no_grad():
        policy.load_state_dict(tensors, strict=True)


def load_policy(
    directory: str | Path,
    registry: ComponentRegistry,
    resolve_weights: Callable[[WeightsRef], Path] | None = None,
) -> SpatialActorPolicy:
    """Rebuild a policy from a checkpoint's resolved config (kinds from ``registry``) and load its weights.

    Raises:
        WeightsError: as :func:`load_policy_weights`, or the recorded hash does not match the config.
    """
    raw, saved_hash = read_checkpoint_config(directory)
    cfg = PipelineConfig.model_validate(raw, context={"registry": registry})
    if config_hash(cfg) != saved_hash:
        raise WeightsError(
            f"{Path(directory) / CONFIG_FILE}: config hash {config_hash(cfg)} does not match the recorded "
            f"{saved_hash} (edited by hand, or a plugin changed its defaults)"
        )
    policy = build_policy(cfg, registry, resolve_weights)
    load_policy_weights(policy, directory)
    return policy
