"""Real ManiSkill (CPU physics + lavapipe rendering) tests of the simulation package."""

from __future__ import annotations

import hashlib
import json
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
import torch

pytestmark = pytest.mark.sim

pytest.importorskip("mani_skill")

TASK = "SA-PickColorCube-v1"


@pytest.fixture(scope="module")
def env():
    from spatialactor_core.sim.demos import make_env
    from spatialactor_core.sim.observation import warm_renderer
    from spatialactor_core.sim.recording import StepLog

    e = StepLog(make_env(TASK))
    e.reset(seed=0)
    warm_renderer(e)
    yield e
    e.close()


_DIGEST = textwrap.dedent(
    """
    import hashlib, sys
    from spatialactor_core.sim.demos import make_env
    from spatialactor_core.sim.observation import capture
    env = make_env("SA-PickColorCube-v1")
    env.reset(seed=7, options={"variation": 3})
    obs = capture(env)
    h = hashlib.sha256(obs.rgb.numpy().tobytes() + obs.depth.numpy().tobytes() + obs.proprio.numpy().tobytes())
    print(h.hexdigest(), env.unwrapped.instruction)
    """
)


def test_same_seed_same_bytes_across_processes(env):
    from spatialactor_core.sim.observation import capture

    outs = [subprocess.run([sys.executable, "-c", _DIGEST], capture_output=True, text=True, check=True).stdout.split("\n")[-2] for _ in range(2)]
    assert outs[0] == outs[1]
    assert outs[0].endswith(env.unwrapped.instruction) or "cube" in outs[0]
    env.reset(seed=7, options={"variation": 3})
    obs = capture(env)
    h = hashlib.sha256(obs.rgb.numpy().tobytes() + obs.depth.numpy().tobytes() + obs.proprio.numpy().tobytes())
    assert outs[0].split()[0] == h.hexdigest()  # the reset state is history-independent


def test_variation_forcing_and_state_dict(env):
    _, info = env.reset(seed=3, options={"variation": 5})
    base = env.unwrapped
    assert info["variation"] == base.variation_id == 5
    assert info["instruction"] == base.instruction == "pick up the magenta cube"
    state = base.get_state_dict()
    env.reset(seed=4, options={"variation": 1})
    base.set_state_dict(state)
    assert base.instruction == "pick up the magenta cube"
    with pytest.raises(ValueError, match="variation"):
        env.reset(seed=0, options={"variation": 8})


def test_unprojected_depth_hits_the_cube(env):
    from spatialactor_core.geometry import project_points, unproject_depth
    from spatialactor_core.sim.observation import capture, pose_to_base

    env.reset(seed=11, options={"variation": 2})
    base = env.unwrapped
    obs = capture(env)
    cube = base.target_cube
    h = base.cube_half_sizes[0]
    centre, _ = pose_to_base(base, cube.pose)
    top = torch.as_tensor(centre + np.array([0, 0, h], dtype=np.float32))[None]  # (1, 3)
    xyz = unproject_depth(obs.depth[0], obs.intrinsics[0], obs.cam_to_world[0])  # (V, 3, H, W)
    checked = 0
    for v in range(obs.num_views):
        uv, _, front = project_points(top, obs.intrinsics[0, v], obs.cam_to_world[0, v])
        u, w = int(uv[0, 0]), int(uv[0, 1])
        if not (front[0] and 0 <= u < 128 and 0 <= w < 128) or obs.depth[0, v, 0, w, u] == 0:
            continue
        p = xyz[v, :, w, u].numpy()
        if abs(p[2] - top[0, 2].item()) > 0.01:
            continue  # occluded (e.g. by the gripper in the wrist view)
        assert abs(p[2] - top[0, 2].item()) < 0.003, (v, p)
        assert np.all(np.abs(p[:2] - centre[:2]) < h + 0.003), (v, p, centre)
        checked += 1
    assert checked >= 2


def test_planning_failure_is_a_failure_not_a_crash(env):
    from spatialactor_core.interfaces.types import Action
    from spatialactor_core.sim.executor import KeyframeExecutor

    env.reset(seed=0)
    ex = KeyframeExecutor(env, max_keyframes=2)
    ex.reset()
    far = Action(
        xyz=torch.tensor([[3.0, 0.0, 0.5]]), quat=torch.tensor([[0.0, 1.0, 0.0, 0.0]]),
        gripper_open=torch.tensor([True]), ignore_collision=torch.tensor([False]),
    )
    assert ex.execute(far).status == "planning_failed"
    nan = Action(far.xyz * float("nan"), far.quat, far.gripper_open, far.ignore_collision)
    assert ex.execute(nan).status == "invalid_action"
    assert ex.execute(far).status == "keyframe_limit"


