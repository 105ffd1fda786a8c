"""On-disk layout of a demo dataset, with atomic, resumable writes.

::

    <root>/
      manifest.json                       # suite, tasks, per_variation, seed0, views, format
      index.json                          # all finished episodes (rebuilt from the meta files)
      episodes/<task_id>/v03_i0001_s300017/
          trajectory.h5, trajectory.json  # ManiSkill's trajectory format (traj_0): replayable with
                                          # mani_skill.trajectory.replay_trajectory
          keyframes.h5                    # keyframe targets + the observation before each keyframe
          meta.json                       # task, variation, seed, instruction, sizes, timing
      failures/<task_id>/v03_s300016.json # failed attempts, so a resumed run skips them

An episode directory is written under ``.tmp-*`` and renamed into place when complete, so a killed
run leaves no half-written episode; stale ``.tmp-*`` directories are removed on the next run.
The directory listing is the source of truth, ``index.json`` a convenience rebuilt from it.

``keyframes.h5`` datasets (``K`` keyframes, ``V`` views): ``rgb (K,V,H,W,3) uint8``,
``depth_mm (K,V,H,W) int16`` (raw sim units, see :mod:`~spatialactor_core.sensors`),
``intrinsics (K,V,3,3)``, ``cam_to_world (K,V,4,4)`` (OpenCV camera -> robot base),
``proprio (K,P)``, ``target_xyz (K,3)``, ``target_quat (K,4)`` (wxyz, base frame),
``gripper_open (K,)``, ``ignore_collision (K,)``, ``keyframe_index (K,)`` (state index of the
keyframe in the trajectory) and ``obs_index (K,)`` (state index the observation was rendered at:
the previous keyframe's, 0 for the first). Attributes: ``task``, ``variation``, ``seed``,
``instruction``, ``views`` (json).
"""

from __future__ import annotations

import json
import os
import shutil
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np

from ..atomic import atomic_write_text
from .keyframes import Keyframe
from ..sensors import RawFrame

__all__ = [
    "FORMAT_VERSION",
    "atomic_write_json",
    "episode_dirs",
    "episode_name",
    "failure_path",
    "link_episode",
    "parse_episode_name",
    "read_json",
    "rebuild_index",
    "remove_stale_tmp",
    "write_keyframes_h5",
]

FORMAT_VERSION = 1


def atomic_write_json(path: Path, data: Any) -> None:
    """Write ``data`` as json to ``path`` via a temporary file and ``os.replace``."""
    atomic_write_text(Path(path), json.dumps(data, indent=2, default=_json_default))


def read_json(
    path: Path,
    remedy: str = "restore or delete it (an episode: delete its directory, and re-running regenerates it)",
) -> dict[str, Any]:
    """A JSON object (a manifest, an index, an episode's ``meta.json``, evaluation results).

    Raises:
        ValueError: it cannot be read, is truncated, empty or not an object; names the file and
            ``remedy``.
    """
    path = Path(path)
    try:
        data = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        detail = " ".join(str(exc).split())[:200]
        raise ValueError(f"{path} is corrupt or truncated ({detail}); {remedy}") from None
    if not isinstance(data, dict):
        raise ValueError(f"{path} is corrupt: expected a JSON object, got {type(data).__name__}; {remedy}")
    return data


def _json_default(o: Any) -> Any:
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(f"not json serialisable: {type(o)}")


def episode_name(variation: int, slot: int, seed: int) -> str:
    return f"v{variation:02d}_i{slot:04d}_s{seed}"


def parse_episode_name(name: str) -> tuple[int, int, int]:
    """``(variation, slot, seed)`` of :func:`episode_name`'s ``v<variation>_i<slot>_s<seed>``.

    Raises:
        ValueError: naming ``name``, when it is not such a name.
    """
    parts = name.split("_")
    if len(parts) == 3 and [p[:1] for p in parts] == ["v", "i", "s"] and all(p[1:].isdigit() for p in parts):
        return int(parts[0][1:]), int(parts[1][1:]), int(parts[2][1:])
    raise ValueError(f"{name!r} is not a demo name (v<variation>_i<slot>_s<seed>)")


