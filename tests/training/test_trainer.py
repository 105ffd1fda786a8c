"""Training: it learns, checkpoints atomically, resumes to the same result, and refuses bad input."""

from __future__ import annotations

import json
import sqlite3

import numpy as np
import pytest
import torch
from safetensors.torch import load_file

from spatialactor_core import ConfigError, WeightsError
from spatialactor_core.data.dataset import DatasetError
from spatialactor_core.checkpoints import latest_checkpoint
from spatialactor_core.training.trainer import TrainingError, TrainingStopped, train
from spatialactor_core.workspace import WorkspaceError

from .synthetic import toy_catalog, write_dataset


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    return write_dataset(tmp_path_factory.mktemp("demos"))


@pytest.fixture(scope="module")
def uri(tmp_path_factory):
    """One mlflow store for the module's runs (creating a store's tables takes seconds)."""
    return f"sqlite:///{tmp_path_factory.mktemp('mlflow') / 'mlflow.db'}"


def test_train_writes_checkpoints_and_tracks_to_sqlite(tmp_path, data):
    cat = toy_catalog(tmp_path)
    res = train(cat, cat.resolve("toy"), data_dir=data, runs_dir=tmp_path / "runs", progress=False)
    assert res.steps == 6 and len(res.losses) == 6
    assert all(torch.isfinite(torch.tensor(r["total"])) for r in res.losses)
    assert all(r["step_seconds"] > 0 for r in res.losses)  # each step's wall time, summed into run records
    assert res.checkpoint.name == "step-0000006" and (res.checkpoint / "model.safetensors").is_file()
    state = json.loads((res.checkpoint / "state.json").read_text())
    assert state["config_hash"] == cat.resolve("toy").hash
    db = sqlite3.connect(tmp_path / "runs" / "mlflow.db")
    (n,) = db.execute("select count(*) from metrics where key = 'train/total'").fetchone()
    assert n == 6
    again = train(cat, cat.resolve("toy"), data_dir=data, runs_dir=tmp_path / "runs", progress=False)
    assert again.reused and again.checkpoint == res.checkpoint


def test_resume_continues_to_the_same_result(tmp_path, data, uri):
    cat = toy_catalog(tmp_path)
    straight = train(cat, cat.resolve("toy"), data_dir=data, runs_dir=tmp_path / "a", progress=False, tracking_uri=uri)

    def kill_at_4(step, record):
        if step == 4:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        train(cat, cat.resolve("toy"), data_dir=data, runs_dir=tmp_path / "b", progress=False, tracking_uri=uri, on_step=kill_at_4)
    run_dir = next((tmp_path / "b").glob("toy-*"))
    assert latest_checkpoint(run_dir).name == "step-0000003"
    with pytest.raises(ConfigError, match="unfinished run exists at step 3; pass --resume"):
        train(cat, cat.resolve("toy"), data_dir=data, runs_dir=tmp_path / "b", progress=False, tracking_uri=uri)
    resumed = train(cat, cat.resolve("toy"), data_dir=data, runs_dir=tmp_path / "b", progress=False, resume=True, tracking_uri=uri)
    a = load_file(str(straight.checkpoint / "model.safetensors"))
    b = load_file(str(resumed.checkpoint / "model.safetensors"))
    for key in a:
        torch.testing.assert_close(a[key], b[key], rtol=1e-5, atol=1e-6, msg=key)
    assert [r["total"] for r in resumed.losses] == pytest.approx([r["total"] for r in straight.losses], rel=1e-4)


def test_sigterm_checkpoints_the_finished_step_and_stops(tmp_path, data, uri):
    """A scheduler's SIGTERM ends training after the step in progress, checkpointed, with the
    handler given back; the resumed run ends where the uninterrupted one does."""
    import os
    import signal

    cat = toy_catalog(tmp_path)
    before = signal.getsignal(signal.SIGTERM)

    def term_at_2(step, record):
        if step == 2:
            os.kill(os.getpid(), signal.SIGTERM)

    runs = tmp_path / "runs"
    with pytest.raises(TrainingStopped, match="stopped by SIGTERM after step 2 of 6, checkpointed there; .*--resume"):
        train(cat, cat.resolve("toy"), data_dir=data, runs_dir=runs, progress=False, tracking_uri=uri, on_step=term_at_2)
    assert signal.getsignal(signal.SIGTERM) is before
    run_dir = next(runs.glob("toy-*"))
    assert latest_checkpoint(run_dir).name == "step-0000002"  # not the step before: nothing lost
    resumed = train(cat, cat.resolve("toy"), data_dir=data, runs_dir=runs, progress=False, resume=True, tracking_uri=uri)
    straight = train(cat, cat.resolve("toy"), data_dir=data, runs_dir=tmp_path / "straight", progress=False,
                     tracking_uri=uri)  # fmt: skip
    assert [r["total"] for r in resumed.losses] == pytest.approx([r["total"] for r in straight.losses], rel=1e-4)


