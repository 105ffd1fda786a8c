"""Shared fixtures. Tests never touch the network: sockets are disabled (pytest-socket, see
pyproject.toml) and the model hubs are switched to offline mode before anything imports them."""

from __future__ import annotations

import os

os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("TRANSFORMERS_OFFLINE", "1")
os.environ.setdefault("MLFLOW_DISABLE_TELEMETRY", "true")

import pytest  # noqa: E402


def pytest_addoption(parser: pytest.Parser) -> None:
    parser.addoption("--device", default=os.environ.get("SPATIALACTOR_TEST_DEVICE", "cpu"), help="torch device for tests")


@pytest.fixture(autouse=True)
def _annotation_checks(request: pytest.FixtureRequest):
    """The jaxtyping/beartype hook (``--jaxtyping-packages`` in pyproject.toml) checks every annotation;
    a ``hostile`` test switches it off, since it hands the code what the annotations forbid on purpose
    to test the checks that production runs (without the hook)."""
    if request.node.get_closest_marker("hostile") is None:
        yield
        return
    import jaxtyping

    jaxtyping.config.update("jaxtyping_disable", True)
    try:
        yield
    finally:
        jaxtyping.config.update("jaxtyping_disable", False)


@pytest.fixture
def device(request: pytest.FixtureRequest) -> str:
    return request.config.getoption("--device")


@pytest.fixture
def load_benchmark(monkeypatch: pytest.MonkeyPatch):
    """``load_benchmark("name")``: ``benchmarks/name.py`` as a module (benchmarks are scripts, not a
    package), with ``benchmarks/`` on ``sys.path`` for the imports between them (undone after)."""
    import importlib.util
    from pathlib import Path

    benchmarks = Path(__file__).resolve().parents[1] / "benchmarks"
    monkeypatch.syspath_prepend(str(benchmarks))

    def load(name: str):
        spec = importlib.util.spec_from_file_location(name, benchmarks / f"{name}.py")
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
        return module

    return load


@pytest.fixture(scope="session")
def catalog():
    """Every plugin that is installed (built-ins and the three plugin distributions)."""
    from spatialactor_core import Catalog

    return Catalog.discover()
