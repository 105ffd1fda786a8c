"""The policy checkpoint format: ``model.safetensors`` (the state dict) + ``config.json`` (the
resolved pipeline config, its hash, the sha256 of the weights file and the distribution that
provided each slot's kind), each written atomically (temporary file, then ``os.replace``).

Loading verifies the sha256 (checkpoints written before it was recorded load unchecked) and
returns a validated config (:func:`load_config`, :func:`read_model_config`) before anything is built.

A checkpoint saved before a config field existed loads with that field at its default: the recorded
hash is checked against the config as stored (so a hand edit is still caught), and a field the file
lacks is the only difference the validated config may show. A field added to a config must
therefore default to the behaviour from before it existed.
"""

from __future__ import annotations

import json
import logging
from collections.abc import Callable
from pathlib import Path
from typing import Any

import torch
from pydantic import BaseModel, ValidationError
from pydantic_core import to_jsonable_python
from safetensors import SafetensorError
from safetensors.torch import load_file, save_file

from ..atomic import atomic_write
from ..config.base import SLOTS, ModelConfig, PipelineConfig, WeightsRef, config_hash, json_hash
from ..errors import RegistryError, WeightsError
from ..pipeline import SpatialActorPolicy, build_policy
from ..plugins import distribution_of_module
from ..registry import ComponentRegistry, format_validation_error
from .integrity import file_sha256, recorded_sha256, verify_sha256

__all__ = [
    "CONFIG_FILE",
    "WEIGHTS_FILE",
    "kind_providers",
    "load_config",
    "load_policy",
    "load_policy_weights",
    "read_checkpoint_config",
    "read_model_config",
    "save_policy",
]

_log = logging.getLogger(__name__)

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
    meta = {"config_hash": config_hash(policy.config), "pipeline": policy.config.model_dump(mode="json"),
            "providers": kind_providers(policy.config)}  # fmt: skip
    atomic_write(
        directory / WEIGHTS_FILE, lambda p: save_file(tensors, str(p), metadata={"config_hash": meta["config_hash"]})
    )
    meta["sha256"] = {WEIGHTS_FILE: file_sha256(directory / WEIGHTS_FILE)}
    atomic_write(directory / CONFIG_FILE, lambda p: p.write_text(json.dumps(meta, indent=2, sort_keys=True) + "\n"))
    return directory


def kind_providers(cfg: PipelineConfig) -> dict[str, dict[str, str | None]]:
    """Per filled slot: its kind and the distribution (and version) whose config class defines it."""
    out: dict[str, dict[str, str | None]] = {}
    for slot, slot_cfg in cfg.slots().items():
        if slot_cfg is not None:
            dist, version = distribution_of_module(type(slot_cfg).__module__) or (None, None)
            out[slot] = {"kind": slot_cfg.kind, "distribution": dist, "version": version}
    return out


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


def read_model_config(directory: str | Path) -> ModelConfig:
    """The validated model-level settings (views, image size, ...) of a checkpoint; no kind needs
    to be registered to read them.

    Raises:
        WeightsError: ``config.json`` is missing or malformed, or its ``model`` section is invalid.
    """
    raw = read_checkpoint_config(directory)[0]
    try:
        return ModelConfig.model_validate(raw.get("model", {}) if isinstance(raw, dict) else raw)
    except ValidationError as exc:
        raise WeightsError(f"{Path(directory) / CONFIG_FILE}: {format_validation_error(exc, prefix='model')}") from None


def load_config(directory: str | Path, registry: ComponentRegistry) -> PipelineConfig:
    """The validated pipeline config of a checkpoint (kinds from ``registry``), checked against its
    recorded hash.

    Raises:
        WeightsError: ``config.json`` is missing or malformed, or the recorded hash does not match.
        RegistryError: a kind of the checkpoint is not registered; names the distribution that
            provided it when the checkpoint was saved.
    """
    raw, saved_hash = read_checkpoint_config(directory)
    where = Path(directory) / CONFIG_FILE
    if json_hash(raw) != saved_hash:
        raise WeightsError(
            f"{where}: config hash {json_hash(raw)} does not match the recorded {saved_hash} (edited by hand?)"
        )
    try:
        cfg = PipelineConfig.model_validate(raw, context={"registry": registry})
    except RegistryError as exc:
        missing = _missing_kinds(Path(directory), raw, registry)
        hint = f"; {missing}: install it (or stop blocking its plugin)" if missing else ""
        raise RegistryError(f"{where}: {exc}{hint}") from None
    changed, added = _upgrade_diff(raw, cfg)
    if changed:
        raise WeightsError(f"{where}: the stored config does not validate to itself: {_shown(changed)}")
    if added:
        _log.info("%s predates the config fields %s; they take their defaults", where, ", ".join(added))
    return cfg