class _Unreachable:
    def reset(self, task, instruction):
        pass

    def act(self, obs):
        from spatialactor_core.interfaces.types import Action

        return Action(torch.tensor([[3.0, 0.0, 0.5]]), torch.tensor([[0.0, 1.0, 0.0, 0.0]]), torch.tensor([True]), torch.tensor([True]))


def test_oracle_success_and_resume(tmp_path):
    from spatialactor_core.sim.evaluate import evaluate
    from spatialactor_core.sim.policies import OraclePolicy

    out = tmp_path / "eval"
    evaluate(OraclePolicy, TASK, episodes=2, seeds=[0], out_dir=out, policy_name="oracle", progress=False, stop_after=1)
    first = json.loads((out / "results.json").read_text())["episodes"]
    assert list(first) == [f"{TASK}|0|0"]
    summary = evaluate(OraclePolicy, TASK, episodes=2, seeds=[0], out_dir=out, policy_name="oracle", progress=False, videos=2)
    eps = json.loads((out / "results.json").read_text())["episodes"]
    assert sorted(eps) == [f"{TASK}|0|0", f"{TASK}|0|1"]
    assert eps[f"{TASK}|0|0"] == first[f"{TASK}|0|0"]  # not re-run
    assert all(e["success"] for e in eps.values())
    assert summary["tasks"][TASK]["mean"] == 1.0
    assert f"| {TASK} | 100.0" in (out / "results.md").read_text()
    assert list((out / "videos").glob("*.mp4"))
    with pytest.raises(ValueError, match="policy"):
        evaluate(OraclePolicy, TASK, episodes=2, seeds=[0], out_dir=out, policy_name="other", progress=False)

    bad = tmp_path / "bad"
    s = evaluate(_Unreachable, TASK, episodes=1, seeds=[0], out_dir=bad, policy_name="unreachable", progress=False)
    rec = json.loads((bad / "results.json").read_text())["episodes"][f"{TASK}|0|0"]
    assert rec["status"] == "planning_failed" and not rec["success"] and s["mean"] == 0.0
    assert [a["status"] for a in rec["actions"]] == ["planning_failed"] and rec["actions"][0]["xyz"] == [3.0, 0.0, 0.5]

    # trace: the oracle's episodes follow the re-planned demos exactly; the unreachable one left at once
    from spatialactor_core.cli import main

    assert main(["trace", str(out)]) == 0
    trace = json.loads((out / "trace.json").read_text())
    assert [(t["success"], t["left_at"]) for t in trace["episodes"]] == [(True, None), (True, None)]
    # the same plans: the oracle, the trace and the demos all rebuild the scene at every reset
    assert all(r["translation_cm"] < 1e-3 and r["rotation_deg"] < 1e-3 for t in trace["episodes"] for r in t["keyframes"])
    assert main(["trace", str(bad)]) == 0
    assert json.loads((bad / "trace.json").read_text())["summary"][TASK]["failures_left_at"] == {"k0 translation": 1}
    assert "k0 translation: 1" in (bad / "trace.md").read_text()


class _DigestingOracle:
    """The oracle, keeping a sha256 of every observation it is shown (rgb and depth bytes) per
    episode instruction call, so that a test can compare what two evaluations rendered."""

    seen: list[list[str]] = []

    def __init__(self) -> None:
        from spatialactor_core.sim.policies import OraclePolicy

        self._oracle = OraclePolicy()

    def prepare_episode(self, *args) -> None:
        self._oracle.prepare_episode(*args)

    def reset(self, task: str, instruction: str) -> None:
        type(self).seen.append([])
        self._oracle.reset(task, instruction)

    def act(self, obs):
        digest = hashlib.sha256(obs.rgb.numpy().tobytes() + obs.depth.numpy().tobytes()).hexdigest()
        type(self).seen[-1].append(digest)
        return self._oracle.act(obs)


