"""The registry is open: user files and plugins extend the project's registry, presets size plugin
kinds, ``--disable`` acts on the config ``--set`` made, and evaluation settings stay out of the
training identity."""

from __future__ import annotations

import textwrap
from pathlib import Path
from typing import Literal

import pytest
import yaml

from spatialactor_core import Catalog, ConfigError
from spatialactor_core.cli import main
from spatialactor_core.config.base import PositionEncodingConfig
from spatialactor_core.hookspecs import hookimpl

from .test_registry_file import ROOT, write

USER = """
schema: 1
configs:
  mine:
    base: full
    paper: {table: mine, row: mine}
    override: {fusion: {mid_channels: 8}}
tables:
  my_table: {paper: mine, rows: [full, mine]}
"""


def user_file(tmp_path: Path, text: str = USER, name: str = "user.yaml") -> Path:
    path = tmp_path / name
    path.write_text(textwrap.dedent(text))
    return path


def test_a_user_registry_extends_the_project_one(catalog, tmp_path):
    cat = Catalog(catalog.pm, catalog.report, registry_path=write(tmp_path), user_registries=[user_file(tmp_path)])
    assert cat.entries() == ["full", "mine"]
    assert cat.config("mine").pipeline.fusion.mid_channels == 8  # inherits the project's entry
    assert cat.registry_file.tables["my_table"].rows == ("full", "mine")
    assert cat.registry_file.where("mine").startswith(str(tmp_path / "user.yaml"))


def test_a_name_the_project_has_needs_replace_true(catalog, tmp_path):
    clash = user_file(tmp_path, """
        schema: 1
        configs:
          full: {base: full, paper: {table: t, row: r}}
    """)
    cat = Catalog(catalog.pm, catalog.report, registry_path=write(tmp_path), user_registries=[clash])
    with pytest.raises(ConfigError) as exc:
        cat.entries()
    msg = str(exc.value)
    assert f"{clash}:4: entry 'full' is already defined at {tmp_path / 'registry.yaml'}:" in msg
    assert "replace: true" in msg

    replacing = user_file(tmp_path, """
        schema: 1
        configs:
          full:
            replace: true
            paper: {table: t, row: r}
            pipeline:
              semantic: {kind: clip, arch: tiny}
              geometry: {kind: depth_resnet}
              fusion: {kind: raw_only}
              posenc: {kind: none}
              head: {kind: heatmap_se3}
    """, "replacing.yaml")
    cat = Catalog(catalog.pm, catalog.report, registry_path=write(tmp_path), user_registries=[replacing])
    assert cat.config("full").pipeline.fusion.kind == "raw_only"
    typo = user_file(tmp_path, "schema: 1\nconfigs:\n  fulll: {base: full, replace: true}\n", "typo.yaml")
    cat = Catalog(catalog.pm, catalog.report, registry_path=write(tmp_path), user_registries=[typo])
    with pytest.raises(ConfigError, match="entry 'fulll' says `replace: true`, but no registry before it defines"):
        cat.entries()


def test_the_cli_registry_option_extends_the_project_registry(tmp_path, capsys):
    path = user_file(tmp_path, """
        schema: 1
        configs:
          my-spatialactor: {base: spatialactor, paper: {table: mine, row: r}, override: {fusion: {mid_channels: 64}}}
    """)
    assert main(["--registry", str(path), "registry", "show", "my-spatialactor"]) == 0
    fusion = yaml.safe_load(capsys.readouterr().out)["config"]["pipeline"]["fusion"]
    assert fusion["kind"] == "sgm_gate" and fusion["mid_channels"] == 64
    assert main(["--registry", str(path), "registry", "show", "rvt2-baseline"]) == 0  # the project's entries stay


class _Contributes:
    def __init__(self, added):
        self.added = added

    @hookimpl
    def spatialactor_add_registry_entries(self):
        return self.added


