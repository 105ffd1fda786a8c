"""Hostile input and faults (#13) that need ManiSkill: evaluations keyed by the checkpoint's
identity, demo workers that leave no scratch file, unknown task ids and corrupt manifests,
results and episode records refused before anything is written."""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path

import pytest
import torch

pytestmark = pytest.mark.sim

pytest.importorskip("mani_skill")

TASK = "SA-PickColorCube-v1"


def _parser():
    from spatialactor_core.sim.cli import spatialactor_add_commands

    p = argparse.ArgumentParser(prog="spatialactor")
    spatialactor_add_commands(subparsers=p.add_subparsers(dest="cmd"))
    return p


def _run(argv: list[str]) -> int:
    args = _parser().parse_args(argv)
    return args.func(args)


def _one_line(text: str) -> str:
    text = text.strip()
    assert text and "\n" not in text and "Traceback" not in text, text
    return text


def _checkpoint(path: Path, value: float) -> Path:
    """A policy checkpoint of the tiny config whose single tensor holds ``value``."""
    from spatialactor_core.checkpoints import save_policy
    from spatialactor_core.pipeline import build_policy
    from spatialactor_core.testing import tiny_pipeline_config, tiny_registry

    torch.manual_seed(0)
    policy = build_policy(tiny_pipeline_config(), tiny_registry())
    with torch.no_grad():
        next(policy.parameters()).fill_(value)
    return save_policy(policy, path)


def test_another_checkpoint_at_the_same_path_is_refused_naming_both(tmp_path, capsys):
    from spatialactor_core.sim.evaluate import checkpoint_identity, evaluate
    from spatialactor_core.sim.policies import RandomPolicy

    path, out = tmp_path / "ckpt", tmp_path / "eval"
    first = checkpoint_identity(_checkpoint(path, 0.0))
    # an episode evaluated for the first checkpoint (a random policy stands in for it)
    evaluate(lambda: RandomPolicy(seed=0), TASK, episodes=1, seeds=[0], out_dir=out, policy_name=str(path),
             policy_id=first, max_keyframes=1, progress=False)  # fmt: skip
    before = (out / "results.json").read_text()

    second = checkpoint_identity(_checkpoint(path, 1.0))  # retrained into the same path
    assert second["config_hash"] == first["config_hash"] and second["weights_sha256"] != first["weights_sha256"]
    assert _run(["eval", "--policy", str(path), "--suite", TASK, "--episodes", "2", "--seeds", "0", "--out", str(out),
                 "--max-keyframes", "1"]) == 2  # fmt: skip
    err = _one_line(capsys.readouterr().err)
    assert err.startswith(f"error: {out / 'results.json'} holds episodes of '{path}' (config hash "
                          f"{first['config_hash']}, weights sha256 {first['weights_sha256'][:16]}...), but this run "
                          f"evaluates '{path}' (config hash {second['config_hash']}, weights sha256 ")  # fmt: skip
    assert f"weights sha256 {first['weights_sha256'][:16]}" in err and f"weights sha256 {second['weights_sha256'][:16]}" in err
    assert "merged into one table" in err
    assert (out / "results.json").read_text() == before  # nothing merged, nothing lost

    # the same checkpoint at another path is the same model: it resumes
    moved = _checkpoint(tmp_path / "moved", 0.0)
    evaluate(lambda: RandomPolicy(seed=0), TASK, episodes=2, seeds=[0], out_dir=out, policy_name=str(moved),
             policy_id=checkpoint_identity(moved), max_keyframes=1, progress=False)  # fmt: skip
    assert sorted(json.loads((out / "results.json").read_text())["episodes"]) == [f"{TASK}|0|0", f"{TASK}|0|1"]


def test_demo_workers_leave_no_scratch_file_also_on_failure(tmp_path, monkeypatch):
    import spatialactor_core.sim.demos as demos

    root = tmp_path / "demos"
    legacy = root / ".scratch" / f"scratch-{TASK}-999999999.h5"  # left by an earlier version's dead worker
    legacy.parent.mkdir(parents=True)
    legacy.write_bytes(b"")
    monkeypatch.setattr(demos, "_ENVS", {})  # a fresh env, so that this test sees its scratch file made
    summary = demos.generate_demos(TASK, 1, root, variations=[0], progress=False)
    assert summary["new"] == 1

    def leftovers() -> list[str]:
        return sorted(str(p.relative_to(root)) for p in root.rglob("*")
                      if p.name.startswith(".scratch") or p.name.startswith("scratch-"))  # fmt: skip

    assert leftovers() == []
    h5 = sorted(str(p.relative_to(root)) for p in root.rglob("*.h5"))
    assert all(p.startswith(f"episodes/{TASK}/") for p in h5) and len(h5) == 2  # trajectory.h5, keyframes.h5

    def crash(self, keyframes):
        raise RuntimeError("renderer lost")

    first_envs = demos._ENVS
    monkeypatch.setattr(demos, "_ENVS", {})
    monkeypatch.setattr(demos.DemoEnv, "render_keyframes", crash)
    with pytest.raises(RuntimeError, match="renderer lost"):
        demos.generate_demos(TASK, 1, root, variations=[1], progress=False)
    assert leftovers() == []
    for env in [*first_envs.values(), *demos._ENVS.values()]:
        env.close()  # closing writes nothing either
    assert leftovers() == []


