"""Demo generation: motion-planned episodes -> keyframes -> rendered keyframe observations.

``generate_demos(suite, per_variation, out_dir, workers, seed0)`` produces ``per_variation``
successful demos for every variation of every task of the suite. Work is split into units
``(task, variation, slot)``; each unit tries the deterministic seeds
:func:`~spatialactor_core.seeds.demo_seeds` (``seed0 + 100_000 * variation + 1_000 * slot + j``,
``j = 0, 1, ...``, at most ``max_attempts``; slots past 100 in blocks above, :mod:`~spatialactor_core.seeds`) until one attempt succeeds. Only successful demos are kept; failed attempts are recorded under
``failures/`` and counted. Units run in ``workers`` spawned processes (one env per task and
process, the renderer warmed once per process). The run is resumable: finished units and
recorded failed attempts are skipped (layout and atomicity: :mod:`.episode_store`).

Per episode, physics runs without cameras (``obs_mode="state"``); after the solution succeeded,
the keyframes are extracted from the step log and the observation before each keyframe is
rendered by restoring the recorded env state of the previous keyframe (the reset state for the
first) and capturing the camera rig.

Determinism: seeds are fixed, and the same seed in a fresh process gives bit-identical demos.
Within one process PhysX keeps hidden state across episodes (DESIGN 4b), so an episode's final
states can differ by up to ~1 cm with the history of its worker; ``exact=True`` (the default)
reconfigures the scene at every reset to remove that, at ~0.2 s per episode, so that a dataset
(and its fingerprint, which names the runs trained on it) is the same whatever the number of
workers and on every machine. ``exact=False`` saves that time where reproducibility does not matter.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import tempfile
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..seeds import demo_seeds
from ..suites import suite_task_ids
from . import episode_store as store

__all__ = ["DemoEnv", "demo_generation", "demos_per_task", "demos_per_variation", "generate_demos", "make_env", "plan_keyframes", "require_tasks", "reset_options"]


def reset_options(variation: int | None, exact: bool) -> dict[str, Any]:
    """``env.reset`` options for a suite episode: its variation, and with ``exact`` a rebuilt scene.

    Rebuilding the scene at every reset removes the PhysX state an env carries from its earlier
    episodes (see the module docstring), so that the episode is the same in any env and process.
    """
    options: dict[str, Any] = {} if variation is None else {"variation": variation}
    if exact:
        options["reconfigure"] = True
    return options


def make_env(task_id: str, *, camera_rig: dict | None = None, perturb: Any = None, **kwargs: Any):
    """``gym.make`` a suite task on the CPU backends, in ``pd_joint_pos`` control, no rendering per step."""
    import gymnasium as gym

    from . import tasks  # noqa: F401  (registers the suite)

    make_kwargs = dict(
        obs_mode="state",
        control_mode="pd_joint_pos",
        render_backend="cpu",
        sim_backend="physx_cpu",
        reward_mode="sparse",
        render_mode="rgb_array",
    )
    if camera_rig is not None:
        make_kwargs["camera_rig"] = camera_rig
    if perturb is not None:
        make_kwargs["perturb"] = perturb
    make_kwargs.update(kwargs)
    return gym.make(task_id, **make_kwargs)


@dataclass
class DemoEnv:
    """One task's env stack: ``gym.make`` -> :class:`StepLog` -> ManiSkill ``RecordEpisode``."""

    task_id: str
    env: Any  # RecordEpisode (outermost)
    log: Any  # StepLog
    scratch: Path

    @classmethod
    def create(cls, task_id: str, scratch: Path, camera_rig: dict | None = None) -> DemoEnv:
        """Build the env stack of ``task_id``.

        ManiSkill's ``RecordEpisode`` opens an output file when it is built; each episode is written
        elsewhere (:meth:`write_trajectory`), so that file is only a handle. It is created in a
        private directory under ``scratch`` (``.scratch-<pid>-*``), which is deleted at once, the
        open handle staying valid (POSIX), so that no worker leaves a file behind, whether it
        finishes, fails or is killed.
        """
        from mani_skill.utils.wrappers.record import RecordEpisode

        from .observation import warm_renderer
        from .recording import StepLog

        scratch.mkdir(parents=True, exist_ok=True)
        private = Path(tempfile.mkdtemp(prefix=f"{SCRATCH_PREFIX}{os.getpid()}-", dir=scratch))
        log = None
        try:
            log = StepLog(make_env(task_id, camera_rig=camera_rig))
            env = RecordEpisode(
                log,
                output_dir=str(private),
                trajectory_name=f"scratch-{task_id}",
                save_video=False,
                save_on_reset=False,
                record_reward=False,
                clean_on_close=False,  # closing writes nothing: the scratch file is gone by then
                source_type="motionplanning",
                source_desc="spatialactor_core.sim.solutions (mplib screw motions, chain-checked)",
            )
        except BaseException:
            if log is not None:
                log.close()
            raise
        finally:
            shutil.rmtree(private, ignore_errors=True)
        env.reset(seed=0)
        warm_renderer(env)
        return cls(task_id, env, log, scratch)

    def run(self, seed: int, variation: int, exact: bool = False) -> bool:
        """Reset to ``(seed, variation)`` and run the solution; True on task success. A seed whose
        scene has no collision-free placement (:class:`~.placement.PlacementError`, a property of the
        seed on every machine) fails as an unsolved one does: the unit goes on to its next seed."""
        from .placement import PlacementError
        from .planning import PlanningFailed
        from .solutions import solve

        try:
            self.env.reset(seed=seed, options=reset_options(variation, exact))
        except PlacementError:
            return False
        try:
            solve(self.env)
        except PlanningFailed:
            return False
        return bool(self.log.log.success[-1])

    def render_keyframes(self, keyframes: list) -> tuple[list, list[int]]:
        """Observations before each keyframe, rendered from the recorded env states."""
        from mani_skill.utils import common

        from .observation import capture_raw

        base = self.env.unwrapped
        states = self.env._trajectory_buffer.state  # ManiSkill RecordEpisode buffer, (T+1, 1, ...)
        grip = np.asarray(self.log.log.gripper)
        obs_index = [0] + [kf.index for kf in keyframes[:-1]]
        frames = []
        for t in obs_index:
            base.set_state_dict(common.index_dict_array(states, t, inplace=False))
            frames.append(capture_raw(base, base.camera_rig.views, gripper_open=bool(grip[t] > 0)))
        return frames, obs_index

    def write_trajectory(self, directory: Path) -> None:
        """Flush the recorded episode as ``trajectory.h5/json`` (traj_0) into ``directory``.

        ManiSkill's ``RecordEpisode`` writes every episode of its lifetime into one file; here its
        output file is swapped per episode so that each episode directory is self-contained.
        """
        import h5py

        rec = self.env
        scratch_file, scratch_json = rec._h5_file, rec._json_path
        rec._h5_file = h5py.File(directory / "trajectory.h5", "w")
        rec._json_path = str(directory / "trajectory.json")
        rec._json_data["episodes"] = []
        rec._episode_id = -1
        try:
            rec.flush_trajectory(save=True)
        finally:
            rec._h5_file.close()
            rec._h5_file, rec._json_path = scratch_file, scratch_json

    def discard(self) -> None:
        self.env.flush_trajectory(save=False)

    def close(self) -> None:
        self.env.close()


