"""``KeyframeDataset``: every (episode, keyframe) pair of a demo dataset as a training sample.

A sample is the observation rendered *before* keyframe ``k`` paired with keyframe ``k``'s target
(layout on disk: :mod:`spatialactor_core.sim.episode_store`). Arrays are converted to project
conventions by :func:`spatialactor_core.sensors.raw_to_observation`, the same function that
converts live captures, so training and evaluation see identical units and frames.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import Tensor
from torch.utils.data import Dataset

from ..errors import ConfigError, SpatialActorError
from ..interfaces.types import Observation
from ..sensors import raw_to_observation
from ..suites import suite_task_ids

__all__ = ["DatasetError", "KeyframeDataset", "collate", "generation_of"]


class DatasetError(SpatialActorError, FileNotFoundError):
    """The dataset directory is missing, empty or malformed."""


class KeyframeDataset(Dataset):
    """Torch dataset over all ``(episode, keyframe)`` pairs under ``root``.

    Each item is a dict: ``rgb (V,3,H,W)`` float in [0, 1], ``depth (V,1,H,W)`` metres,
    ``intrinsics (V,3,3)``, ``cam_to_world (V,4,4)`` (OpenCV camera -> robot base), ``proprio (P,)``,
    ``instruction: str``, ``task: str``, ``variation: int``, ``target_xyz (3,)``,
    ``target_quat (4,)`` wxyz, ``gripper_open: bool``, ``ignore_collision: bool``,
    ``keyframe_index: int`` (position of the keyframe in its episode), ``episode_id: str``.

    Args:
        root: dataset directory written by ``generate_demos``.
        tasks: keep only these task ids (default: all).
        demos_per_task: keep only the first this many episodes of each task, taken round-robin
            over variations (slot 0 of every variation, then slot 1, ...), so a smaller set is a
            prefix of a larger one and covers the variations evenly.
        in_memory: keep each episode's arrays (uint8 RGB, int16 depth, as stored) in memory after
            the first read, instead of opening its h5 file for every sample.
        views: keep only these cameras, in this order, by the names each episode records
            (``meta.json`` ``views``); default: every view as stored.

    Every episode is checked when the dataset is opened, cheaply (no image is read): its
    ``meta.json`` parses and has the fields a sample reads, and its ``keyframes.h5`` opens and holds
    every dataset with one entry per keyframe; a corrupt ``manifest.json`` is refused too.

    Raises:
        DatasetError: naming the path, when it does not exist or holds no keyframes, or when
            ``views`` is given and an episode records no camera names; naming the episode, when its
            ``meta.json`` or ``keyframes.h5`` is truncated, empty, corrupt or inconsistent.
        ConfigError: ``views`` is empty or names a camera the dataset lacks (``model.views``, the
            bad names and the available ones are named).
    """

    def __init__(
        self,
        root: str | Path,
        tasks: list[str] | None = None,
        demos_per_task: int | None = None,
        *,
        in_memory: bool = True,
        views: Sequence[str] | None = None,
    ) -> None:
        self.root = Path(root)
        if views is not None and not views:
            raise ConfigError("model.views is empty; name at least one camera of the dataset")
        self.in_memory = in_memory
        self._arrays: dict[Path, dict[str, np.ndarray]] = {}
        if not self.root.is_dir():
            raise DatasetError(f"dataset directory {self.root} does not exist")
        manifest = _read_manifest(self.root)  # a corrupt manifest is named now, not skipped by the fingerprint
        self._generation_fields = generation_of(manifest)
        episodes = sorted(
            (p.parent for p in (self.root / "episodes").glob("*/*/meta.json") if not p.parent.name.startswith(".tmp-")),
            key=_episode_order,
        )
        self._items: list[tuple[Path, int, dict[str, Any]]] = []
        self._views: dict[Path, list[int] | slice] = {}
        self._episodes: list[tuple[Path, dict[str, Any]]] = []
        taken: dict[str, int] = {}
        for ep in episodes:
            meta = _read_meta(ep)
            if tasks is not None and meta["task"] not in tasks:
                continue
            if demos_per_task is not None and taken.get(meta["task"], 0) >= demos_per_task:
                continue
            taken[meta["task"]] = taken.get(meta["task"], 0) + 1
            if not (ep / "keyframes.h5").is_file():
                raise DatasetError(f"episode {ep} has meta.json but no keyframes.h5")
            _check_episode(ep, meta)
            self._views[ep / "keyframes.h5"] = slice(None) if views is None else _view_indices(ep, meta, views)
            self._episodes.append((ep, meta))
            for k in range(int(meta["num_keyframes"])):
                self._items.append((ep / "keyframes.h5", k, meta))
        if not self._items:
            which = f" for tasks {tasks}" if tasks is not None else ""
            raise DatasetError(f"dataset {self.root} has no keyframes{which} (expected episodes/<task>/<episode>/keyframes.h5)")

    def __len__(self) -> int:
        return len(self._items)

    @property
    def episode_ids(self) -> list[str]:
        return sorted({m["episode_id"] for _, _, m in self._items})

    @property
    def fingerprint(self) -> str:
        """16 hex digits that change when the selected data does: a sha256 over the manifest's
        generation fields (format, seed0, camera_rig, exact) and, per episode, its ``meta.json``
        (id, task, variation, seed, keyframes; timing left out) and the size of its
        ``keyframes.h5``. Cheap: no h5 bytes are read, and the dataset's path is not part of it."""
        generation = self._generation()
        episodes = [
            [{k: v for k, v in meta.items() if k != "seconds"}, (ep / "keyframes.h5").stat().st_size]
            for ep, meta in self._episodes
        ]
        blob = json.dumps({"manifest": generation, "episodes": episodes}, sort_keys=True, default=str)
        return hashlib.sha256(blob.encode()).hexdigest()[:16]

    def _generation(self) -> dict[str, Any]:
        """The manifest's generation fields that both :attr:`fingerprint` and :attr:`recipe` cover
        (read once, with the episodes, when the dataset was opened)."""
        return dict(self._generation_fields)

    @property
    def recipe(self) -> str:
        """16 hex digits naming the selected demos by how they were made, not by what the simulation
        gave: the manifest's generation fields and, per episode, its task and name (variation, slot
        and seed). Equal recipes are the same demos up to the floating-point results of the machine
        that simulated and rendered them, keyframe counts included (the 41 held-out demos of one
        command gave 158 keyframes on one EPYC machine and 159 on another); run records
        (``experiments.records``) are keyed by it, so that a campaign carries from one machine to
        another, while a run directory keeps the exact :attr:`fingerprint`."""
        listing = self.recipe_listing()
        named = {"manifest": listing["manifest"], "episodes": [[t, name] for t, name, _ in listing["episodes"]]}
        blob = json.dumps(named, sort_keys=True, default=str)
        return hashlib.sha256(blob.encode()).hexdigest()[:16]

    def recipe_listing(self) -> dict[str, Any]:
        """The selected demos as :attr:`recipe` names them, with what the simulation gave each:
        ``{"manifest": generation fields, "episodes": [[task, episode name, keyframes], ...]}``
        (run records keep it, to say how another machine's demos differ)."""
        episodes = [[meta["task"], ep.name, int(meta["num_keyframes"])] for ep, meta in self._episodes]
        return {"manifest": self._generation(), "episodes": episodes}

    @classmethod
    def for_data(cls, root: str | Path, data: Any, views: Sequence[str] | None = None) -> KeyframeDataset:
        """The keyframes a :class:`~spatialactor_core.config.experiment.DataConfig` selects from ``root``:
        the tasks of ``data.suite`` (or ``data.tasks``, which must belong to it), every one of which
        the dataset must hold, with the cameras ``views`` (``model.views``).

        Raises:
            ConfigError: an unknown suite, or ``data.tasks`` outside it. DatasetError: the dataset
                lacks a selected task (see also :class:`KeyframeDataset`).
        """
        try:
            suite = suite_task_ids(data.suite)
        except ValueError as exc:
            raise ConfigError(f"data.suite: {exc}") from None
        outside = [t for t in data.tasks or () if t not in suite]
        if outside:
            raise ConfigError(f"data.tasks {outside} are not tasks of data.suite={data.suite!r}: {', '.join(suite)}")
        tasks = list(data.tasks) if data.tasks else suite
        present = sorted({p.parent.parent.name for p in Path(root).glob("episodes/*/*/meta.json")
                          if not p.parent.name.startswith(".tmp-")})  # fmt: skip
        missing = [t for t in tasks if t not in present]
        if present and missing:
            raise DatasetError(
                f"dataset {root} has no episodes of {', '.join(missing)} (data.suite={data.suite!r}"
                f"{', data.tasks' if data.tasks else ''}); it has: {', '.join(present)}"
            )
        return cls(root, tasks=tasks, demos_per_task=data.demos_per_task, views=views)

    def keyframe_index(self) -> list[tuple[str, str, int]]:
        """``(task, instruction, keyframe index within its demo)`` of every item, in item order."""
        return [(str(meta["task"]), str(meta["instruction"]), k) for _, k, meta in self._items]

    def target_positions(self) -> list[tuple[str, np.ndarray]]:
        """``(task, target_xyz)`` of every keyframe, read without the images."""
        import h5py

        out = []
        for path, k, meta in self._items:
            if path in self._arrays:
                xyz = self._arrays[path]["target_xyz"][k]
            else:
                try:
                    with h5py.File(path, "r") as f:
                        xyz = f["target_xyz"][k]
                except OSError as exc:
                    raise _corrupt_h5(path.parent, exc) from None
            out.append((str(meta["task"]), np.asarray(xyz, dtype=np.float64)))
        return out

    def recorded_workspaces(self) -> dict[str, tuple[tuple[float, ...], tuple[float, ...]]]:
        """Per task, the box containing the workspaces its episodes recorded (robot-base frame);
        tasks whose episodes predate the record are left out."""
        boxes: dict[str, list[np.ndarray]] = {}
        for _, _, meta in self._items:
            if "workspace_bounds" in meta:
                boxes.setdefault(str(meta["task"]), []).append(np.asarray(meta["workspace_bounds"], dtype=np.float64))
        stacked = {task: np.stack(b) for task, b in boxes.items()}  # (N, 2, 3) per task
        return {task: (tuple(b[:, 0].min(0).tolist()), tuple(b[:, 1].max(0).tolist())) for task, b in stacked.items()}

    def _episode_arrays(self, path: Path) -> Any:
        """The episode's h5 datasets: cached numpy arrays, or the open file (closed by the caller)."""
        import h5py

        if path in self._arrays:
            return contextlib.nullcontext(self._arrays[path])
        try:
            if not self.in_memory:
                return h5py.File(path, "r")
            with h5py.File(path, "r") as f:
                self._arrays[path] = {name: f[name][()] for name in _FIELDS}
        except DatasetError:
            raise
        except OSError as exc:  # checked when the dataset was opened, so damaged since, or in its data
            raise _corrupt_h5(path.parent, exc) from None
        return contextlib.nullcontext(self._arrays[path])

    def __getitem__(self, i: int) -> dict[str, Any]:
        path, k, meta = self._items[i]
        try:
            return self._item(path, k, meta)
        except DatasetError:
            raise
        except OSError as exc:  # a chunk of the h5 file that cannot be read (the open-time check reads no data)
            raise _corrupt_h5(path.parent, exc) from None

    def _item(self, path: Path, k: int, meta: dict[str, Any]) -> dict[str, Any]:
        v = self._views[path]
        with self._episode_arrays(path) as f:
            obs = raw_to_observation(
                f["rgb"][k][v], f["depth_mm"][k][v], f["intrinsics"][k][v], f["cam_to_world"][k][v], f["proprio"][k]
            )
            item: dict[str, Any] = dict(obs)
            item.update(
                instruction=str(meta["instruction"]),
                task=str(meta["task"]),
                variation=int(meta["variation"]),
                target_xyz=torch.as_tensor(np.asarray(f["target_xyz"][k])),
                target_quat=torch.as_tensor(np.asarray(f["target_quat"][k])),
                gripper_open=bool(f["gripper_open"][k]),
                ignore_collision=bool(f["ignore_collision"][k]),
                keyframe_index=k,
                episode_id=str(meta["episode_id"]),
            )
        return item