def test_hook_spatialactor_add_registry_entries(catalog, tmp_path):
    mapping = {"schema": 1, "configs": {"from-plugin": {"base": "full", "paper": {"table": "p", "row": "p"}}},
               "tables": {"plugin_table": {"rows": ["from-plugin", "full"]}}}  # fmt: skip
    from_file = user_file(tmp_path, "schema: 1\nscales:\n  tiny-scale: {preset: small}\n", "plugin.yaml")
    pm_cat = Catalog.discover(plugins=[("adds", _Contributes(mapping)), ("adds_file", _Contributes(from_file))],
                              registry_path=write(tmp_path))  # fmt: skip
    assert "from-plugin" in pm_cat.entries() and "plugin_table" in pm_cat.registry_file.tables
    assert pm_cat.registry_file.scales["tiny-scale"].preset == "small"
    assert pm_cat.config("from-plugin") == pm_cat.config("full")
    assert pm_cat.registry_file.where("from-plugin") == "plugin 'adds' (distribution <extra>)"
    # a user file comes after the plugins, and may replace what they added
    user = user_file(tmp_path, "schema: 1\nconfigs:\n  from-plugin: {base: full, paper: {table: u, row: u}}\n")
    pm_cat = Catalog.discover(plugins=[("adds", _Contributes(mapping))], registry_path=write(tmp_path),
                              user_registries=[user])  # fmt: skip
    with pytest.raises(ConfigError, match="entry 'from-plugin' is already defined at plugin 'adds'"):
        pm_cat.entries()


class _SmallPosenc:
    class WavyPosConfig(PositionEncodingConfig):
        kind: Literal["wavy_pos"] = "wavy_pos"
        width: int = 512
        waves: int = 16

    @hookimpl
    def spatialactor_register_components(self, registry):
        cls = self.WavyPosConfig
        registry.add(cls, build=lambda cfg, ctx: None, tiny=lambda: cls(width=8))


def test_preset_tiny_sizes_a_plugin_kind_by_its_own_tiny(tmp_path):
    root = ROOT.replace("kinds:\n", "unlisted_kinds: tiny\n    kinds:\n").replace("{kind: rotary3d}", "{kind: wavy_pos, waves: 4}")
    cat = Catalog.discover(plugins=[("wavy", _SmallPosenc())], registry_path=write(tmp_path, root=root))
    assert cat.config("full").pipeline.posenc.width == 512  # the paper preset: as written
    small = cat.config("full", preset="small").pipeline
    assert small.posenc.width == 8 and small.posenc.waves == 4  # what tiny() sets; the rest as written
    assert small.fusion.mid_channels == 8  # kinds the preset lists keep its settings


def test_disable_acts_on_the_config_that_set_made(capsys):
    # --set makes the fusion a concat; then `sgm` removes it and the depth expert (before, the toggle
    # ran first and --set brought the fusion back without its expert)
    code = main(["ablate", "spatialactor", "--set", "fusion.kind=concat", "--disable", "sgm", "--dry-run"])
    out = capsys.readouterr().out
    assert code == 0 and "pipeline.fusion.kind: 'concat' -> 'raw_only'" in out
    # a toggle whose work --set already did is an error that says so, not a silent twin run
    assert main(["ablate", "spatialactor", "--set", "posenc.kind=learned2d", "--disable", "spt", "--dry-run"]) == 2
    err = capsys.readouterr().err
    assert "--disable spt changes nothing: the config already lacks what it removes" in err


def test_disable_after_a_preset_sizes_the_kinds_it_brings(catalog):
    # `decouple` brings the entangled encoder; under --preset tiny it is the tiny one, as in the entry
    via_cli = catalog.resolve("spatialactor-no-spt", ablate=["sgm", "decouple"], preset="tiny")
    assert via_cli.config.pipeline.geometry.variant == "tiny"
    assert via_cli.hash == catalog.resolve("rvt2-baseline", preset="tiny").hash


def test_eval_settings_are_not_part_of_the_training_hash(catalog):
    a = catalog.resolve("spatialactor", preset="tiny", sets=["eval.episodes=5"])
    b = catalog.resolve("spatialactor", preset="tiny", sets=["eval.episodes=50", "eval.seeds=[7]"])
    assert a.hash == b.hash and a.eval_hash != b.eval_hash
    assert catalog.resolve("spatialactor", preset="tiny", sets=["train.steps=5", "train.warmup_steps=1"]).hash != a.hash
    from spatialactor_core.experiments import eval_dir

    assert eval_dir(Path("runs/x"), a, "heavy") != eval_dir(Path("runs/x"), b, "heavy")
    assert eval_dir(Path("runs/x"), a, "heavy").name == f"eval-heavy-{a.eval_hash[:8]}"
    assert a.eval_hash == catalog.resolve("spatialactor", preset="tiny", sets=["eval.episodes=5", "eval.noise=heavy"]).eval_hash