_ENVS: dict[tuple[str, str], DemoEnv] = {}
"""This process's demo envs, by task and camera rig (:func:`_rig_key`): a process that generates
demo sets of two rigs one after the other (the quickstart's 96 px, then a table's 128 px) must not
render the second with the first's cameras."""

SCRATCH_PREFIX = ".scratch-"
"""Name prefix of a worker's private scratch directory, ``.scratch-<pid>-*`` (see :meth:`DemoEnv.create`)."""


def _remove_stale_scratch(root: Path) -> None:
    """Delete scratch left in ``root`` by processes that are gone: ``.scratch-<pid>-*`` of a worker
    killed while building its env, and the ``.scratch/scratch-<task>-<pid>.{h5,json}`` files of
    earlier versions, which kept one file per worker for good."""
    stale = [(p, p.name[len(SCRATCH_PREFIX) :].split("-", 1)[0]) for p in root.glob(f"{SCRATCH_PREFIX}*")]
    stale += [(p, p.stem.rsplit("-", 1)[-1]) for p in root.glob(".scratch/scratch-*")]
    for path, pid in stale:
        if pid.isdigit() and not _alive(int(pid)):
            if path.is_dir():
                shutil.rmtree(path, ignore_errors=True)
            else:
                path.unlink(missing_ok=True)
    with contextlib.suppress(OSError):
        (root / ".scratch").rmdir()  # only when empty