_FIELDS = (
    "rgb", "depth_mm", "intrinsics", "cam_to_world", "proprio", "target_xyz", "target_quat", "gripper_open",
    "ignore_collision",
)  # fmt: skip
"""The per-keyframe datasets of ``keyframes.h5`` a sample reads."""

_META_KEYS = ("task", "num_keyframes", "episode_id", "instruction", "variation")
"""The ``meta.json`` fields a sample reads."""

_TRAILING = {"rgb": 4, "depth_mm": 3, "intrinsics": 3, "cam_to_world": 3, "proprio": 1, "target_xyz": 1,
             "target_quat": 1, "gripper_open": 0, "ignore_collision": 0}  # fmt: skip
"""Dimensions after the keyframe axis of each dataset of ``keyframes.h5``."""

_FIXED = {"intrinsics": (3, 3), "cam_to_world": (4, 4), "target_xyz": (3,), "target_quat": (4,)}
"""Trailing shapes that never vary (after the view axis for the cameras)."""

REGENERATE = "delete the episode directory and re-run `spatialactor demos` to regenerate it"


def generation_of(manifest: dict[str, Any]) -> dict[str, Any]:
    """The generation fields of a demo set's manifest (``format``, ``seed0``, ``camera_rig``,
    ``exact``): what its :attr:`~KeyframeDataset.fingerprint` and :attr:`~KeyframeDataset.recipe`
    cover, and what run records compare to tell two machines' demo sets apart."""
    return {k: manifest.get(k) for k in ("format", "seed0", "camera_rig", "exact")}


