"""Plugin mistakes that used to pass silently are errors naming the kind (or plugin) and the
distribution: at registration, at build, in ``spatialactor plugins`` and when a checkpoint is loaded."""

from __future__ import annotations

import json
import sys
from types import SimpleNamespace

import pytest
import torch

from spatialactor_core import Catalog
from spatialactor_core.build import BuildContext
from spatialactor_core.checkpoints import CONFIG_FILE, load_policy, save_policy
from spatialactor_core.cli import main
from spatialactor_core.config.base import ModelConfig
from spatialactor_core.errors import PluginError, RegistryError
from spatialactor_core.interfaces.specs import FeatureSpec
from spatialactor_core.testing import tiny_pipeline_config, tiny_registry

from .fakeplugin import GOOD_PLUGIN, echo_variant, make_distribution

KIND = "kind fusion.{kind} (plugin 'sa_mistake', distribution sa-mistake 0.1)"


@pytest.fixture
def install(tmp_path, monkeypatch):
    """``install(source)`` puts a one-module distribution ``sa-mistake`` (plugin ``sa_mistake``) on the path."""

    def install(source: str, dist: str = "sa-mistake", module: str = "sa_mistake") -> None:
        monkeypatch.syspath_prepend(str(make_distribution(tmp_path / module, dist, module, source)))
        monkeypatch.delitem(sys.modules, module, raising=False)  # each test imports its own source

    return install


def test_a_default_of_the_wrong_type_fails_at_registration(install):
    install(echo_variant("bad_default").replace(
        'kind: Literal["bad_default"] = "bad_default"', 'kind: Literal["bad_default"] = "bad_default"\n    width: int = "wide"'))  # fmt: skip
    with pytest.raises(RegistryError) as exc:
        Catalog.discover()
    assert str(exc.value).startswith(f"{KIND.format(kind='bad_default')}: invalid default in EchoFusionConfig: width: ")
    assert "(default 'wide')" in str(exc.value)


def test_a_hook_without_hookimpl_is_reported(install):
    install(echo_variant("unmarked").replace("@hookimpl\n", ""))
    with pytest.raises(PluginError) as exc:
        Catalog.discover()
    msg = str(exc.value)
    assert "plugin 'sa_mistake' (distribution sa-mistake 0.1) defines 'spatialactor_register_components' without @hookimpl" in msg
    assert "(fix the plugin, or skip it with --no-plugin sa_mistake)" in msg
    assert "unmarked" not in Catalog.discover(blocked=["sa_mistake"]).components.kinds("fusion")


def test_an_unknown_hook_offers_the_closest_one(install):
    install(echo_variant("typo").replace("def spatialactor_register_components(", "def spatialactor_register_component("))
    with pytest.raises(PluginError, match="plugin 'sa_mistake' \\(distribution sa-mistake 0.1\\) implements unknown hook "
                                          "'spatialactor_register_component'; did you mean 'spatialactor_register_components'\\?"):  # fmt: skip
        Catalog.discover()


@pytest.mark.parametrize(
    "kind, build, tiny, message",
    [
        ("void", "return None", None, "build() returned NoneType, expected an instance of "
                                      "spatialactor_core.interfaces.fusion.FusionGate"),
        ("wrong_module", "return nn.Identity()", None, "build() returned Identity, expected an instance of "
                                                       "spatialactor_core.interfaces.fusion.FusionGate"),
        ("wrong_tiny", None, "lambda: ModelConfig()", "tiny() returned ModelConfig, expected a EchoFusionConfig"),
    ],
)  # fmt: skip
def test_build_and_tiny_must_return_what_the_slot_needs(install, kind, build, tiny, message):
    source = echo_variant(kind, build) if build else echo_variant(kind)
    if tiny is not None:
        source = "from spatialactor_core.config.base import ModelConfig\n" + source.replace("tiny=EchoFusionConfig", f"tiny={tiny}")
    install(source)
    entry = Catalog.discover().components.entry("fusion", kind)
    with pytest.raises(RegistryError) as exc:
        entry.build(entry.tiny(), BuildContext(ModelConfig(), {"geometry": {"s8": FeatureSpec(4, 8)}}))
    assert str(exc.value) == f"{KIND.format(kind=kind)}: {message}"


def test_a_duplicate_kind_names_both_distributions_and_the_way_out(install):
    install(GOOD_PLUGIN)
    install(GOOD_PLUGIN, "sa-echo-plugin", "sa_echo_plugin")  # first on sys.path, so found first
    with pytest.raises(RegistryError) as exc:
        Catalog.discover()
    assert str(exc.value) == (
        "kind 'echo_fusion' for slot 'fusion' is registered by both plugin 'sa_echo_plugin' (distribution "
        "sa-echo-plugin 0.1) and plugin 'sa_mistake' (distribution sa-mistake 0.1); uninstall one, or skip one "
        "with --no-plugin sa_mistake"
    )
    assert "echo_fusion" in Catalog.discover(blocked=["sa_mistake"]).components.kinds("fusion")


def test_plugins_exits_non_zero_when_a_plugin_failed_to_load(install, capsys):
    assert main(["plugins"]) == 0
    install("import not_a_module_xyz\n")
    assert main(["plugins"]) == 1
    assert "FAILED: plugin 'sa_mistake' from distribution 'sa-mistake' 0.1 failed to load" in capsys.readouterr().out


@pytest.mark.hostile  # a stand-in for the policy: save_policy reads only its config and state dict
def test_a_checkpoint_names_the_distribution_of_a_kind_nobody_provides(install, tmp_path):
    install(GOOD_PLUGIN, "sa-echo-plugin", "sa_echo_plugin")
    cfg = tiny_pipeline_config(depth_expert=None, fusion=Catalog.discover().tiny("fusion", "echo_fusion"))
    save_policy(SimpleNamespace(config=cfg, state_dict=lambda: {"w": torch.zeros(1)}), tmp_path / "ckpt")
    meta = json.loads((tmp_path / "ckpt" / CONFIG_FILE).read_text())
    assert meta["providers"]["fusion"] == {"kind": "echo_fusion", "distribution": "sa-echo-plugin", "version": "0.1"}
    assert meta["providers"]["geometry"]["distribution"] == "spatialactor"
    with pytest.raises(RegistryError) as exc:
        load_policy(tmp_path / "ckpt", tiny_registry())  # without the echo plugin
    msg = str(exc.value)
    assert msg.startswith(f"{tmp_path / 'ckpt' / CONFIG_FILE}: fusion.kind: unknown kind 'echo_fusion'")
    assert msg.endswith("; fusion kind 'echo_fusion' was provided by distribution 'sa-echo-plugin' 0.1 when it was saved: "
                        "install it (or stop blocking its plugin)")  # fmt: skip