def _alive(pid: int) -> bool:
    if pid == os.getpid():
        return False  # this process's own scratch is never on disk
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _get_env(task_id: str, scratch: Path, camera_rig: dict | None) -> DemoEnv:
    key = (task_id, _rig_key(camera_rig))
    if key not in _ENVS:
        _ENVS[key] = DemoEnv.create(task_id, scratch, camera_rig)
    return _ENVS[key]


def _run_unit(args: tuple) -> dict[str, Any]:
    """Produce one successful demo for ``(task, variation, slot)``; worker entry point."""
    from ..workspace import TABLE_WORKSPACE_WORLD, box_in_frame
    from .keyframes import extract_keyframes
    from .observation import base_pose_matrix

    root, task_id, variation, slot, seeds, camera_rig, exact = args
    root = Path(root)
    demo = _get_env(task_id, root, camera_rig)
    failed = 0
    for seed in seeds:
        fpath = store.failure_path(root, task_id, variation, seed)
        if fpath.exists():
            continue
        t0 = time.perf_counter()
        ok = demo.run(seed, variation, exact)
        keyframes = extract_keyframes(demo.log.log.arrays()) if ok else []
        if not ok or not keyframes:
            demo.discard()
            store.atomic_write_json(fpath, {"task": task_id, "variation": variation, "seed": seed})
            failed += 1
            continue
        frames, obs_index = demo.render_keyframes(keyframes)
        base = demo.env.unwrapped
        name = store.episode_name(variation, slot, seed)
        final = root / "episodes" / task_id / name
        tmp = final.with_name(f".tmp-{name}-{os.getpid()}")
        tmp.mkdir(parents=True, exist_ok=True)
        demo.write_trajectory(tmp)
        attrs = {
            "task": task_id,
            "variation": variation,
            "seed": seed,
            "instruction": base.instruction,
            "views": list(base.camera_rig.views),
        }
        workspace = box_in_frame(TABLE_WORKSPACE_WORLD, base_pose_matrix(demo.env))
        store.write_keyframes_h5(tmp / "keyframes.h5", keyframes, frames, obs_index, attrs)
        meta = {
            **attrs,
            "slot": slot,
            "episode_id": f"{task_id}/{name}",
            "num_keyframes": len(keyframes),
            "num_steps": len(demo.log.log) - 1,
            "seconds": time.perf_counter() - t0,
            "keyframes": store.keyframes_to_json(keyframes),
            "workspace_bounds": workspace,  # the table workspace seen from this episode's robot base
        }
        store.atomic_write_json(tmp / "meta.json", meta)
        os.rename(tmp, final)
        return {"ok": True, "failed": failed, "seconds": meta["seconds"], "task": task_id}
    return {"ok": False, "failed": failed, "task": task_id}


def require_tasks(task_ids: list[str], suite: str) -> None:
    """Refuse task ids that no task of :mod:`.tasks` registers, listing the known ones.

    Raises:
        ValueError: naming the unknown ids, the ``--suite`` value and the known task ids.
    """
    from .tasks import TASKS

    unknown = [t for t in task_ids if t not in TASKS]
    if unknown:
        raise ValueError(f"--suite {suite!r}: unknown task id(s) {', '.join(unknown)}; known tasks: "
                         f"{', '.join(sorted(TASKS))}")  # fmt: skip