def failure_path(root: Path, task_id: str, variation: int, seed: int) -> Path:
    return Path(root) / "failures" / task_id / f"v{variation:02d}_s{seed}.json"


def episode_dirs(root: Path) -> list[Path]:
    """Finished episode directories under ``root`` (sorted; ``.tmp-*`` excluded)."""
    base = Path(root) / "episodes"
    if not base.is_dir():
        return []
    return sorted(p.parent for p in base.glob("*/*/meta.json") if not p.parent.name.startswith(".tmp-"))


def remove_stale_tmp(root: Path) -> int:
    """Delete half-written ``.tmp-*`` episode directories; returns how many."""
    n = 0
    for p in (Path(root) / "episodes").glob("*/.tmp-*"):
        shutil.rmtree(p, ignore_errors=True)
        n += 1
    return n


def link_episode(source: Path, root: Path, task_id: str) -> Path:
    """Put the finished episode directory ``source`` (of another dataset) into ``root`` under the
    same name: its files hard-linked (copied across file systems) into a ``.tmp-*`` directory that
    is renamed into place, so the episode appears complete or not at all. Returns the new directory.

    Raises:
        FileExistsError: ``root`` has that episode already.
    """
    source = Path(source)
    final = Path(root) / "episodes" / task_id / source.name
    if final.exists():
        raise FileExistsError(f"{final} exists")
    tmp = final.with_name(f".tmp-{source.name}-{os.getpid()}")
    tmp.mkdir(parents=True, exist_ok=True)
    for f in sorted(source.iterdir()):
        try:
            os.link(f, tmp / f.name)
        except OSError:  # another file system, or links not allowed
            shutil.copy2(f, tmp / f.name)
    os.rename(tmp, final)
    return final


def rebuild_index(root: Path) -> dict[str, Any]:
    """Rebuild ``index.json`` from the episode meta files and failure records; returns it."""
    root = Path(root)
    episodes = []
    for d in episode_dirs(root):
        meta = read_json(d / "meta.json")
        meta["path"] = str(d.relative_to(root))
        episodes.append(meta)
    failures = sorted(str(p.relative_to(root)) for p in (root / "failures").glob("*/*.json"))
    index = {"format": FORMAT_VERSION, "episodes": episodes, "failed_attempts": len(failures)}
    atomic_write_json(root / "index.json", index)
    return index


def write_keyframes_h5(
    path: Path,
    keyframes: list[Keyframe],
    frames: list[RawFrame],
    obs_index: list[int],
    attrs: dict[str, Any],
) -> None:
    """Write one episode's keyframe targets and observations (layout in the module docstring)."""
    import h5py

    with h5py.File(path, "w") as f:
        for k, v in attrs.items():
            f.attrs[k] = json.dumps(v) if isinstance(v, (list, tuple, dict)) else v
        gz = {"compression": "gzip", "compression_opts": 4}
        f.create_dataset("rgb", data=np.stack([fr.rgb for fr in frames]), **gz)
        f.create_dataset("depth_mm", data=np.stack([fr.depth_mm for fr in frames]), **gz)
        f.create_dataset("intrinsics", data=np.stack([fr.intrinsics for fr in frames]))
        f.create_dataset("cam_to_world", data=np.stack([fr.cam_to_base for fr in frames]))
        f.create_dataset("proprio", data=np.stack([fr.proprio for fr in frames]))
        f.create_dataset("target_xyz", data=np.stack([kf.xyz for kf in keyframes]).astype(np.float32))
        f.create_dataset("target_quat", data=np.stack([kf.quat for kf in keyframes]).astype(np.float32))
        f.create_dataset("gripper_open", data=np.array([kf.gripper_open for kf in keyframes], dtype=bool))
        f.create_dataset("ignore_collision", data=np.array([kf.ignore_collision for kf in keyframes], dtype=bool))
        f.create_dataset("keyframe_index", data=np.array([kf.index for kf in keyframes], dtype=np.int64))
        f.create_dataset("obs_index", data=np.asarray(obs_index, dtype=np.int64))


def keyframes_to_json(keyframes: list[Keyframe]) -> list[dict[str, Any]]:
    return [{k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in asdict(kf).items()} for kf in keyframes]
