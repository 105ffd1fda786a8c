"""The distribution declares its plugin entry point, and the plugin module imports light."""

from __future__ import annotations

import importlib
import subprocess
import sys
from pathlib import Path

import pytest

PYPROJECT = Path(__file__).resolve().parents[1] / "pyproject.toml"


def test_entry_point_declared() -> None:
    tomllib = pytest.importorskip("tomllib")
    project = tomllib.loads(PYPROJECT.read_text())["project"]
    assert project["entry-points"]["spatialactor"] == {"dino": "spatialactor_dino.plugin"}
    module = importlib.import_module("spatialactor_dino.plugin")
    assert hasattr(module.spatialactor_register_components, "spatialactor_impl")  # marked @hookimpl


def test_plugin_import_is_light() -> None:
    code = "import sys, spatialactor_dino.plugin; print('transformers' in sys.modules or 'timm' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"
