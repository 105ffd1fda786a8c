"""Meta-tests: every hook has a test and a docs section, every toggle is used by a registry
entry and documented, every registry entry resolves, and the public API matches its inventory."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

import spatialactor_core
from spatialactor_core import hookspecs

ROOT = Path(__file__).resolve().parents[2]
DOCS = (ROOT / "docs" / "plugins.md").read_text()
HOOKS = sorted(n for n in vars(hookspecs) if n.startswith("spatialactor_"))


def test_there_are_hooks():
    assert HOOKS == [
        "spatialactor_add_commands",
        "spatialactor_add_registry_entries",
        "spatialactor_register_ablations",
        "spatialactor_register_components",
        "spatialactor_resolve_weights",
    ]


@pytest.mark.parametrize("hook", HOOKS)
def test_every_hook_has_a_test_and_docs(hook):
    sources = "\n".join(p.read_text() for p in (ROOT / "tests").rglob("test_*.py"))
    assert f"def test_hook_{hook}(" in sources, f"no test_hook_{hook}"
    assert re.search(rf"^### `{hook}`", DOCS, re.M), f"docs/plugins.md has no section for {hook}"


def test_every_toggle_is_used_and_documented(catalog):
    used = {t for name in catalog.entries() for t in catalog.registry_file.chain(name)[-1].ablate}
    for toggle in catalog.ablations.names():
        assert toggle in used, f"toggle {toggle!r} is used by no registry entry"
        assert re.search(rf"^### toggle `{toggle}`", DOCS, re.M), f"docs/plugins.md has no section for toggle {toggle}"


@pytest.mark.parametrize("preset", ["paper", "tiny"])
def test_every_registry_entry_resolves_and_cites_the_paper(catalog, preset):
    for name in catalog.entries():
        entry = catalog.registry_file.entries[name]
        assert entry.paper and entry.paper.table and entry.paper.row, f"{name} cites no table/row"
        catalog.resolve(name, preset=preset)


def test_public_api_matches_inventory():
    inventory = json.loads((Path(__file__).parent / "api_surface.json").read_text())
    assert sorted(spatialactor_core.__all__) == inventory["spatialactor_core"]
