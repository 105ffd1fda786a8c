"""Plugin discovery through real entry points of throwaway distributions written to disk."""

from __future__ import annotations

import pytest

from spatialactor_core import Catalog
from spatialactor_core.build import BuildContext
from spatialactor_core.config.base import ModelConfig
from spatialactor_core.errors import PluginError, RegistryError
from spatialactor_core.interfaces.specs import FeatureSpec
from spatialactor_core.plugins import AUTOLOAD_ENV, make_plugin_manager

from .fakeplugin import GOOD_PLUGIN, make_distribution


@pytest.fixture
def good_dist(tmp_path, monkeypatch):
    root = make_distribution(tmp_path / "good", "sa-echo-plugin", "sa_echo_plugin", GOOD_PLUGIN)
    monkeypatch.syspath_prepend(str(root))
    return root


def test_third_party_plugin_is_found_listed_and_buildable(good_dist):
    cat = Catalog.discover()
    names = {info.name: info for info in cat.report.loaded}
    assert names["sa_echo_plugin"].distribution == "sa-echo-plugin"
    assert names["sa_echo_plugin"].version == "0.1"
    assert "echo_fusion" in cat.components.kinds("fusion")
    entry = cat.components.entry("fusion", "echo_fusion")
    assert entry.plugin == "sa_echo_plugin"
    specs = {"s8": FeatureSpec(4, 8)}
    module = entry.build(entry.tiny(), BuildContext(ModelConfig(), {"geometry": specs}))
    assert module.feature_specs == specs
    assert "nothing" in cat.ablations.names()


def test_broken_plugin_is_reported_by_name_and_the_others_still_load(tmp_path, monkeypatch, good_dist):
    broken = make_distribution(tmp_path / "bad", "sa-broken-plugin", "sa_broken_plugin", "import not_a_module_xyz\n")
    monkeypatch.syspath_prepend(str(broken))
    cat = Catalog.discover()
    assert len(cat.report.failed) == 1
    msg = str(cat.report.failed[0])
    assert "'sa_broken_plugin'" in msg and "'sa-broken-plugin'" in msg and "not_a_module_xyz" in msg
    assert "echo_fusion" in cat.components.kinds("fusion")
    with pytest.raises(PluginError, match="sa_broken_plugin"):
        Catalog.discover(strict=True)


def test_two_plugins_claiming_one_kind_name_both(tmp_path, monkeypatch, good_dist):
    twin = make_distribution(tmp_path / "twin", "sa-twin-plugin", "sa_twin_plugin", GOOD_PLUGIN)
    monkeypatch.syspath_prepend(str(twin))
    with pytest.raises(RegistryError) as exc:
        Catalog.discover()
    assert "sa_echo_plugin" in str(exc.value) and "sa_twin_plugin" in str(exc.value)
    assert "'echo_fusion'" in str(exc.value)


def test_duplicate_entry_point_names_are_rejected(tmp_path, monkeypatch, good_dist):
    other = make_distribution(tmp_path / "o", "sa-other", "sa_other_mod", GOOD_PLUGIN, ep_name="sa_echo_plugin")
    monkeypatch.syspath_prepend(str(other))
    with pytest.raises(PluginError, match="declared by both"):
        make_plugin_manager()


def test_blocking_and_autoload_switch(good_dist, monkeypatch):
    cat = Catalog.discover(blocked=["sa_echo_plugin"])
    assert "echo_fusion" not in cat.components.kinds("fusion")
    assert "sa_echo_plugin" in cat.report.blocked
    monkeypatch.setenv(AUTOLOAD_ENV, "1")
    cat = Catalog.discover()
    assert "echo_fusion" not in cat.components.kinds("fusion")
    assert {i.name for i in cat.report.loaded} >= {"builtins", "ablations"}


def test_unknown_hook_fails_check_pending(tmp_path, monkeypatch):
    src = "from spatialactor_core.hookspecs import hookimpl\n@hookimpl\ndef spatialactor_no_such_hook():\n    pass\n"
    root = make_distribution(tmp_path / "typo", "sa-typo", "sa_typo", src)
    monkeypatch.syspath_prepend(str(root))
    with pytest.raises(PluginError, match="unknown hook"):
        make_plugin_manager()


def test_nothing_runs_at_import():
    """Importing the core discovers nothing and imports no plugin and no simulator."""
    import subprocess
    import sys

    code = (
        "import sys, spatialactor_core, spatialactor_core.cli, spatialactor_core.sim;"
        "bad = [m for m in sys.modules if m.split('.')[0] in "
        "('spatialactor_builtins', 'spatialactor_clip', 'spatialactor_dino', 'spatialactor_depth_anything', 'mani_skill', 'mlflow')];"
        "print(bad); sys.exit(1 if bad else 0)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stdout + out.stderr


def test_blocking_a_name_no_plugin_has_lists_the_plugins(capsys):
    from spatialactor_core.cli import main

    with pytest.raises(PluginError) as exc:
        Catalog.discover(blocked=["dinoo"])
    msg = str(exc.value)
    assert "--no-plugin 'dinoo': no plugin has that name" in msg and "builtins" in msg and "dino" in msg
    assert main(["--no-plugin", "dinoo", "plugins"]) == 2
    assert "--no-plugin 'dinoo'" in capsys.readouterr().err
    assert main(["--no-plugin", "dino", "plugins"]) == 0
