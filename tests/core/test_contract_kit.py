"""The contract kit on third-party plugin distributions written to disk: ``spatialactor check`` and
the ``pytest --spatialactor-dist`` plugin pass a good kind, fail a broken one by kind and
distribution, and refuse a distribution that is missing or failed to load."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from spatialactor_core import Catalog
from spatialactor_core.cli import main
from spatialactor_core.contract import run_checks, select_kinds
from spatialactor_core.errors import ContractError

from .fakeplugin import GOOD_PLUGIN, echo_variant, make_distribution

VOID_FAILURE = (
    "kind fusion.void_fusion (plugin 'sa_void_plugin', distribution sa-void-plugin 0.1): build() returned NoneType, "
    "expected an instance of spatialactor_core.interfaces.fusion.FusionGate"
)


@pytest.fixture
def dists(tmp_path, monkeypatch):
    roots = [
        make_distribution(tmp_path / "good", "sa-echo-plugin", "sa_echo_plugin", GOOD_PLUGIN),
        make_distribution(tmp_path / "void", "sa-void-plugin", "sa_void_plugin", echo_variant("void_fusion", "return None")),
    ]
    for root in roots:
        monkeypatch.syspath_prepend(str(root))
    return roots


def test_the_kit_passes_a_good_kind_and_fails_a_build_that_returns_none(dists):
    cat = Catalog.discover()
    (good,) = select_kinds(cat, dist="sa-echo-plugin")
    (void,) = select_kinds(cat, dist="sa_void_plugin")  # names normalise like pip's
    assert (good.kind, void.kind) == ("echo_fusion", "void_fusion")
    assert run_checks(cat, [good, void]) == [(good, None), (void, VOID_FAILURE)]
    assert select_kinds(cat, ["fusion.echo_fusion"]) == [good]
    with pytest.raises(ContractError, match="kind 'echo_fusion' is not registered by 'sa-void-plugin'"):
        select_kinds(cat, ["echo_fusion"], dist="sa-void-plugin")


def test_spatialactor_check_prints_pass_and_fail_per_kind(dists, capsys):
    assert main(["check", "--dist", "sa-echo-plugin"]) == 0
    assert capsys.readouterr().out == "PASS fusion.echo_fusion [sa-echo-plugin 0.1]\n1 passed, 0 failed\n"
    assert main(["check", "echo_fusion", "void_fusion"]) == 1
    out = capsys.readouterr().out
    assert out.splitlines() == ["PASS fusion.echo_fusion [sa-echo-plugin 0.1]", f"FAIL {VOID_FAILURE}", "1 passed, 1 failed"]


def test_check_fails_loudly_on_a_missing_or_broken_distribution(dists, tmp_path, monkeypatch, capsys):
    assert main(["check", "--dist", "sa-no-such-plugin"]) == 2
    assert "error: distribution 'sa-no-such-plugin' is not installed" in capsys.readouterr().err
    broken = make_distribution(tmp_path / "broken", "sa-broken", "sa_broken_mod", "raise RuntimeError('boom')\n")
    monkeypatch.syspath_prepend(str(broken))
    assert main(["check", "--dist", "sa-broken"]) == 2
    err = capsys.readouterr().err
    assert "distribution 'sa-broken': plugin 'sa_broken_mod' from distribution 'sa-broken' 0.1 failed to load" in err
    assert main(["check", "nope"]) == 2
    assert "kind 'nope' is not registered; kinds: semantic.clip" in capsys.readouterr().err


def test_the_pytest_plugin_runs_the_contract_of_a_distribution(dists, tmp_path):
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([*map(str, dists), os.environ.get("PYTHONPATH", "")]),
           "OMP_NUM_THREADS": "1"}  # fmt: skip

    def pytest_run(*args: str) -> subprocess.CompletedProcess[str]:
        cmd = [sys.executable, "-m", "pytest", "-p", "no:cacheprovider", "-q", *args]
        return subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=tmp_path, timeout=300)

    good = pytest_run("--spatialactor-dist", "sa-echo-plugin")
    assert good.returncode == 0 and "1 passed" in good.stdout, good.stdout + good.stderr
    void = pytest_run("--spatialactor-kinds", "void_fusion,fusion.echo_fusion")
    assert void.returncode == 1 and "1 failed, 1 passed" in void.stdout, void.stdout + void.stderr
    assert VOID_FAILURE in void.stdout
    missing = pytest_run("--spatialactor-dist", "sa-no-such-plugin")
    assert missing.returncode == 4 and "distribution 'sa-no-such-plugin' is not installed" in missing.stderr
    assert pytest_run().returncode == 5  # no option: the plugin adds nothing
