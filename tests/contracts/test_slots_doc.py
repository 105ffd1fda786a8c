"""docs/slots.md's "add a depth expert in three files" works as written: the three files are
written out, the plugin the pyproject names is registered in-process (as its entry point would
be), it passes the contract kit, and the doc's registry entry builds into the tiny SpatialActor."""

from __future__ import annotations

import importlib
import re
import sys
import tomllib
from pathlib import Path

from spatialactor_core import Catalog
from spatialactor_core.contract import run_checks, select_kinds

DOC = Path(__file__).resolve().parents[2] / "docs" / "slots.md"


def section_files() -> dict[str, str]:
    """``{path: text}`` of the section's code blocks whose first line is a ``# path`` comment."""
    section = DOC.read_text().split("## Add a depth expert in three files", 1)[1].split("\n## ", 1)[0]
    return dict(re.findall(r"```(?:toml|python|yaml)\n# (\S+)\n(.*?)```", section, re.S))


def test_the_three_files_make_a_depth_expert_that_keeps_the_contract(tmp_path, monkeypatch):
    files = section_files()
    registry = files.pop("mine.yaml")
    assert sorted(files) == ["pyproject.toml", "src/my_depth_expert/model.py", "src/my_depth_expert/plugin.py"]
    for path, body in {**files, "mine.yaml": registry}.items():
        (tmp_path / path).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / path).write_text(body)
    project = tomllib.loads(files["pyproject.toml"])
    ((name, target),) = project["project"]["entry-points"]["spatialactor"].items()
    monkeypatch.syspath_prepend(str(tmp_path / project["tool"]["setuptools"]["packages"]["find"]["where"][0]))
    for module in ("my_depth_expert", "my_depth_expert.model", "my_depth_expert.plugin"):
        monkeypatch.delitem(sys.modules, module, raising=False)

    cat = Catalog.discover(plugins=[(name, importlib.import_module(target))], user_registries=[tmp_path / "mine.yaml"])
    entries = select_kinds(cat, ["depth_expert.patch_expert"])
    assert run_checks(cat, entries) == [(entries[0], None)]
    cfg = cat.config("spatialactor-patch-expert", preset="tiny")
    assert cfg.pipeline.depth_expert.channels == 8  # the tiny preset applies the kind's own tiny()
    policy = cat.build(cfg)  # its levels pair with the tiny geometry encoder's scales
    assert policy.depth_expert.frozen and not any(p.requires_grad for p in policy.depth_expert.parameters())
