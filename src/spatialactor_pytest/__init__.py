"""pytest plugin (entry point ``pytest11``): the kind contract of ``spatialactor_core.contract`` as tests.

``pytest --spatialactor-dist NAME`` adds one test per kind of the installed distribution NAME, and
``--spatialactor-kinds KIND[,KIND]`` one per named kind (``KIND`` or ``SLOT.KIND``); with both, the
named kinds of NAME. A distribution or kind that is missing, or whose plugin failed to load, is a
usage error, not a silently smaller test run. Without these options the plugin does nothing, and
importing it imports nothing of spatialactor (the core loads only once an option is given).
"""

from __future__ import annotations

import pytest

__all__ = ["ContractItem", "pytest_addoption", "pytest_collection_modifyitems"]


def pytest_addoption(parser: pytest.Parser) -> None:
    group = parser.getgroup("spatialactor", "spatialactor kind contracts")
    group.addoption("--spatialactor-dist", metavar="NAME", default=None,
                    help="Check every kind the installed distribution NAME registers.")  # fmt: skip
    group.addoption("--spatialactor-kinds", metavar="KIND[,KIND]", default=None,
                    help="Check these kinds (KIND or SLOT.KIND), of --spatialactor-dist if given.")  # fmt: skip


@pytest.hookimpl(tryfirst=True)  # before -k/-m deselection, which then applies to these tests too
def pytest_collection_modifyitems(session: pytest.Session, config: pytest.Config, items: list[pytest.Item]) -> None:
    dist, kinds = config.getoption("--spatialactor-dist"), config.getoption("--spatialactor-kinds")
    if dist is None and kinds is None:
        return
    from spatialactor_core import Catalog
    from spatialactor_core.contract import select_kinds
    from spatialactor_core.errors import SpatialActorError

    try:
        catalog = Catalog.discover()
        entries = select_kinds(catalog, [k for k in (kinds or "").split(",") if k], dist)
    except SpatialActorError as exc:
        raise pytest.UsageError(f"spatialactor contracts: {exc}") from None
    parent = ContractCollector.from_parent(session, name="spatialactor-contracts")
    items.extend(ContractItem.from_parent(parent, name=f"{e.slot}-{e.kind}", catalog=catalog, entry=e) for e in entries)


class ContractCollector(pytest.Collector):
    """The parent of the generated contract tests (their node ids read ``spatialactor-contracts::SLOT-KIND``)."""

    def collect(self) -> list[pytest.Item]:
        return []


class ContractItem(pytest.Item):
    """One kind's contract check."""

    def __init__(self, *, catalog: object, entry: object, **kwargs: object) -> None:
        super().__init__(**kwargs)
        self.catalog, self.entry = catalog, entry

    def runtest(self) -> None:
        import tempfile
        from pathlib import Path

        from spatialactor_core.contract import check_kind

        with tempfile.TemporaryDirectory(prefix="spatialactor-check-") as tmp:
            check_kind(self.catalog, self.entry, Path(tmp))

    def repr_failure(self, excinfo: pytest.ExceptionInfo[BaseException], style: object = None) -> str:
        from spatialactor_core.errors import ContractError

        if isinstance(excinfo.value, ContractError):
            return str(excinfo.value)
        return super().repr_failure(excinfo)

    def reportinfo(self) -> tuple[str, None, str]:
        return "spatialactor-contracts", None, f"contract of {self.entry.origin}"