def _read_manifest(root: Path) -> dict[str, Any]:
    """``manifest.json`` of a dataset; {} when there is none (datasets written by hand).

    Raises:
        DatasetError: it exists but is not a JSON object (truncated, zero bytes, garbage); names it.
    """
    path = Path(root) / "manifest.json"
    if not path.exists():
        return {}
    try:
        manifest = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise DatasetError(f"{path} is corrupt or truncated ({_reason(exc)}); restore it, or regenerate the "
                           "dataset with `spatialactor demos`") from None  # fmt: skip
    if not isinstance(manifest, dict):
        raise DatasetError(f"{path} is not a JSON object (got {type(manifest).__name__})")
    return manifest


def _read_meta(ep: Path) -> dict[str, Any]:
    """An episode's ``meta.json``, which must parse to an object naming its task.

    Raises:
        DatasetError: naming the episode, when it is truncated, empty, garbage or lacks ``task``.
    """
    try:
        meta = json.loads((ep / "meta.json").read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise DatasetError(f"episode {ep}: meta.json is corrupt or truncated ({_reason(exc)}); {REGENERATE}") from None
    if not isinstance(meta, dict) or not isinstance(meta.get("task"), str):
        raise DatasetError(f"episode {ep}: meta.json is not an episode record (no 'task'); {REGENERATE}")
    return meta


def _check_episode(ep: Path, meta: dict[str, Any]) -> None:
    """Cheap consistency checks of one episode, without reading any image: ``meta.json`` has the
    fields a sample reads, and ``keyframes.h5`` opens and holds every dataset, with one entry per
    keyframe of ``meta.json`` and the same views and image size in every camera dataset.

    Raises:
        DatasetError: naming the episode and what is wrong.
    """
    import h5py

    missing = [k for k in _META_KEYS if k not in meta]
    if missing:
        raise DatasetError(f"episode {ep}: meta.json lacks {', '.join(missing)}; {REGENERATE}")
    n = meta["num_keyframes"]
    if not isinstance(n, int) or isinstance(n, bool) or n < 1:
        raise DatasetError(f"episode {ep}: meta.json num_keyframes={n!r} is not a positive integer; {REGENERATE}")
    path = ep / "keyframes.h5"
    try:
        with h5py.File(path, "r") as f:
            absent = [name for name in _FIELDS if not isinstance(f.get(name), h5py.Dataset)]
            if absent:
                raise DatasetError(f"episode {ep}: keyframes.h5 lacks the dataset(s) {', '.join(absent)}; {REGENERATE}")
            shapes = {name: tuple(f[name].shape) for name in _FIELDS}
    except DatasetError:
        raise
    except OSError as exc:
        raise _corrupt_h5(ep, exc) from None
    problems = [f"{name} {shape}" for name, shape in shapes.items() if len(shape) != 1 + _TRAILING[name]]
    problems += [f"{name} {shape}" for name, shape in shapes.items()
                 if name in _FIXED and shape[-len(_FIXED[name]) :] != _FIXED[name]]  # fmt: skip
    if problems:
        raise DatasetError(f"episode {ep}: keyframes.h5 has malformed dataset(s): {', '.join(problems)}; {REGENERATE}")
    lengths = {name: shape[0] for name, shape in shapes.items()}
    if set(lengths.values()) != {n}:
        wrong = ", ".join(f"{name} {k}" for name, k in lengths.items() if k != n)
        raise DatasetError(f"episode {ep}: meta.json has {n} keyframes but keyframes.h5 has {wrong}; {REGENERATE}")
    cams = {name: shapes[name][1] for name in ("rgb", "depth_mm", "intrinsics", "cam_to_world")}
    names = meta.get("views")
    if len(set(cams.values())) != 1 or (isinstance(names, list) and len(names) != shapes["rgb"][1]):
        listed = f"; meta.json views {names}" if isinstance(names, list) else ""
        raise DatasetError(f"episode {ep}: keyframes.h5 camera datasets disagree on the number of views "
                           f"({', '.join(f'{k} {v}' for k, v in cams.items())}{listed}); {REGENERATE}")  # fmt: skip
    if shapes["rgb"][2:4] != shapes["depth_mm"][2:4]:
        raise DatasetError(f"episode {ep}: keyframes.h5 rgb images {shapes['rgb'][2:4]} and depth images "
                           f"{shapes['depth_mm'][2:4]} differ in size; {REGENERATE}")  # fmt: skip


def _reason(exc: BaseException) -> str:
    return " ".join(str(exc).split())[:200] or type(exc).__name__


def _corrupt_h5(ep: Path, exc: BaseException) -> DatasetError:
    return DatasetError(f"episode {ep}: keyframes.h5 is truncated or corrupt ({_reason(exc)}); {REGENERATE}")


def _view_indices(ep: Path, meta: dict[str, Any], views: Sequence[str]) -> list[int]:
    """Positions of the cameras ``views`` among those episode ``ep`` recorded."""
    names = meta.get("views")
    if names is None:
        raise DatasetError(f"episode {ep}: meta.json records no camera names ('views'), so model.views cannot be selected")
    missing = [v for v in views if v not in names]
    if missing:
        raise ConfigError(f"model.views names camera(s) {missing} that dataset episode {ep} lacks; it has: {list(names)}")
    return [list(names).index(v) for v in views]


def _episode_order(ep: Path) -> tuple[str, int, int, str]:
    """Task, then slot, then variation of an episode directory named ``v03_i0001_s300017``."""
    parts = dict((p[0], p[1:]) for p in ep.name.split("_") if p[:1] in ("v", "i") and p[1:].isdigit())
    return ep.parent.name, int(parts.get("i", 0)), int(parts.get("v", 0)), ep.name


def collate(items: list[dict[str, Any]]) -> tuple[Observation, dict[str, Tensor | list]]:
    """Stack samples into an :class:`Observation` and a dict of targets.

    Returns:
        ``(obs, targets)`` with ``targets``: ``xyz (B,3)``, ``quat (B,4)``, ``gripper_open (B,)``
        bool, ``ignore_collision (B,)`` bool, ``keyframe_index (B,)``, ``variation (B,)``, and the
        lists ``task`` and ``episode_id``.
    """
    if not items:
        raise ValueError("collate() got an empty list of samples")
    obs = Observation(
        rgb=torch.stack([it["rgb"] for it in items]),  # (B, V, 3, H, W)
        depth=torch.stack([it["depth"] for it in items]),  # (B, V, 1, H, W)
        intrinsics=torch.stack([it["intrinsics"] for it in items]),  # (B, V, 3, 3)
        cam_to_world=torch.stack([it["cam_to_world"] for it in items]),  # (B, V, 4, 4)
        proprio=torch.stack([it["proprio"] for it in items]),  # (B, P)
        instruction=[it["instruction"] for it in items],
    )
    targets: dict[str, Tensor | list] = {
        "xyz": torch.stack([it["target_xyz"] for it in items]),  # (B, 3)
        "quat": torch.stack([it["target_quat"] for it in items]),  # (B, 4)
        "gripper_open": torch.tensor([it["gripper_open"] for it in items], dtype=torch.bool),
        "ignore_collision": torch.tensor([it["ignore_collision"] for it in items], dtype=torch.bool),
        "keyframe_index": torch.tensor([it["keyframe_index"] for it in items], dtype=torch.long),
        "variation": torch.tensor([it["variation"] for it in items], dtype=torch.long),
        "task": [it["task"] for it in items],
        "episode_id": [it["episode_id"] for it in items],
    }
    return obs, targets