def test_unknown_task_ids_list_the_known_ones_and_write_nothing(tmp_path, capsys):
    from spatialactor_core.sim.tasks import TASKS

    assert _run(["demos", "--suite", "SA-PickCube-v9", "--per-variation", "1", "--out", str(tmp_path / "d")]) == 2
    err = _one_line(capsys.readouterr().err)
    assert "unknown task id(s) SA-PickCube-v9" in err and all(t in err for t in TASKS)
    assert not (tmp_path / "d").exists()  # no manifest first
    assert _run(["eval", "--policy", "oracle", "--suite", "SA-PickCube-v9", "--out", str(tmp_path / "e")]) == 2
    err = _one_line(capsys.readouterr().err)
    assert "unknown task id(s) SA-PickCube-v9" in err and TASK in err
    assert not (tmp_path / "e").exists()


def test_corrupt_manifest_results_and_meta_are_named_and_kept(tmp_path, capsys):
    demos = tmp_path / "demos"
    demos.mkdir()
    (demos / "manifest.json").write_text('{"format": 1, "suite": "sm')
    assert _run(["demos", "--suite", TASK, "--per-variation", "1", "--out", str(demos)]) == 2
    assert _one_line(capsys.readouterr().err).startswith(f"error: {demos / 'manifest.json'} is corrupt or truncated")
    assert (demos / "manifest.json").read_text() == '{"format": 1, "suite": "sm'

    (demos / "manifest.json").unlink()
    episode = demos / "episodes" / TASK / "v00_i0000_s0"
    episode.mkdir(parents=True)
    (episode / "meta.json").write_bytes(b"")
    assert _run(["demos", "--suite", TASK, "--per-variation", "1", "--out", str(demos)]) == 2
    assert _one_line(capsys.readouterr().err).startswith(f"error: {episode / 'meta.json'} is corrupt or truncated")
    assert not (demos / "manifest.json").exists()

    out = tmp_path / "eval"
    out.mkdir()
    (out / "results.json").write_bytes(b"")
    assert _run(["eval", "--policy", "oracle", "--suite", TASK, "--out", str(out)]) == 2
    assert _one_line(capsys.readouterr().err).startswith(f"error: {out / 'results.json'} is corrupt or truncated")
    assert (out / "results.json").read_bytes() == b""
    assert os.listdir(out) == ["results.json"]


def test_trace_refuses_what_it_cannot_trace_naming_the_file(tmp_path, capsys):
    assert _run(["trace", str(tmp_path / "nowhere")]) == 2
    assert "no evaluation results here" in _one_line(capsys.readouterr().err)
    old = tmp_path / "old"
    old.mkdir()
    record = {"task": TASK, "seed": 0, "episode": 0, "env_seed": 10000000, "variation": 0, "success": False,
              "status": "planning_failed"}  # fmt: skip
    (old / "results.json").write_text(json.dumps({"config": {}, "episodes": {f"{TASK}|0|0": record}}))
    assert _run(["trace", str(old)]) == 2
    err = _one_line(capsys.readouterr().err)
    assert str(old / "results.json") in err and "without recorded keyframes" in err
    assert _run(["trace", str(old), "--limit", "0"]) == 2
    assert "--limit" in _one_line(capsys.readouterr().err)
    assert sorted(os.listdir(old)) == ["results.json"]  # nothing written