def test_config_hash_mismatch_and_corrupt_checkpoint(tmp_path, data, uri):
    cat = toy_catalog(tmp_path)
    res = train(cat, cat.resolve("toy", sets=["train.steps=3"]), data_dir=data, runs_dir=tmp_path / "r", progress=False, tracking_uri=uri)
    state_file = res.checkpoint / "state.json"
    state = json.loads(state_file.read_text())
    state_file.write_text(json.dumps({**state, "config_hash": "0123456789ab"}))
    with pytest.raises(ConfigError, match="checkpoint has config hash 0123456789ab"):
        train(cat, cat.resolve("toy", sets=["train.steps=3"]), data_dir=data, runs_dir=tmp_path / "r", resume=True, tracking_uri=uri)
    (res.checkpoint / "optimizer.safetensors").write_bytes(b"garbage")
    with pytest.raises(WeightsError, match="corrupt or incomplete checkpoint"):
        train(cat, cat.resolve("toy", sets=["train.steps=3"]), data_dir=data, runs_dir=tmp_path / "r", resume=True, tracking_uri=uri)


def test_nan_loss_stops_with_a_clear_error(tmp_path, uri):
    bad = write_dataset(tmp_path / "bad", episodes=1, nan_proprio=True)
    cat = toy_catalog(tmp_path)
    with pytest.raises(TrainingError, match="non-finite loss at step 0"):
        train(cat, cat.resolve("toy"), data_dir=bad, runs_dir=tmp_path / "runs", progress=False, tracking_uri=uri)


def test_non_finite_targets_are_refused_before_training(tmp_path, uri):
    bad = write_dataset(tmp_path / "bad", episodes=1, nan_target=True)
    cat = toy_catalog(tmp_path)
    with pytest.raises(WorkspaceError, match="SA-Synthetic-v1: 2 of 2 keyframe targets are not finite"):
        train(cat, cat.resolve("toy"), data_dir=bad, runs_dir=tmp_path / "runs", progress=False, tracking_uri=uri)
    assert not (tmp_path / "runs").exists() or not list((tmp_path / "runs").glob("toy-*/checkpoints"))


def test_targets_outside_the_workspace_are_refused_naming_task_count_range_and_box(tmp_path, uri):
    data = write_dataset(tmp_path / "d", episodes=2)
    cat = toy_catalog(tmp_path)
    box = "model.workspace_bounds=[[-0.4,-0.5,-0.05],[0.4,0.5,0.6]]"  # the table frame, not the base frame
    with pytest.raises(WorkspaceError) as err:
        train(cat, cat.resolve("toy", sets=[box]), data_dir=data, runs_dir=tmp_path / "runs", progress=False,
              tracking_uri=uri)  # fmt: skip
    msg = str(err.value)
    assert box in msg and "SA-Synthetic-v1: 4 of 4 keyframe targets lie outside" in msg and "x 0." in msg


def test_missing_and_empty_dataset(tmp_path, uri):
    cat = toy_catalog(tmp_path)
    with pytest.raises(DatasetError, match="does not exist"):
        train(cat, cat.resolve("toy"), data_dir=tmp_path / "nowhere", runs_dir=tmp_path / "runs", tracking_uri=uri)
    (tmp_path / "empty").mkdir()
    with pytest.raises(DatasetError, match="has no keyframes"):
        train(cat, cat.resolve("toy"), data_dir=tmp_path / "empty", runs_dir=tmp_path / "runs", tracking_uri=uri)


FINETUNE = """
toy-ft:
  paper: {table: none, row: fine-tune}
  base: toy
  train: {init_from: "entry:toy", steps: 1, warmup_steps: 0, lr: 1.0e-12}
toy-loop-a:
  paper: {table: none, row: cycle}
  base: toy
  train: {init_from: "entry:toy-loop-b"}
toy-loop-b:
  paper: {table: none, row: cycle}
  base: toy
  train: {init_from: "entry:toy-loop-a"}
toy-wide:
  paper: {table: none, row: other architecture}
  base: toy
  override:
    model: {width: 64}
"""


