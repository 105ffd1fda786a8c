"""Every plugin distribution of the repository (``plugins/*/pyproject.toml``) declares its
``spatialactor`` entry points as installed, and every installed entry point names a module whose
``spatialactor_*`` hooks are marked ``@hookimpl`` and whose import is light (no transformers, no
timm: those load inside ``build``)."""

from __future__ import annotations

import importlib.metadata as md
import subprocess
import sys
from pathlib import Path

import pytest

from spatialactor_core.plugins import ENTRY_POINT_GROUP

ROOT = Path(__file__).resolve().parents[2]
DISTRIBUTIONS = sorted(p.parent for p in (ROOT / "plugins").glob("*/pyproject.toml"))
ENTRY_POINTS = sorted(md.entry_points(group=ENTRY_POINT_GROUP), key=lambda ep: ep.name)
HEAVY = ("transformers", "timm")


@pytest.mark.parametrize("directory", DISTRIBUTIONS, ids=lambda p: p.name)
def test_the_distribution_declares_the_entry_points_it_installs(directory: Path) -> None:
    tomllib = pytest.importorskip("tomllib")
    project = tomllib.loads((directory / "pyproject.toml").read_text())["project"]
    declared = project.get("entry-points", {}).get(ENTRY_POINT_GROUP, {})
    installed = {ep.name: ep.value for ep in ENTRY_POINTS if ep.dist is not None and ep.dist.name == project["name"]}
    assert declared, f"{directory / 'pyproject.toml'} declares no [project.entry-points.{ENTRY_POINT_GROUP}]"
    assert installed == declared, f"{project['name']}: installed {installed}, declared {declared} (reinstall it?)"


def test_there_are_entry_points() -> None:
    assert {"clip", "dino", "depth_anything"} <= {ep.name for ep in ENTRY_POINTS}


@pytest.mark.parametrize("entry_point", ENTRY_POINTS, ids=lambda ep: ep.name)
def test_the_entry_point_marks_its_hooks_and_imports_light(entry_point: md.EntryPoint) -> None:
    module = entry_point.load()
    hooks = [name for name in dir(module) if name.startswith(f"{ENTRY_POINT_GROUP}_")]
    assert hooks, f"{entry_point.value} implements no hook"
    for name in hooks:
        assert hasattr(getattr(module, name), f"{ENTRY_POINT_GROUP}_impl"), f"{entry_point.value}.{name} lacks @hookimpl"
    code = f"import sys, {entry_point.value}; print([m for m in {HEAVY!r} if m in sys.modules])"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]", f"importing {entry_point.value} imports {out.stdout.strip()}"
