"""``KeyframeDataset``: every (episode, keyframe) pair of a demo dataset as a training sample.

A sample is the observation rendered *before* keyframe ``k`` paired with keyframe ``k``'s target
(layout on disk: :mod:`spatialactor_core.sim.episode_store`). Arrays are converted to project
conventions by :func:`spatialactor_core.sim.observation.raw_to_observation`, the same function
that converts live captures, so training and evaluation see identical units and frames.
"""

from __future__ import annotations

import contextlib
import json
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import Tensor
from torch.utils.data import Dataset

from ..errors import SpatialActorError
from ..interfaces.types import Observation
from ..sim.observation import raw_to_observation

__all__ = ["DatasetError", "KeyframeDataset", "collate"]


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

    Raises:
        DatasetError: naming the path, when it does not exist or holds no keyframes.
    """

    def __init__(
        self,
        root: str | Path,
        tasks: list[str] | None = None,
        demos_per_task: int | None = None,
        *,
        in_memory: bool = True,
    ) -> None:
        self.root = Path(root)
        self.in_memory = in_memory
        self._arrays: dict[Path, dict[str, np.ndarray]] = {}
        if not self.root.is_dir():
            raise DatasetError(f"dataset directory {self.root} does not exist")
        episodes = sorted(
            (p.parent for p in (self.root / "episodes").glob("*/*/meta.json") if not p.parent.name.startswith(".tmp-")),
            key=_episode_order,
        )
        self._items: list[tuple[Path, int, dict[str, Any]]] = []
        taken: dict[str, int] = {}
        for ep in episodes:
            meta = json.loads((ep / "meta.json").read_text())
            if tasks is not None and meta["task"] not in tasks:
                continue
            if demos_per_task is not None and taken.get(meta["task"], 0) >= demos_per_task:
                continue
            taken[meta["task"]] = taken.get(meta["task"], 0) + 1
            if not (ep / "keyframes.h5").is_file():
                raise DatasetError(f"episode {ep} has meta.json but no keyframes.h5")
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

    @classmethod
    def for_data(cls, root: str | Path, data: Any) -> KeyframeDataset:
        """The keyframes a :class:`~spatialactor_core.config.experiment.DataConfig` selects from ``root``."""
        return cls(root, tasks=list(data.tasks) if data.tasks else None, demos_per_task=data.demos_per_task)

    def target_positions(self) -> list[tuple[str, np.ndarray]]:
        """``(task, target_xyz)`` of every keyframe, read without the images."""
        import h5py

        out = []
        for path, k, meta in self._items:
            if path in self._arrays:
                xyz = self._arrays[path]["target_xyz"][k]
            else:
                with h5py.File(path, "r") as f:
                    xyz = f["target_xyz"][k]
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
        if not self.in_memory:
            return h5py.File(path, "r")
        with h5py.File(path, "r") as f:
            self._arrays[path] = {name: f[name][()] for name in _FIELDS}
        return contextlib.nullcontext(self._arrays[path])

    def __getitem__(self, i: int) -> dict[str, Any]:
        path, k, meta = self._items[i]
        with self._episode_arrays(path) as f:
            obs = raw_to_observation(
                f["rgb"][k], f["depth_mm"][k], f["intrinsics"][k], f["cam_to_world"][k], f["proprio"][k]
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
