"""Contract tests over every registered kind, through the kit the core ships
(:mod:`spatialactor_core.contract`, also ``spatialactor check`` and ``pytest --spatialactor-dist``):
they grow automatically as plugins add kinds, and a plugin that fails to load fails here instead of
silently taking its kinds' tests with it."""

from __future__ import annotations

import pytest

from spatialactor_core import Catalog
from spatialactor_core.contract import check_kind
from spatialactor_core.registry import KindEntry

CATALOG = Catalog.discover()


def test_every_installed_plugin_loads() -> None:
    assert not CATALOG.report.failed, "; ".join(map(str, CATALOG.report.failed))


@pytest.mark.parametrize("entry", list(CATALOG.components.all_kinds()), ids=lambda e: f"{e.slot}-{e.kind}")
def test_kind_contract(entry: KindEntry, tmp_path) -> None:
    check_kind(CATALOG, entry, tmp_path)
