"""One test per hook of the plugin contract (the meta-tests check that each hook has one)."""

from __future__ import annotations

from pathlib import Path
from typing import Literal

import pytest

from spatialactor_core import Catalog, RegistryError, WeightsError, WeightsRef, hookimpl
from spatialactor_core.config.base import PositionEncodingConfig


class _RegistersAKind:
    class IdentityPosConfig(PositionEncodingConfig):
        kind: Literal["identity_pos_test"] = "identity_pos_test"

    @hookimpl
    def spatialactor_register_components(self, registry):
        registry.add(self.IdentityPosConfig, build=lambda cfg, ctx: None, tiny=self.IdentityPosConfig)


def test_hook_spatialactor_register_components():
    cat = Catalog.discover(autoload=False, plugins=[("mine", _RegistersAKind())])
    assert "identity_pos_test" in cat.components.kinds("posenc")
    assert cat.components.entry("posenc", "identity_pos_test").plugin == "mine"
    with pytest.raises(RegistryError, match=r"registered by both plugin 'mine' \(distribution <extra>\) and plugin 'again'"):
        Catalog.discover(autoload=False, plugins=[("mine", _RegistersAKind()), ("again", _RegistersAKind())])


def test_hook_spatialactor_register_ablations():
    class Toggles:
        @hookimpl
        def spatialactor_register_ablations(self, ablations):
            def disable_nothing(cfg, catalog):
                """Removes nothing."""
                return cfg

            ablations.add("nothing", disable_nothing, paper="n/a")

    cat = Catalog.discover(autoload=False, plugins=[("toggles", Toggles())])
    entry = cat.ablations.entry("nothing")
    assert entry.plugin == "toggles" and entry.doc == "Removes nothing."
    with pytest.raises(RegistryError, match="'sgm' is registered by both"):
        cat.ablations.add("sgm", entry.apply, paper="x", plugin="other")

    class Undocumented:
        @hookimpl
        def spatialactor_register_ablations(self, ablations):
            ablations.add("silent", lambda cfg, catalog: cfg, paper="n/a")

    with pytest.raises(RegistryError, match="'silent' needs a docstring"):
        Catalog.discover(autoload=False, plugins=[("undoc", Undocumented())])


def test_hook_spatialactor_resolve_weights(tmp_path, monkeypatch):
    store = tmp_path / "store"
    (store / "org--model").mkdir(parents=True)
    monkeypatch.setenv("SPATIALACTOR_WEIGHTS", str(store))
    cat = Catalog.discover(autoload=False)
    assert cat.resolve_weights(WeightsRef(name="org/model")) == store / "org--model"
    explicit = tmp_path / "explicit"
    explicit.mkdir()
    assert cat.resolve_weights(WeightsRef(name="x", path=explicit)) == explicit

    with pytest.raises(WeightsError, match="does not exist"):
        cat.resolve_weights(WeightsRef(name="x", path=tmp_path / "missing"))
    with pytest.raises(WeightsError, match=r"'org/other' not found locally; looked in: .*org--other"):
        cat.resolve_weights(WeightsRef(name="org/other"))

    class Mirror:
        @hookimpl
        def spatialactor_resolve_weights(self, ref):
            return tmp_path if ref.name == "org/other" else None

    cat = Catalog.discover(autoload=False, plugins=[("mirror", Mirror())])
    assert cat.resolve_weights(WeightsRef(name="org/other")) == Path(tmp_path)
    assert cat.resolve_weights(WeightsRef(name="org/model")) == store / "org--model"


COMMAND_PLUGIN = '''
from spatialactor_core.hookspecs import hookimpl


def _hello(args):
    print(f"hello {args.who}")
    return 0


@hookimpl
def spatialactor_add_commands(subparsers):
    p = subparsers.add_parser("hello", help="Say hello.")
    p.add_argument("who")
    p.set_defaults(func=_hello)
'''


def test_hook_spatialactor_add_commands(tmp_path, monkeypatch, capsys):
    from spatialactor_core.cli import main

    from .fakeplugin import make_distribution

    monkeypatch.syspath_prepend(str(make_distribution(tmp_path / "a", "sa-hello", "sa_hello", COMMAND_PLUGIN)))
    assert main(["hello", "world"]) == 0
    assert capsys.readouterr().out == "hello world\n"
    assert main(["--no-plugin", "sa_hello", "plugins"]) == 0
    capsys.readouterr()
    clash = COMMAND_PLUGIN.replace('"hello"', '"train"')
    monkeypatch.syspath_prepend(str(make_distribution(tmp_path / "b", "sa-clash", "sa_clash", clash)))
    assert main(["plugins"]) == 2
    err = capsys.readouterr().err
    assert "plugin 'sa_clash' adds a command that clashes" in err and "train" in err