def test_a_path_mplib_cannot_time_is_a_failed_plan_not_a_crash():
    """mplib's TOPP raises RuntimeError("Fail to parameterize path") for some found paths (a policy's
    keyframe did so in a cpu-scale evaluation, ending it); the planner reports it as no plan, so the
    screw motion falls back to RRTConnect and the executor fails that keyframe instead."""
    from types import SimpleNamespace

    import numpy as np
    import sapien

    from spatialactor_core.sim.planning import ChainPlanner, PlanningFailed

    calls = []

    def untimeable(*args, **kwargs):
        calls.append("screw")
        raise RuntimeError("Fail to parameterize path")

    def rrt(*args, **kwargs):
        calls.append("rrt")
        return {"status": "Success", "position": np.zeros((0, 7))}

    planner = ChainPlanner.__new__(ChainPlanner)
    planner.base_env = SimpleNamespace(control_timestep=0.05, agent=None)
    planner.solver = SimpleNamespace(planner=SimpleNamespace(plan_screw=untimeable, plan_qpos_to_pose=rrt),
                                     use_point_cloud=False)  # fmt: skip
    pose, qpos = sapien.Pose([0.5, 0.0, 0.2]), np.zeros(9)
    assert planner.plan_screw(pose, qpos) is None and calls == ["screw", "screw"]  # retried once, as any failure
    planner.qpos = lambda: qpos
    planner.follow = lambda result, refine_steps=0: None
    assert planner.move(pose) == "rrt"  # the fallback runs
    planner.solver.planner.plan_qpos_to_pose = untimeable
    with pytest.raises(PlanningFailed, match="no screw or RRTConnect path"):
        planner.move(pose)

    def other(*args, **kwargs):
        raise RuntimeError("mplib: something else")

    planner.solver.planner.plan_screw = other
    with pytest.raises(RuntimeError, match="something else"):  # other errors are not swallowed
        planner.plan_screw(pose, qpos)


def test_a_seed_whose_scene_cannot_be_placed_is_a_failed_seed_not_a_crash(tmp_path, monkeypatch):
    """A scene with no collision-free placement for its seed (PlaceColorSphere's narrow region did
    it to one seed of a 320-per-task set, and the whole generation stopped) counts as that seed
    failing, as an unsolved one does: the unit records it and takes its next seed."""
    import spatialactor_core.sim.demos as demos
    from spatialactor_core.seeds import demo_seeds
    from spatialactor_core.sim import episode_store as store
    from spatialactor_core.sim import placement

    real_sample, real_create = placement.PlacementSampler.sample, demos.DemoEnv.create.__func__
    armed = {"on": False}

    def first_scene_fails(self, radius, min_gap=0.0):
        if armed["on"]:  # the first scene after the env's warm-up reset
            armed["on"] = False
            raise placement.PlacementError("no free spot (injected)")
        return real_sample(self, radius, min_gap)

    def create(cls, *args, **kwargs):
        env = real_create(cls, *args, **kwargs)
        armed["on"] = True
        return env

    monkeypatch.setattr(demos, "_ENVS", {})
    monkeypatch.setattr(placement.PlacementSampler, "sample", first_scene_fails)
    monkeypatch.setattr(demos.DemoEnv, "create", classmethod(create))
    root = tmp_path / "demos"
    summary = demos.generate_demos(TASK, 1, root, variations=[0], progress=False)
    assert summary["new"] == 1 and summary["units_given_up"] == 0
    seed0 = json.loads((root / "manifest.json").read_text())["seed0"]
    seeds = demo_seeds(seed0, 0, 0, 2)
    assert store.failure_path(root, TASK, 0, seeds[0]).is_file()  # the seed that could not be placed
    (episode,) = (root / "episodes" / TASK).iterdir()
    assert json.loads((episode / "meta.json").read_text())["seed"] == seeds[1]  # the unit's next seed
    for env in demos._ENVS.values():
        env.close()


def test_an_evaluation_scene_that_cannot_be_placed_is_named(tmp_path, monkeypatch):
    """An episode's scene with no collision-free placement cannot be evaluated (skipping it would
    change what the success rate averages over): the error names the task, seed and episode, and
    the episodes evaluated before it are kept."""
    import spatialactor_core.sim.demos as demos
    from spatialactor_core.sim import placement
    from spatialactor_core.sim.evaluate import evaluate
    from spatialactor_core.sim.policies import RandomPolicy

    out = tmp_path / "eval"
    evaluate(lambda: RandomPolicy(seed=0), TASK, episodes=1, seeds=[0], out_dir=out, policy_name="random",
             max_keyframes=1, progress=False)  # fmt: skip
    before = (out / "results.json").read_text()

    real_sample, real_make = placement.PlacementSampler.sample, demos.make_env
    armed = {"on": False}

    def never_once_made(self, radius, min_gap=0.0):  # the env's own reset at construction places as usual
        if armed["on"]:
            raise placement.PlacementError("no free spot (injected)")
        return real_sample(self, radius, min_gap)

    def make_env(*args, **kwargs):
        env = real_make(*args, **kwargs)
        armed["on"] = True
        return env

    monkeypatch.setattr(placement.PlacementSampler, "sample", never_once_made)
    monkeypatch.setattr(demos, "make_env", make_env)
    with pytest.raises(placement.PlacementError, match=rf"{TASK} evaluation seed 0, episode 1 \(scene seed \d+, "
                       r"variation \d+\): the scene cannot be placed: no free spot \(injected\)"):  # fmt: skip
        evaluate(lambda: RandomPolicy(seed=0), TASK, episodes=2, seeds=[0], out_dir=out, policy_name="random",
                 max_keyframes=1, progress=False)  # fmt: skip
    assert (out / "results.json").read_text() == before