@pytest.mark.parametrize("exact", [True, False], ids=["exact", "warm"])
def test_a_resumed_evaluation_renders_what_an_uninterrupted_one_renders(tmp_path, exact):
    """``exact`` (the default) rebuilds the scene at every reset, so episode 2 evaluated after
    episodes 0 and 1 in one env sees the very pixels it sees when a new env resumes after them. Kept
    warm (``--no-exact``), PhysX's hidden state makes the two differ, which shows the check can fail."""
    from spatialactor_core.sim.evaluate import evaluate

    task = TASK
    kw = dict(episodes=3, seeds=[0], policy_name="digesting-oracle", progress=False, exact=exact)
    _DigestingOracle.seen = []
    evaluate(_DigestingOracle, task, out_dir=tmp_path / "straight", **kw)
    straight = _DigestingOracle.seen[2]
    done = json.loads((tmp_path / "straight" / "results.json").read_text())
    (tmp_path / "resumed").mkdir()
    (tmp_path / "resumed" / "results.json").write_text(json.dumps(
        {"config": done["config"], "episodes": {k: done["episodes"][k] for k in (f"{task}|0|0", f"{task}|0|1")}}))
    _DigestingOracle.seen = []
    evaluate(_DigestingOracle, task, out_dir=tmp_path / "resumed", **kw)
    (resumed,) = _DigestingOracle.seen
    assert len(straight) >= 3
    if exact:
        assert resumed == straight
    else:
        assert resumed != straight


def test_exact_demos_do_not_depend_on_what_their_process_ran_before(tmp_path):
    """The default ``exact=True``: a dataset and its fingerprint (which names the runs trained on it,
    and the run records that carry a campaign across machines) are the same for any split of its
    demos over workers. Without it this demo's keyframes move by 0.4 mm after the two before it."""
    from spatialactor_core.sim.demos import generate_demos

    task = "SA-StackColorCube-v1"
    generate_demos(task, 2, tmp_path / "after", variations=[0, 1], progress=False)  # v00 i0, i1, then v01 i0
    generate_demos(task, 1, tmp_path / "alone", variations=[1], progress=False)
    first, second = (next((tmp_path / r / "episodes" / task).glob("v01_i0000_*")) for r in ("after", "alone"))
    assert first.name == second.name

    def meta(ep: Path) -> dict:
        return {k: v for k, v in json.loads((ep / "meta.json").read_text()).items() if k != "seconds"}

    assert meta(first) == meta(second)
    assert hashlib.sha256((first / "keyframes.h5").read_bytes()).digest() == hashlib.sha256(
        (second / "keyframes.h5").read_bytes()).digest()


def test_one_process_renders_each_demo_set_with_its_own_cameras(tmp_path):
    """Demo envs are kept per process between calls; a second set with another rig (the quickstart's
    96 px, then a table's default 128 px, in one process) gets its own cameras, not the first's."""
    from spatialactor_core.data.dataset import KeyframeDataset
    from spatialactor_core.sim.demos import generate_demos

    small = {"width": 64, "height": 64}
    generate_demos(TASK, 1, tmp_path / "small", variations=[0], progress=False, camera_rig=small)
    generate_demos(TASK, 1, tmp_path / "default", variations=[0], progress=False)
    assert KeyframeDataset(tmp_path / "small")[0]["rgb"].shape[-2:] == (64, 64)
    assert KeyframeDataset(tmp_path / "default")[0]["rgb"].shape[-2:] == (128, 128)


def test_demos_like_their_records_take_the_recorded_seeds_first(tmp_path):
    """A machine on which the first seed of a unit plans (where the records' machine failed it and
    took the next) still makes the records' demo: ``seeds_like`` puts the recorded seed first. Without
    it this unit's demo is seed 0 (``test_demos_keyframes_resume_and_dataset``)."""
    from spatialactor_core.experiments.records import RunRecords
    from spatialactor_core.sim.demos import demo_generation, generate_demos

    book = RunRecords(tmp_path / "records")
    book.save_recipe({"manifest": demo_generation(0), "episodes": [[TASK, "v00_i0000_s1", 3]]}, "a" * 16)
    root = tmp_path / "demos"
    with pytest.raises(ValueError, match=f"seed 5000 is not one of the 20 seeds of {TASK} variation 0 slot 0"):
        generate_demos(TASK, 1, root, variations=[0], progress=False, seeds_like={(TASK, 0, 0): 5000})
    assert not root.exists()  # refused before anything was written
    summary = generate_demos(TASK, 1, root, variations=[0], progress=False, seeds_like=book.demo_seeds(demo_generation(0)))
    assert summary["new"] == 1 and summary["failed_attempts"] == 0
    assert [p.name for p in (root / "episodes" / TASK).iterdir()] == ["v00_i0000_s1"]


