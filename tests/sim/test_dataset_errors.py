"""Dataset loader errors (no simulator)."""

from __future__ import annotations

import json

import pytest

from spatialactor_core.data.dataset import DatasetError, KeyframeDataset, collate


def test_missing_dir_names_path(tmp_path):
    missing = tmp_path / "nope"
    with pytest.raises(DatasetError, match=str(missing)):
        KeyframeDataset(missing)


def test_empty_dir_names_path(tmp_path):
    with pytest.raises(DatasetError, match="no keyframes"):
        KeyframeDataset(tmp_path)


def test_meta_without_h5(tmp_path):
    ep = tmp_path / "episodes" / "SA-X-v1" / "v00_i0000_s0"
    ep.mkdir(parents=True)
    (ep / "meta.json").write_text(json.dumps({"task": "SA-X-v1", "num_keyframes": 1, "episode_id": "e"}))
    with pytest.raises(DatasetError, match="keyframes.h5"):
        KeyframeDataset(tmp_path)


def test_collate_empty():
    with pytest.raises(ValueError):
        collate([])


def test_importing_sim_does_not_import_maniskill():
    import subprocess
    import sys

    code = "import sys, spatialactor_core.sim, spatialactor_core.data.dataset, spatialactor_core.sim.cli; print('mani_skill' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"
