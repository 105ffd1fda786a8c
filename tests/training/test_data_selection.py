"""What a run trains on: the cameras of `model.views` by name and the tasks of `data.suite`, with
names the dataset lacks refused before any training."""

from __future__ import annotations

import json

import pytest
import torch

from spatialactor_core import ConfigError
from spatialactor_core.config.experiment import DataConfig
from spatialactor_core.data.dataset import DatasetError, KeyframeDataset
from spatialactor_core.policy_io import camera_rig_of
from spatialactor_core.training.trainer import train

from .synthetic import TASK, toy_catalog, write_dataset


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    return write_dataset(tmp_path_factory.mktemp("demos"), episodes=2)


def test_views_are_selected_by_name_in_order(data):
    full = KeyframeDataset(data)[1]
    picked = KeyframeDataset.for_data(data, DataConfig(suite=TASK), views=("c", "a"))[1]
    assert full["rgb"].shape[0] == 3 and picked["rgb"].shape[0] == 2
    for key in ("rgb", "depth", "intrinsics", "cam_to_world"):
        assert torch.equal(picked[key], full[key][[2, 0]]), key
    assert torch.equal(picked["proprio"], full["proprio"])


def test_a_single_camera_entry_trains_on_that_camera_through_virtual_views(tmp_path, data):
    """One camera's cloud rendered into the virtual views trains, and evaluation renders that
    camera; one camera seen directly is refused before training: the head triangulates views."""
    cat = toy_catalog(tmp_path)
    sets = ["model.views=[b]", "train.steps=1", "train.warmup_steps=0"]
    resolved = cat.resolve("toy", sets=[*sets, "model.virtual_views={stages: 1}"])
    result = train(cat, resolved, data_dir=data, runs_dir=tmp_path / "runs", progress=False,
                   tracking_uri=f"sqlite:///{tmp_path / 'mlflow.db'}")  # fmt: skip
    assert result.steps == 1
    assert camera_rig_of(result.checkpoint)["views"] == ("b",)  # what evaluation renders
    with pytest.raises(ConfigError, match=r"model.views=\['b'\] and no model.virtual_views: .* at least 2 views"):
        train(cat, cat.resolve("toy", sets=sets), data_dir=data, runs_dir=tmp_path / "runs2", progress=False)


@pytest.mark.parametrize(
    ("sets", "error", "needles"),
    [
        (["model.views=[a, front]"], ConfigError, ["model.views", "['front']", "['a', 'b', 'c']"]),
        (["model.views=[]"], ConfigError, ["model.views", "at least 1 item"]),
        (["model.views=[a, a, b]"], ConfigError, ["views=['a', 'a', 'b'] names a camera twice"]),
        (["data.suite=smoke"], DatasetError, ["no episodes of SA-PickColorCube-v1", "data.suite='smoke'", f"it has: {TASK}"]),
        (["data.suite=nonsense"], ConfigError, ["data.suite: unknown suite 'nonsense'"]),
        ([f"data.tasks=[{TASK}]", "data.suite=smoke"], ConfigError, [f"data.tasks ['{TASK}'] are not tasks of data.suite='smoke'"]),
    ],
)
def test_names_the_dataset_lacks_are_refused_before_training(tmp_path, data, sets, error, needles):
    cat = toy_catalog(tmp_path)
    with pytest.raises(error) as exc:
        train(cat, cat.resolve("toy", sets=sets), data_dir=data, runs_dir=tmp_path / "runs", progress=False)
    for needle in needles:
        assert needle in str(exc.value)
    assert not (tmp_path / "runs").exists()


def test_a_dataset_without_camera_names_cannot_select_views(tmp_path):
    root = write_dataset(tmp_path / "d", episodes=1)
    meta_path = next(root.glob("episodes/*/*/meta.json"))
    meta = json.loads(meta_path.read_text())
    del meta["views"]
    meta_path.write_text(json.dumps(meta))
    assert len(KeyframeDataset(root)) == 2  # every view, as stored, needs no names
    with pytest.raises(DatasetError, match="records no camera names"):
        KeyframeDataset(root, views=("a",))
