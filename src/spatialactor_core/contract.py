"""The contract every kind keeps, as a kit that a plugin author runs on their own kinds.

For each kind: ``tiny()`` returns its config class, and that config builds on the CPU in under a
second into an instance of the slot's interface; the forward on tiny inputs matches the declared
feature specs and produces no NaN; gradients reach every trainable parameter (a ``frozen`` depth
expert has none); the state dict round-trips through safetensors; and a seeded build + forward is
deterministic. Run it on any installed kind as ``spatialactor check [KIND ...] [--dist NAME]``, or
in a plugin's own test suite as ``pytest --spatialactor-dist NAME`` (the ``spatialactor_pytest``
plugin); the project's ``tests/contracts`` runs it over every installed kind.
"""

from __future__ import annotations

import importlib.metadata as md
import re
import tempfile
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import torch

from .build import BuildContext
from .catalog import Catalog
from .config.base import ModelConfig
from .errors import ContractError
from .geometry import unproject_depth
from .interfaces import HeadOutput, check_pyramid
from .plugins import ENTRY_POINT_GROUP
from .registry import KindEntry
from .testing import tiny_observation

__all__ = ["MODEL", "check_kind", "run_checks", "select_kinds"]

MODEL = ModelConfig(image_size=32, width=48, heads=4, view_layers=1, scene_layers=1, neck_width=16, token_stride=8)
B, V, H = 2, 2, 32
BUILD_SECONDS = 1.0


def select_kinds(catalog: Catalog, kinds: Sequence[str] = (), dist: str | None = None) -> list[KindEntry]:
    """The kinds to check: those named (``KIND`` or ``SLOT.KIND``), those of distribution ``dist``,
    both (the named kinds must then be ``dist``'s), or, with neither, every registered kind.

    Raises:
        ContractError: a named kind is not registered, ``dist`` is not installed, declares no
            plugin, or one of its plugins failed to load or is blocked, or it registers no kind.
    """
    entries = list(catalog.components.all_kinds())
    if dist is not None:
        plugins = _plugins_of(catalog, dist)
        entries = [e for e in entries if e.plugin in plugins]
        if not entries:
            raise ContractError(f"distribution {dist!r} (plugins {', '.join(sorted(plugins))}) registers no kind")
    if not kinds:
        return entries
    chosen = []
    for name in kinds:
        found = [e for e in entries if name in (e.kind, f"{e.slot}.{e.kind}")]
        if not found:
            valid = ", ".join(f"{e.slot}.{e.kind}" for e in entries) or "none"
            failed = "".join(f"; {err}" for err in catalog.report.failed)
            by = f" by {dist!r}" if dist else ""
            raise ContractError(f"kind {name!r} is not registered{by}; kinds: {valid}{failed}")
        chosen += [e for e in found if e not in chosen]
    return chosen


def _plugins_of(catalog: Catalog, dist: str) -> set[str]:
    """The plugin names of distribution ``dist``, all loaded (else a ContractError says why not)."""
    norm = _normalize(dist)
    plugins = {i.name for i in catalog.report.loaded if _normalize(i.distribution) == norm}
    try:
        found = md.distribution(dist)
    except md.PackageNotFoundError:
        if not plugins:
            raise ContractError(f"distribution {dist!r} is not installed") from None
    else:
        declared = {ep.name for ep in found.entry_points if ep.group == ENTRY_POINT_GROUP}
        for err in catalog.report.failed:
            if err.plugin in declared:
                raise ContractError(f"distribution {dist!r}: {err}")
        blocked = sorted(declared & set(catalog.report.blocked))
        if blocked:
            raise ContractError(f"distribution {dist!r}: plugin(s) {', '.join(blocked)} blocked by --no-plugin")
        plugins |= declared
    if not plugins:
        raise ContractError(f"distribution {dist!r} declares no {ENTRY_POINT_GROUP!r} entry point")
    return plugins