def test_a_demo_set_links_the_demos_other_sets_of_its_generation_made_and_generates_the_rest(tmp_path, monkeypatch):
    """``reuse_from``: a unit whose demo another set of the same generation holds is hard-linked, not
    planned again (data_scaling's 320 demos per task start from the 64 of the ablation's set), but
    only where this generation would make that demo: the unit's first seed, or a later one whose
    earlier seeds that set recorded as failed. Other generations are skipped; a directory that is no
    demo set is refused before anything is written."""
    import os
    import shutil

    from spatialactor_core.experiments.runs import ensure_demos
    from spatialactor_core.sim import demos
    from spatialactor_core.sim import episode_store as store

    small = tmp_path / "sets" / "small"
    demos.generate_demos(TASK, 1, small, variations=[0], progress=False)  # v00_i0000_s0, planned
    (planned,) = (small / "episodes" / TASK).iterdir()

    def fake_set(name: str, episode: str, failed: list[int], **generation) -> Path:
        """A set holding ``planned``'s files under another unit's name (only linking is tested)."""
        root = tmp_path / "sets" / name
        manifest = {**json.loads((small / "manifest.json").read_text()), **generation}
        (root / "episodes" / TASK).mkdir(parents=True)
        (root / "manifest.json").write_text(json.dumps(manifest))
        shutil.copytree(planned, root / "episodes" / TASK / episode)
        for seed in failed:
            store.atomic_write_json(store.failure_path(root, TASK, 0, seed), {"task": TASK, "variation": 0, "seed": seed})
        return root

    unproven = fake_set("a-unproven", "v00_i0001_s1001", [])  # seed 1000 never tried there
    proven = fake_set("b-proven", "v00_i0001_s1001", [1000])  # seed 1000 failed there
    inexact = fake_set("c-inexact", "v00_i0002_s2000", [], exact=False)  # another generation
    big = tmp_path / "sets" / "big"
    with pytest.raises(ValueError, match=f"reuse_from: {tmp_path} is not a demo set"):
        demos.generate_demos(TASK, 3, big, variations=[0], progress=False, reuse_from=[tmp_path])
    assert not big.exists()

    summary = demos.generate_demos(TASK, 3, big, variations=[0], progress=False,
                                   reuse_from=[small, unproven, proven, inexact])  # fmt: skip
    assert (summary["reused"], summary["new"], summary["episodes"]) == (2, 1, 3)
    names = sorted(p.name for p in (big / "episodes" / TASK).iterdir())
    assert names[:2] == ["v00_i0000_s0", "v00_i0001_s1001"] and names[2].startswith("v00_i0002_")

    def inode(root: Path, name: str) -> int:
        return os.stat(root / "episodes" / TASK / name / "keyframes.h5").st_ino

    assert inode(big, "v00_i0000_s0") == inode(small, "v00_i0000_s0")
    assert inode(big, "v00_i0001_s1001") == inode(proven, "v00_i0001_s1001") != inode(unproven, "v00_i0001_s1001")
    assert inode(big, names[2]) not in {inode(inexact, "v00_i0002_s2000"), inode(small, "v00_i0000_s0")}
    assert store.failure_path(big, TASK, 0, 1000).is_file()  # as planning the unit would have recorded
    assert len(json.loads((big / "index.json").read_text())["episodes"]) == 3

    # a table's demos borrow from every other set under the same data root
    calls = []
    monkeypatch.setattr(demos, "generate_demos", lambda *a, **k: calls.append(k["reuse_from"]))
    assert ensure_demos(TASK, 1, tmp_path / "sets", workers=1) == tmp_path / "sets" / f"{TASK}-pv1"
    assert calls == [sorted(tmp_path / "sets" / n for n in ("a-unproven", "b-proven", "big", "c-inexact", "small"))]