def demos_per_variation(task_id: str, per_variation: int, min_per_task: int | None = None) -> int:
    """Demos :func:`generate_demos` makes per variation of ``task_id``: ``per_variation``, or more
    where ``min_per_task`` asks for more than ``per_variation`` times the task's variations."""
    from .tasks import TASKS

    num_variations = TASKS[task_id].NUM_VARIATIONS
    return per_variation if min_per_task is None else max(per_variation, -(-min_per_task // num_variations))


def demos_per_task(task_id: str, per_variation: int, min_per_task: int | None = None) -> int:
    """Demos :func:`generate_demos` makes of ``task_id`` in all: :func:`demos_per_variation` times
    the task's variations."""
    from .tasks import TASKS

    return demos_per_variation(task_id, per_variation, min_per_task) * TASKS[task_id].NUM_VARIATIONS


def demo_generation(seed0: int = 0, camera_rig: dict | None = None, exact: bool = True) -> dict[str, Any]:
    """The generation fields :func:`generate_demos` writes into a demo set's manifest: ``format``,
    ``seed0``, ``camera_rig`` and ``exact`` (what a dataset's fingerprint and recipe cover)."""
    return {"format": store.FORMAT_VERSION, "seed0": seed0, "camera_rig": camera_rig, "exact": exact}


def generate_demos(
    suite: str,
    per_variation: int,
    out_dir: str | Path,
    workers: int = 1,
    seed0: int = 0,
    *,
    max_attempts: int = 20,
    camera_rig: dict | None = None,
    exact: bool = True,
    progress: bool = True,
    variations: list[int] | None = None,
    min_per_task: int | None = None,
    seeds_like: Mapping[tuple[str, int, int], int] | None = None,
    reuse_from: Sequence[str | Path] = (),
) -> dict[str, Any]:
    """Generate (or finish generating) the demo dataset of ``suite`` in ``out_dir``.

    Args:
        suite: a suite name of :data:`~spatialactor_core.suites.SUITES` or a task id.
        per_variation: successful demos per (task, variation).
        min_per_task: at least this many demos of every task: a task with few variations gets
            ``ceil(min_per_task / variations)`` per variation when that is more than ``per_variation``
            (a task with one variation would otherwise get ``per_variation`` demos in all).
        out_dir: dataset root (outside git).
        workers: processes (``multiprocessing`` spawn); 1 runs in this process.
        seed0: first seed of the deterministic seed scheme (module docstring).
        max_attempts: seeds tried per demo before the unit is given up.
        camera_rig: :class:`~spatialactor_core.sim.cameras.CameraRig` fields as a dict.
        exact: reconfigure at every reset (bit-reproducible episodes regardless of worker history);
            False is ~0.2 s per episode faster, and its demos depend on how units fell to workers.
        progress: show a tqdm progress bar.
        variations: only these variation ids (default: all of each task).
        seeds_like: ``{(task, variation, slot): seed}`` to try first for those units, before the
            others of the scheme: the demos another machine made (e.g.
            :meth:`~spatialactor_core.experiments.records.RunRecords.demo_seeds`), where a plan that
            failed there succeeds here or the other way round. Each must be a seed of its unit.
        reuse_from: other demo sets (e.g. a smaller one of the same suite, or another suite sharing
            tasks): a unit is taken from one of them, hard-linked, instead of generated, when that set
            was made by the same generation (:func:`demo_generation`) and holds the demo this
            generation would make, the unit's first seed to try or one whose every earlier seed is
            recorded as failed (:func:`_reusable_demo`). Sets of another generation are skipped.

    Returns:
        Summary: ``episodes`` (total on disk), ``new`` (this run), ``reused`` (linked from
        ``reuse_from``), ``failed_attempts`` (this run),
        ``failed_attempts_total``, ``units_given_up``, ``per_task`` counts, ``seconds``.

    Raises:
        ValueError: on an unknown suite or task id (the known ones are listed), a manifest of a
            different generation config, a corrupt ``manifest.json`` or episode ``meta.json``
            (the file is named), a ``seeds_like`` seed outside its unit, or a ``reuse_from``
            entry that is not a demo set; all before anything is written.
        ConfigError: ``out_dir`` is a file or not writable.
    """
    from tqdm import tqdm

    from ..outdirs import check_output_dir
    from .tasks import TASKS

    if per_variation < 1:
        raise ValueError(f"per_variation must be >= 1, got {per_variation}")
    if min_per_task is not None and min_per_task < 1:
        raise ValueError(f"min_per_task must be >= 1, got {min_per_task}")
    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    root = Path(out_dir)
    task_ids = suite_task_ids(suite)
    require_tasks(task_ids, suite)
    seeds_like = dict(seeds_like or {})
    for (task_id, v, i), first in seeds_like.items():
        if first not in (seeds := demo_seeds(seed0, v, i, max_attempts)):
            raise ValueError(f"seeds_like: seed {first} is not one of the {max_attempts} seeds of {task_id} "
                             f"variation {v} slot {i} under seed0={seed0} (from {seeds[0]})")
    for d in reuse_from:
        if not (Path(d) / "manifest.json").is_file():
            raise ValueError(f"reuse_from: {d} is not a demo set (no manifest.json)")
    check_output_dir(root, "demo directory")
    manifest = {"suite": suite, "tasks": task_ids, **demo_generation(seed0, camera_rig, exact)}
    mpath = root / "manifest.json"
    if mpath.exists():
        old = store.read_json(mpath)
        keys = ("seed0", "exact")
        if {k: old.get(k) for k in keys} != {k: manifest[k] for k in keys} or not _same_rig(
            old.get("camera_rig"), camera_rig
        ):
            raise ValueError(f"{mpath} was generated with a different config: {old}; use a new --out")
        manifest["tasks"] = sorted(set(old.get("tasks", [])) | set(task_ids))
        manifest["per_variation"] = max(per_variation, int(old.get("per_variation", 0)))
        manifest["min_per_task"] = max(min_per_task or 0, int(old.get("min_per_task") or 0)) or None
    else:
        manifest["per_variation"] = per_variation
        manifest["min_per_task"] = min_per_task
    for ep in store.episode_dirs(root):  # the finished episodes are skipped: each must be readable
        store.read_json(ep / "meta.json")
    store.atomic_write_json(mpath, manifest)
    store.remove_stale_tmp(root)
    _remove_stale_scratch(root)

    done = {(d.parent.name, d.name.split("_")[0], d.name.split("_")[1]) for d in store.episode_dirs(root)}
    units = []
    for task_id in task_ids:
        num_variations = TASKS[task_id].NUM_VARIATIONS
        count = demos_per_variation(task_id, per_variation, min_per_task)
        for v in range(num_variations):
            if variations is not None and v not in variations:
                continue
            for i in range(count):
                if (task_id, f"v{v:02d}", f"i{i:04d}") in done:
                    continue
                seeds = demo_seeds(seed0, v, i, max_attempts)
                if (first := seeds_like.get((task_id, v, i))) is not None:
                    seeds = [first] + [x for x in seeds if x != first]
                units.append((str(root), task_id, v, i, seeds, camera_rig, exact))
    reused = 0
    if units and reuse_from:  # the other sets are listed only when this one lacks demos
        sources = [_episodes_by_unit(Path(d)) for d in reuse_from if _same_generation(Path(d), root, manifest)]
        planned = []
        for unit in units:
            _, task_id, v, i, seeds, *_ = unit
            if (found := _reusable_demo(sources, root, task_id, v, i, seeds)) is not None:
                store.link_episode(found, root, task_id)
                reused += 1
            else:
                planned.append(unit)
        units = planned
    t0 = time.perf_counter()
    results: list[dict[str, Any]] = []
    bar = tqdm(total=len(units), desc=f"demos {suite}", disable=not progress, unit="demo")
    if workers <= 1 or len(units) <= 1:
        for u in units:
            results.append(_run_unit(u))
            bar.update(1)
    else:
        import multiprocessing as mp

        # Interleave tasks so that every worker builds few envs early and loads stay balanced.
        with mp.get_context("spawn").Pool(workers, maxtasksperchild=None) as pool:
            for r in pool.imap_unordered(_run_unit, units, chunksize=1):
                results.append(r)
                bar.update(1)
                bar.set_postfix(failed=sum(x["failed"] for x in results))
    bar.close()
    index = store.rebuild_index(root)
    per_task: dict[str, int] = {}
    for ep in index["episodes"]:
        per_task[ep["task"]] = per_task.get(ep["task"], 0) + 1
    return {
        "episodes": len(index["episodes"]),
        "new": sum(r["ok"] for r in results),
        "reused": reused,
        "failed_attempts": sum(r["failed"] for r in results),
        "failed_attempts_total": index["failed_attempts"],
        "units_given_up": sum(not r["ok"] for r in results),
        "per_task": per_task,
        "seconds": time.perf_counter() - t0,
    }


def _same_generation(source: Path, root: Path, manifest: Mapping[str, Any]) -> bool:
    """Whether ``source`` is another demo set made by the generation ``manifest`` names (format,
    seed0, exact, cameras), so that its demos are those this generation makes of the same seeds."""
    if source.resolve() == root.resolve():
        return False
    other = store.read_json(source / "manifest.json")
    keys = ("format", "seed0", "exact")
    return {k: other.get(k) for k in keys} == {k: manifest.get(k) for k in keys} and _same_rig(
        other.get("camera_rig"), manifest.get("camera_rig")
    )


@dataclass(frozen=True)
class _Source:
    root: Path
    episodes: dict[tuple[str, int, int], tuple[int, Path]]  # (task, variation, slot) -> (seed, directory)


def _episodes_by_unit(root: Path) -> _Source:
    episodes = {}
    for d in store.episode_dirs(root):
        v, i, seed = store.parse_episode_name(d.name)
        episodes[(d.parent.name, v, i)] = (seed, d)
    return _Source(root, episodes)


def _reusable_demo(sources: list[_Source], root: Path, task_id: str, variation: int, slot: int,
                   seeds: list[int]) -> Path | None:
    """A finished episode of unit ``(task_id, variation, slot)`` in one of ``sources`` that trying
    ``seeds`` in order here would make too: its seed is the first, or every seed before it failed
    (a failure record in that set or in ``root``: a plan's outcome follows its seed), and ``root``
    has no failure record of it. The failure records of those earlier seeds are copied into
    ``root``, as generating the unit would write them."""
    for source in sources:
        if (hit := source.episodes.get((task_id, variation, slot))) is None or hit[0] not in seeds:
            continue
        seed, directory = hit
        if store.failure_path(root, task_id, variation, seed).exists():  # this set's own try of it failed
            continue
        earlier = seeds[: seeds.index(seed)]
        records = [store.failure_path(source.root, task_id, variation, s) for s in earlier]
        ours = [store.failure_path(root, task_id, variation, s) for s in earlier]
        if not all(a.exists() or b.exists() for a, b in zip(records, ours)):
            continue
        for a, b in zip(records, ours):
            if not b.exists():
                store.atomic_write_json(b, store.read_json(a))
        return directory
    return None


def _rig_key(rig: dict | None) -> str:
    """The cameras a rig spec builds (None: the default rig), as one string; lists and tuples alike."""
    import dataclasses

    from .cameras import CameraRig

    return json.dumps(dataclasses.asdict(CameraRig.coerce(rig)), sort_keys=True)


def _same_rig(a: dict | None, b: dict | None) -> bool:
    """Whether two rig specs (None: the default rig) build the same cameras."""
    return _rig_key(a) == _rig_key(b)


def plan_keyframes(env, seed: int, variation: int | None, exact: bool = True) -> list:
    """Keyframes of the motion-planning solution for ``(seed, variation)``, without rendering.

    ``env`` must be a :class:`~spatialactor_core.sim.recording.StepLog`-wrapped suite env; it is
    reset, and with ``exact`` (the default, as for the demos) its scene rebuilt first, so that the
    plan is the demo of that scene whatever the env ran before. Returns an empty list when the
    solution fails to plan or to succeed.
    """
    from .keyframes import extract_keyframes
    from .planning import PlanningFailed
    from .solutions import solve

    env.reset(seed=seed, options=reset_options(variation, exact))
    try:
        solve(env)
    except PlanningFailed:
        return []
    if not env.log.success[-1]:
        return []
    return extract_keyframes(env.log.arrays())