def load_policy(
    directory: str | Path,
    registry: ComponentRegistry,
    resolve_weights: Callable[[WeightsRef], Path] | None = None,
) -> SpatialActorPolicy:
    """Rebuild a policy from a checkpoint's config (:func:`load_config`) and load its weights.

    Raises:
        WeightsError: as :func:`load_config` and :func:`load_policy_weights`.
        RegistryError: as :func:`load_config`.
    """
    policy = build_policy(load_config(directory, registry), registry, resolve_weights)
    load_policy_weights(policy, directory)
    return policy


def load_policy_weights(policy: SpatialActorPolicy, directory: str | Path, *, check_config: bool = True) -> None:
    """Load a checkpoint's weights into ``policy``, which must have the same architecture.

    Args:
        policy: the policy to load into, in place.
        directory: a directory written by :func:`save_policy`.
        check_config: refuse a checkpoint whose config hash differs from ``policy.config``'s.

    Raises:
        WeightsError: files missing or corrupt (a sha256 that differs from the recorded one), the
            config hash differs, or tensor names or shapes differ; the message names the path and
            the first mismatches.
    """
    directory = Path(directory)
    if check_config:
        saved, saved_hash = read_checkpoint_config(directory)
        current_hash = config_hash(policy.config)
        diff = _upgrade_diff(saved, policy.config)[0] if saved_hash != current_hash else []
        if diff:
            raise WeightsError(
                f"{directory}: checkpoint is of another architecture (config hash {saved_hash}, "
                f"policy {current_hash}): {_shown(diff)}"
            )
    path = directory / WEIGHTS_FILE
    verify_sha256(directory, recorded_sha256(directory / CONFIG_FILE), str(directory / CONFIG_FILE))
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


def _missing_kinds(directory: Path, raw: dict[str, Any], registry: ComponentRegistry) -> str:
    """What the checkpoint needs that no loaded plugin provides, and who provided it when it was saved."""
    try:
        providers = json.loads((directory / CONFIG_FILE).read_text()).get("providers") or {}
    except (OSError, json.JSONDecodeError, AttributeError):
        providers = {}
    parts = []
    for slot, slot_cfg in raw.items():
        kind = slot_cfg.get("kind") if isinstance(slot_cfg, dict) else None
        if kind is not None and slot in SLOTS and kind not in registry.kinds(slot):
            saved = providers.get(slot) or {}
            by = (f"distribution {saved['distribution']!r} {saved.get('version') or ''}".rstrip()
                  if saved.get("distribution") else "a plugin the checkpoint does not record")  # fmt: skip
            parts.append(f"{slot} kind {kind!r} was provided by {by} when it was saved")
    return "; ".join(parts)


def _upgrade_diff(saved: Any, cfg: BaseModel, prefix: str = "") -> tuple[list[str], list[str]]:
    """How ``cfg`` differs from a stored config dict, as (differences, fields the dict lacks).

    A field the dict lacks (a checkpoint older than the field) differs only where ``cfg`` holds a
    value other than the field's default.
    """
    if not isinstance(saved, dict):
        return [f"{prefix.rstrip('.') or 'config'}: {saved!r} (checkpoint) != {_json(cfg)!r} (policy)"], []
    changed, added = [], []
    fields = type(cfg).model_fields
    for name, field in fields.items():
        value, path = getattr(cfg, name), f"{prefix}{name}"
        if name not in saved:
            added.append(path)
            if _json(value) != _json(field.get_default(call_default_factory=True)):
                changed.append(f"{path}: absent (checkpoint, older than the field) != {_json(value)!r} (policy)")
        elif isinstance(value, BaseModel) and isinstance(saved[name], dict):
            sub_changed, sub_added = _upgrade_diff(saved[name], value, f"{path}.")
            changed, added = changed + sub_changed, added + sub_added
        elif saved[name] != _json(value):
            changed.append(f"{path}: {saved[name]!r} (checkpoint) != {_json(value)!r} (policy)")
    removed = [name for name in saved if name not in fields]
    changed += [f"{prefix}{name}: {saved[name]!r} (checkpoint) != absent (policy)" for name in removed]
    return changed, added


def _json(value: Any) -> Any:
    """A config value in the JSON form :func:`save_policy` stores."""
    return value.model_dump(mode="json") if isinstance(value, BaseModel) else to_jsonable_python(value)


def _shown(diff: list[str]) -> str:
    return "; ".join(diff[:5]) + (f"; ... {len(diff) - 5} more" if len(diff) > 5 else "")