def test_demos_keyframes_resume_and_dataset(tmp_path):
    from spatialactor_core.data.dataset import KeyframeDataset, collate
    from spatialactor_core.sim.demos import generate_demos

    root = tmp_path / "demos"
    s1 = generate_demos(TASK, 1, root, variations=[0], progress=False)
    assert s1["new"] == 1 and s1["episodes"] == 1
    (root / "episodes" / TASK / ".tmp-v01_i0000_s100000-1").mkdir()  # a killed run's leftover
    s2 = generate_demos(TASK, 1, root, variations=[0, 1], progress=False)
    assert s2["new"] == 1 and s2["episodes"] == 2
    assert not list((root / "episodes" / TASK).glob(".tmp-*"))
    index = json.loads((root / "index.json").read_text())
    assert len(index["episodes"]) == 2
    # at least 16 demos per task: 2 per variation of this task's 8, so variation 0 gets a second one
    s3 = generate_demos(TASK, 1, root, variations=[0], progress=False, min_per_task=16)
    assert s3["new"] == 1 and len(list((root / "episodes" / TASK).glob("v00_i0001_*"))) == 1
    manifest = json.loads((root / "manifest.json").read_text())
    assert (manifest["per_variation"], manifest["min_per_task"]) == (1, 16)
    index = json.loads((root / "index.json").read_text())
    assert index["episodes"][0]["episode_id"].endswith("/v00_i0000_s0")

    meta = index["episodes"][0]
    kfs = meta["keyframes"]
    assert len(kfs) >= 3
    assert [k["gripper_open"] for k in kfs][:2] == [True, False]  # pre-grasp, then grasp (closes)
    assert kfs[1]["ignore_collision"] and not kfs[0]["ignore_collision"]

    ds = KeyframeDataset(root)
    assert len(ds) == sum(m["num_keyframes"] for m in index["episodes"])
    item = ds[0]
    assert item["rgb"].shape == (4, 3, 128, 128) and item["depth"].shape == (4, 1, 128, 128)
    assert item["instruction"] == "pick up the red cube"
    obs, targets = collate([ds[0], ds[1]])
    assert obs.rgb.shape[0] == 2 and targets["xyz"].shape == (2, 3)
    # the second keyframe's observation is rendered at the first keyframe's state: the TCP in
    # proprio is at the first keyframe's target
    np.testing.assert_allclose(ds[1]["proprio"][9:12].numpy(), ds[0]["target_xyz"].numpy(), atol=1e-4)

    # the ManiSkill trajectory replays with ManiSkill's own tool
    code = (
        "import spatialactor_core.sim.tasks, sys\n"
        "from mani_skill.trajectory.replay_trajectory import main, parse_args\n"
        f"main(parse_args(['--traj-path', '{root / meta['path'] / 'trajectory.h5'}', '-b', 'physx_cpu']))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr[-2000:]
    assert "1/1=100.00%" in out.stdout + out.stderr


def test_perturbations():
    from spatialactor_core.sim.demos import make_env
    from spatialactor_core.sim.observation import capture

    e = make_env(TASK, perturb="camera_pose")
    poses = []
    for seed in (0, 1, 0):
        e.reset(seed=seed)
        poses.append(capture(e).cam_to_world[0, :3])  # static cameras
    assert torch.equal(poses[0], poses[2]) and not torch.allclose(poses[0], poses[1])
    e.close()
    e = make_env("SA-StackColorCube-v1", perturb="mo_size")
    sizes = []
    for seed in (0, 1):
        _, info = e.reset(seed=seed)
        assert info["reconfigure"]
        sizes.append(e.unwrapped.cube_half_sizes[0])
    assert sizes[0] != sizes[1] and all(0.015 <= s <= 0.025 for s in sizes)
    e.close()
    with pytest.raises(ValueError, match="size perturbations"):
        make_env("SA-PlugCharger-v1", perturb="ro_size")


def test_a_table_whose_rows_train_on_more_demos_than_its_scale_makes_gets_them():
    """The data-scaling rows at the cpu scale train on up to 320 demos per task, where the scale makes
    64 (8 per variation, LiftPegUpright's one variation 64): the table generates enough for its
    largest row, and only then, so that the other tables keep their demo sets (and run records)."""
    from spatialactor_core.experiments.tables import _min_per_task
    from spatialactor_core.sim.demos import demos_per_variation

    assert _min_per_task("replayable", 8, 64, 64) == 64
    assert _min_per_task("replayable", 8, 64, 320) == 320
    assert demos_per_variation("SA-LiftPegUpright-v1", 8, 320) == 320 and demos_per_variation(TASK, 8, 320) == 40
    assert _min_per_task("smoke", 1, None, 2) is None  # 8 colours x 1 are enough
    assert _min_per_task("smoke", 1, None, 9) == 9
