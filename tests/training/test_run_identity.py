"""A run belongs to its config *and* its data: another dataset is another run, a run refuses to
continue on another dataset, and a finished run that lost its ``latest`` pointer is re-used."""

from __future__ import annotations

import json
import shutil

import pytest

from spatialactor_core import ConfigError
from spatialactor_core.data.dataset import KeyframeDataset
from spatialactor_core.training.trainer import run_dir_for, train

from .synthetic import toy_catalog, write_dataset

SHORT = ["train.steps=3"]


@pytest.fixture(scope="module")
def uri(tmp_path_factory):
    return f"sqlite:///{tmp_path_factory.mktemp('mlflow') / 'mlflow.db'}"


def test_the_fingerprint_follows_the_data_not_its_path(tmp_path) -> None:
    a = write_dataset(tmp_path / "a", episodes=2)
    shutil.copytree(a, tmp_path / "copy")
    b = write_dataset(tmp_path / "b", episodes=3)
    fp = KeyframeDataset(a).fingerprint
    assert len(fp) == 16 and KeyframeDataset(tmp_path / "copy").fingerprint == fp
    assert KeyframeDataset(b).fingerprint != fp
    assert KeyframeDataset(b, demos_per_task=2).fingerprint == fp  # the same two episodes selected
    meta = next((tmp_path / "copy" / "episodes").glob("*/*/meta.json"))
    meta.write_text(json.dumps({**json.loads(meta.read_text()), "seed": 7}))
    assert KeyframeDataset(tmp_path / "copy").fingerprint != fp


def test_another_dataset_is_another_run_and_a_run_refuses_another_dataset(tmp_path, uri) -> None:
    a, b = write_dataset(tmp_path / "a", episodes=2), write_dataset(tmp_path / "b", episodes=3)
    cat = toy_catalog(tmp_path)
    resolved = cat.resolve("toy", sets=SHORT)
    runs = tmp_path / "runs"
    first = train(cat, resolved, data_dir=a, runs_dir=runs, progress=False, tracking_uri=uri)
    second = train(cat, resolved, data_dir=b, runs_dir=runs, progress=False, tracking_uri=uri)
    assert not second.reused and second.run_dir != first.run_dir
    fp_a, fp_b = KeyframeDataset(a).fingerprint, KeyframeDataset(b).fingerprint
    assert first.run_dir.name == f"toy-{resolved.hash}-d{fp_a[:8]}"
    state = json.loads((first.checkpoint / "state.json").read_text())
    assert state["data_fingerprint"] == fp_a and state["data_dir"] == str(a)
    # a run directory copied over the one of dataset b: its checkpoints were trained on a
    shutil.rmtree(second.run_dir)
    shutil.copytree(first.run_dir, run_dir_for(runs, resolved, fp_b))
    with pytest.raises(ConfigError) as err:
        train(cat, resolved, data_dir=b, runs_dir=runs, resume=True, progress=False, tracking_uri=uri)
    assert str(err.value) == (
        f"{second.run_dir}: trained on the dataset {a} (fingerprint {fp_a}), not on {b} (fingerprint {fp_b}); "
        "pass the run's --data, or use another --runs"
    )


def test_a_finished_run_without_its_latest_pointer_is_reused_not_retrained(tmp_path, uri) -> None:
    data = write_dataset(tmp_path / "d", episodes=2)
    cat = toy_catalog(tmp_path)
    resolved = cat.resolve("toy", sets=SHORT)
    first = train(cat, resolved, data_dir=data, runs_dir=tmp_path / "runs", progress=False, tracking_uri=uri)
    weights = (first.checkpoint / "model.safetensors").read_bytes()
    pointer = first.run_dir / "checkpoints" / "latest"
    for garbage in (None, b"\x00\x01 not a name"):
        pointer.unlink(missing_ok=True)
        if garbage is not None:
            pointer.write_bytes(garbage)
        with pytest.warns(UserWarning, match="newest complete checkpoint"):
            again = train(cat, resolved, data_dir=data, runs_dir=tmp_path / "runs", progress=False, tracking_uri=uri)
        assert again.reused and again.checkpoint == first.checkpoint and again.steps == 3
        assert (first.checkpoint / "model.safetensors").read_bytes() == weights