def test_init_from_entry_trains_it_first_and_starts_from_its_weights(tmp_path, data, uri):
    cat = toy_catalog(tmp_path, FINETUNE)
    runs = tmp_path / "runs"
    ft = train(cat, cat.resolve("toy-ft"), data_dir=data, runs_dir=runs, progress=False, tracking_uri=uri)
    upstream = train(cat, cat.resolve("toy"), data_dir=data, runs_dir=runs, progress=False, tracking_uri=uri)
    assert upstream.reused and upstream.steps == 6  # trained by the fine-tune call, re-used here
    before, after = load_file(str(upstream.checkpoint / "model.safetensors")), load_file(str(ft.checkpoint / "model.safetensors"))
    fresh = cat.build(cat.resolve("toy").config)
    params = [n for n, _ in fresh.named_parameters() if n in before]  # BatchNorm statistics move with any forward
    assert len(params) > 10
    moved = [n for n in params if not torch.allclose(before[n], after[n], atol=1e-6)]
    assert not moved  # one step at lr 1e-12 from the upstream's weights stays at them
    scratch = fresh.state_dict()
    assert any(not torch.allclose(scratch[n], before[n]) for n in params)


def test_init_from_a_path_another_architecture_and_a_cycle_are_refused(tmp_path, data, uri):
    cat = toy_catalog(tmp_path, FINETUNE)
    runs = tmp_path / "runs"
    with pytest.raises(ConfigError, match="init_from cycle: toy-loop-a -> toy-loop-b -> toy-loop-a"):
        train(cat, cat.resolve("toy-loop-a"), data_dir=data, runs_dir=runs, progress=False, tracking_uri=uri)
    missing = tmp_path / "nowhere"
    with pytest.raises(WeightsError, match="nowhere"):
        train(cat, cat.resolve("toy", sets=[f"train.init_from={missing}"]), data_dir=data, runs_dir=runs,
              progress=False, tracking_uri=uri)  # fmt: skip
    wide = train(cat, cat.resolve("toy-wide"), data_dir=data, runs_dir=runs, progress=False, tracking_uri=uri)
    with pytest.raises(WeightsError, match="another architecture"):
        train(cat, cat.resolve("toy", sets=[f"train.init_from={wide.run_dir}"]), data_dir=data, runs_dir=runs,
              progress=False, tracking_uri=uri)  # fmt: skip
    assert not list(runs.glob("toy-loop-*")) and len(list(runs.glob("toy-*"))) == 1  # nothing half-written


def test_augmentation_that_falls_back_to_the_identity_says_so(tmp_path, uri):
    data = write_dataset(tmp_path / "d", episodes=2)
    cat = toy_catalog(tmp_path)
    from spatialactor_core.data.dataset import KeyframeDataset

    xyz = torch.from_numpy(np.stack([p for _, p in KeyframeDataset(data).target_positions()]))
    lo, hi = (xyz.min(0).values - 1e-3).tolist(), (xyz.max(0).values + 1e-3).tolist()
    box = f"model.workspace_bounds=[{lo},{hi}]"  # holds the targets, but hardly any moved target
    with pytest.warns(UserWarning, match=r"SE\(3\) augmentation fell back to the identity for \d+ of 24 samples"):
        result = train(cat, cat.resolve("toy", sets=[box]), data_dir=data, runs_dir=tmp_path / "runs", progress=False,
                       tracking_uri=uri)  # fmt: skip
    assert result.losses[-1]["aug_fallback_fraction"] > 0.05
    db = sqlite3.connect(uri.removeprefix("sqlite:///"))
    tags = dict(db.execute("select key, value from tags where run_uuid = ?", (result.mlflow_run_id,)))
    assert float(tags["augmentation_fallback_fraction"]) > 0.05 and "fell back" in tags["augmentation_warning"]


def test_moving_the_tcp_needs_the_suite_proprio_layout(tmp_path, data, uri):
    cat = toy_catalog(tmp_path)
    sets = ["train.aug_moves_tcp=true", "model.proprio_dim=5"]
    with pytest.raises(ConfigError, match=r"train.aug_moves_tcp .* model.proprio_dim is 5"):
        train(cat, cat.resolve("toy", sets=sets), data_dir=data, runs_dir=tmp_path / "runs", progress=False, tracking_uri=uri)