def _normalize(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()


def run_checks(catalog: Catalog, entries: Sequence[KindEntry]) -> list[tuple[KindEntry, str | None]]:
    """Check each kind; ``(kind, None)`` when it passes, else ``(kind, the failure message)``."""
    results: list[tuple[KindEntry, str | None]] = []
    for entry in entries:
        with tempfile.TemporaryDirectory(prefix="spatialactor-check-") as tmp:
            try:
                check_kind(catalog, entry, Path(tmp))
                results.append((entry, None))
            except ContractError as exc:
                results.append((entry, str(exc)))
    return results


def check_kind(catalog: Catalog, entry: KindEntry, workdir: Path) -> None:
    """Check one kind against its slot's contract (see the module docstring).

    Raises:
        ContractError: the first broken rule, naming the kind, its plugin and distribution.
    """
    _step(entry, "build", lambda: _build(catalog, entry))  # warm imports of the upstream library
    torch.manual_seed(0)
    start = time.perf_counter()
    module, upstream = _step(entry, "build", lambda: _build(catalog, entry))
    seconds = time.perf_counter() - start
    _require(entry, seconds < BUILD_SECONDS, f"its tiny() variant took {seconds:.2f} s to build, over {BUILD_SECONDS}")

    outputs = _step(entry, "forward", lambda: _run(entry, module, upstream))
    for out in outputs:
        _require(entry, bool(torch.isfinite(out).all()), "non-finite output on tiny inputs")
    trainable = [n for n, p in module.named_parameters() if p.requires_grad]
    if entry.slot == "depth_expert" and module.frozen:
        _require(entry, not trainable, f"frozen, yet parameters {trainable[:5]} take gradients")
    if trainable:
        graded = [o for o in outputs if o.requires_grad]
        _require(entry, bool(graded), f"has trainable parameters {trainable[:5]}, but no output takes a gradient")
        _step(entry, "backward", lambda: sum(o.float().square().mean() for o in graded).backward())
        missing = [n for n, p in module.named_parameters() if p.requires_grad and p.grad is None]
        _require(entry, not missing, f"no gradient reaches {missing[:5]}")

    from safetensors.torch import load_file, save_file  # the state dict saves without aliased tensors

    path = workdir / "kind.safetensors"
    _step(entry, "safetensors round trip", lambda: save_file(
        {k: v.detach().contiguous() for k, v in module.state_dict().items()}, str(path)))  # fmt: skip
    _step(entry, "strict load_state_dict", lambda: module.load_state_dict(load_file(str(path)), strict=True))

    torch.manual_seed(0)
    again = _step(entry, "seeded rebuild", lambda: _run(entry, *_build(catalog, entry)))
    for a, b in zip(outputs, again, strict=True):
        _require(entry, torch.equal(a.detach(), b.detach()), "a seeded build + forward is not deterministic")


def _require(entry: KindEntry, ok: bool, what: str) -> None:
    if not ok:
        raise ContractError(f"{entry.origin}: {what}")


def _step(entry: KindEntry, what: str, fn: Callable[[], Any]) -> Any:
    """``fn()``; any exception becomes a ContractError naming the kind and the step."""
    try:
        return fn()
    except ContractError:
        raise
    except Exception as exc:  # noqa: BLE001 - every failure of a plugin's code is reported, by kind
        msg = str(exc) if entry.origin in str(exc) else f"{entry.origin}: {what}: {type(exc).__name__}: {exc}"
        raise ContractError(msg) from exc


def _default(catalog: Catalog, slot: str, preferred: str) -> Any:
    kinds = catalog.components.kinds(slot)
    entry = catalog.components.entry(slot, preferred if preferred in kinds else kinds[0])
    return entry.build(entry.tiny(), BuildContext(MODEL))


def _build(catalog: Catalog, entry: KindEntry) -> tuple[torch.nn.Module, dict[str, Any]]:
    """The kind's tiny module and, for a fusion gate, the tiny upstream modules that feed it."""
    specs: dict[str, Any] = {}
    upstream: dict[str, Any] = {}
    if entry.slot == "fusion":
        upstream["geometry"] = geo = _default(catalog, "geometry", "depth_resnet")
        specs["geometry"] = geo.feature_specs
        upstream["expert"] = None
        if "depth_expert" in entry.config_cls.requires or catalog.components.kinds("depth_expert"):
            upstream["expert"] = expert = _default(catalog, "depth_expert", "depth_anything_v2")
            specs["depth_expert"] = expert.feature_specs
    return entry.build(entry.tiny(), BuildContext(MODEL, specs)), upstream


def _run(entry: KindEntry, module: torch.nn.Module, upstream: dict[str, Any]) -> list[torch.Tensor]:
    """Forward the module on tiny inputs; return every output tensor."""
    obs = tiny_observation(B=B, V=V, H=H, W=H, seed=0)
    rgb, depth = obs.rgb.flatten(0, 1), obs.depth.flatten(0, 1)  # (B*V, C, H, W)
    xyz = unproject_depth(depth, obs.intrinsics.flatten(0, 1), obs.cam_to_world.flatten(0, 1))  # (B*V, 3, H, W)
    owner = f"{entry.slot}.{entry.kind}"
    if entry.slot == "semantic":
        feats = module(rgb)
        check_pyramid(feats, module.feature_specs, (H, H), owner=owner)
        tokens, mask = module.encode_text(obs.instruction, rgb.device)
        _require(entry, tokens.shape[0] == B and tokens.shape[-1] == module.text_dim and mask.shape == tokens.shape[:2],
                 f"encode_text gave tokens {tuple(tokens.shape)} and mask {tuple(mask.shape)}, expected (B={B}, L, "
                 f"text_dim={module.text_dim}) and (B, L)")  # fmt: skip
        return [*feats.values(), tokens]
    if entry.slot in ("geometry", "depth_expert", "fusion"):
        if entry.slot == "geometry":
            feats = module(depth, xyz, rgb)
        elif entry.slot == "depth_expert":
            feats = module(rgb)
        else:
            expert = upstream["expert"](rgb) if upstream["expert"] is not None else None
            feats = module(upstream["geometry"](depth, xyz, rgb), expert)
        check_pyramid(feats, module.feature_specs, (H, H), owner=owner)
        return list(feats.values())
    if entry.slot == "posenc":
        n, grid = B * V, (H // MODEL.token_stride, H // MODEL.token_stride)
        tokens = torch.randn(n, grid[0] * grid[1], MODEL.width, generator=torch.Generator().manual_seed(1))
        pts = torch.randn(n, grid[0] * grid[1], 3, generator=torch.Generator().manual_seed(2))
        out = module(tokens, pts, grid)
        _require(entry, out.shape == tokens.shape, f"returned {tuple(out.shape)} for tokens {tuple(tokens.shape)}")
        return [out]
    h = H // MODEL.token_stride  # head
    tokens = torch.randn(B, V, MODEL.width, h, h, generator=torch.Generator().manual_seed(3))
    out = module(tokens, obs, target_xyz=obs.cam_to_world[:, 0, :3, 3] * 0.0)
    _require(entry, isinstance(out, HeadOutput) and out.heatmap_logits.shape[:2] == (B, V),
             f"forward returned {type(out).__name__}, expected a HeadOutput, heatmaps (B={B}, V={V}, ...)")  # fmt: skip
    return [out.heatmap_logits, out.rot_logits, out.gripper_logits, out.collision_logits]
