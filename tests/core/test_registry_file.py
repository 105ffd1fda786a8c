"""registry.yaml resolution: inheritance, overrides, toggles, presets, --set, and bad input."""

from __future__ import annotations

import textwrap
from pathlib import Path

import pytest

from spatialactor_core import Catalog, ConfigError, RegistryError, config_hash

ROOT = """
schema: 1
presets:
  small:
    model: {width: 48, heads: 4}
    kinds:
      sgm_gate: {mid_channels: 8}
configs:
  full:
    paper: {table: t, row: r}
    pipeline:
      semantic: {kind: clip, arch: tiny}
      geometry: {kind: depth_resnet}
      depth_expert: {kind: depth_anything_v2, variant: tiny}
      fusion: {kind: sgm_gate, mid_channels: 32}
      posenc: {kind: rotary3d}
      head: {kind: heatmap_se3}
"""


def write(tmp_path: Path, extra: str = "", root: str = ROOT) -> Path:
    path = tmp_path / "registry.yaml"
    path.write_text(textwrap.dedent(root) + textwrap.indent(textwrap.dedent(extra), "  "))
    return path


def cat_for(catalog: Catalog, path: Path) -> Catalog:
    return Catalog(catalog.pm, catalog.report, registry_path=path)


def test_base_override_deep_merges_and_kind_change_replaces(catalog, tmp_path):
    cat = cat_for(catalog, write(tmp_path, """
        child:
          base: full
          override:
            fusion: {mid_channels: 16}
            posenc: {kind: learned2d}
            model: {width: 96}
        grandchild:
          base: child
          override:
            depth_expert: null
            fusion: {kind: raw_only}
    """))
    child = cat.config("child").pipeline
    assert child.fusion.kind == "sgm_gate" and child.fusion.mid_channels == 16
    assert child.posenc.kind == "learned2d"
    assert child.model.width == 96 and child.model.heads == 8
    grand = cat.config("grandchild").pipeline
    assert grand.depth_expert is None and grand.fusion.kind == "raw_only"
    assert grand.model.width == 96


def test_toggles_apply_in_order_and_equal_the_explicit_entry(catalog, tmp_path):
    cat = cat_for(catalog, write(tmp_path, """
        no-sgm: {base: full, ablate: [sgm], paper: {table: t, row: r2}}
        by-hand:
          base: full
          override: {depth_expert: null, fusion: {kind: raw_only}}
    """))
    via_cli = cat.resolve("full", ablate=["sgm"])
    assert via_cli.hash == cat.resolve("no-sgm").hash == cat.resolve("by-hand").hash
    assert via_cli.toggles == ("sgm",)
    assert cat.resolve("full").hash != via_cli.hash


def test_preset_then_sets(catalog, tmp_path):
    cat = cat_for(catalog, write(tmp_path))
    res = cat.resolve("full", preset="small", sets=["fusion.mid_channels=4", "train.steps=7", "train.warmup_steps=3", "model.heads=2"])
    p = res.config.pipeline
    assert (p.model.width, p.model.heads, p.fusion.mid_channels) == (48, 2, 4)
    assert res.config.train.steps == 7
    with pytest.raises(RegistryError, match="unknown preset 'huge'"):
        cat.resolve("full", preset="huge")


def test_hash_is_stable_and_tracks_content(catalog, tmp_path):
    cat = cat_for(catalog, write(tmp_path))
    a, b = cat.config("full"), cat.config("full")
    assert config_hash(a) == config_hash(b) and len(config_hash(a)) == 12
    assert config_hash(a) != config_hash(cat.config("full", sets=["train.seed=1"]))


def test_unknown_kind_lists_valid_ones(catalog, tmp_path):
    cat = cat_for(catalog, write(tmp_path, "bad: {base: full, override: {fusion: {kind: sgm_gat}}}\n"))
    with pytest.raises(RegistryError) as exc:
        cat.config("bad")
    msg = str(exc.value)
    assert "'sgm_gat'" in msg and "'sgm_gate'" in msg and "'raw_only'" in msg and "registry.yaml" in msg


def test_unknown_field_names_its_path_and_line(catalog, tmp_path):
    cat = cat_for(catalog, write(tmp_path, "\nbad:\n  base: full\n  override: {fusion: {mid_chanels: 3}}\n"))
    with pytest.raises(ConfigError) as exc:
        cat.config("bad")
    msg = str(exc.value)
    assert "fusion.mid_chanels: unknown field" in msg
    line = next(i for i, l in enumerate((tmp_path / "registry.yaml").read_text().splitlines(), 1) if l.strip() == "bad:")
    assert f"registry.yaml:{line}:" in msg


def test_mistyped_value_names_its_path(catalog, tmp_path):
    cat = cat_for(catalog, write(tmp_path))
    with pytest.raises(ConfigError, match=r"model\.width.*'wide'"):
        cat.config("full", sets=["model.width=wide"])


def test_malformed_yaml_names_file_and_line(catalog, tmp_path):
    path = tmp_path / "registry.yaml"
    path.write_text("schema: 1\nconfigs:\n  a: {base: [b\n  c: 1\n")
    with pytest.raises(ConfigError, match=r"registry\.yaml:\d+: malformed YAML"):
        cat_for(catalog, path).entries()


def test_inheritance_cycle_is_spelled_out(catalog, tmp_path):
    cat = cat_for(catalog, write(tmp_path, "a: {base: b}\nb: {base: c}\nc: {base: a}\n"))
    with pytest.raises(RegistryError, match="inheritance cycle: a -> b -> c -> a"):
        cat.config("a")


def test_unknown_base_and_entry_and_toggle(catalog, tmp_path):
    cat = cat_for(catalog, write(tmp_path, "orphan: {base: nobody}\n"))
    with pytest.raises(RegistryError, match="unknown base 'nobody'"):
        cat.config("orphan")
    with pytest.raises(RegistryError, match="unknown registry entry 'nope'.*full"):
        cat.config("nope")
    with pytest.raises(RegistryError, match="unknown ablation toggle 'sgn'.*'sgm'"):
        cat.config("full", ablate=["sgn"])


def test_cross_slot_requirement(catalog, tmp_path):
    cat = cat_for(catalog, write(tmp_path, "gateless: {base: full, override: {depth_expert: null}}\n"))
    with pytest.raises(ConfigError, match="fusion: kind 'sgm_gate' requires the 'depth_expert' slot"):
        cat.config("gateless")


def test_entry_with_unknown_key(catalog, tmp_path):
    cat = cat_for(catalog, write(tmp_path, "odd: {base: full, overide: {}}\n"))
    with pytest.raises(ConfigError, match="unknown key\\(s\\) overide"):
        cat.entries()


def test_replace_and_tiny_compose(catalog, tmp_path):
    cat = cat_for(catalog, write(tmp_path))
    cfg = cat.config("full")
    new = cat.replace(cfg, fusion=cat.tiny("fusion", "raw_only"), depth_expert=None)
    assert new.pipeline.fusion.kind == "raw_only" and new.pipeline.depth_expert is None
    assert cfg.pipeline.fusion.kind == "sgm_gate"  # the original is untouched
    with pytest.raises(ConfigError, match="requires the 'depth_expert'"):
        cat.replace(cfg, depth_expert=None)
    with pytest.raises(ConfigError, match="unknown slot"):
        cat.replace(cfg, decoder=None)


def test_unknown_kind_under_a_preset_names_preset_and_known_kinds(catalog, tmp_path):
    root = ROOT.replace("sgm_gate: {mid_channels: 8}", "sgm_gate: {mid_channels: 8}\n      clp: {arch: tiny}")
    cat = cat_for(catalog, write(tmp_path, root=root))
    cat.resolve("full")  # the paper preset does not use it
    with pytest.raises(RegistryError) as exc:
        cat.resolve("full", preset="small")
    msg = str(exc.value)
    assert "preset 'small': kinds: unknown kind(s) 'clp'" in msg and "semantic: clip, dino" in msg and "fusion:" in msg


def test_unknown_preset_kind_is_a_warning_while_a_plugin_is_not_loaded(tmp_path):
    root = ROOT.replace("sgm_gate: {mid_channels: 8}", "sgm_gate: {mid_channels: 8}\n      clp: {arch: tiny}")
    cat = Catalog.discover(blocked=["dino"], registry_path=write(tmp_path, root=root))
    with pytest.warns(UserWarning, match="unknown kind\\(s\\) 'clp'.*may be a kind of a plugin not loaded"):
        cat.resolve("full", preset="small")


def test_an_entry_written_twice_names_both_lines(catalog, tmp_path):
    path = write(tmp_path, "twin: {base: full, paper: {table: t, row: a}}\nother: {base: full}\ntwin: {base: full}\n")
    lines = [i for i, l in enumerate(path.read_text().splitlines(), 1) if l.strip().startswith("twin:")]
    with pytest.raises(ConfigError) as exc:
        cat_for(catalog, path).entries()
    assert f"registry.yaml:{lines[1]}:" in str(exc.value)
    assert f"'twin' is written twice, at lines {lines[0]} and {lines[1]}" in str(exc.value)


def test_a_key_written_twice_inside_an_entry_is_refused(catalog, tmp_path):
    path = write(tmp_path, "odd:\n  base: full\n  data: {demos_per_task: 5}\n  data: {demos_per_task: 7}\n")
    with pytest.raises(ConfigError, match="'data' is written twice"):
        cat_for(catalog, path).entries()


@pytest.mark.parametrize(
    ("tail", "needle"),
    [
        ("tables:\n  view: [full]\n", "table 'view' must be a mapping (name: value), got a list"),
        ("tables:\n  - view\n", "tables must be a mapping (name: value), got a list"),
        ("tables:\n  view: {rows: full}\n", "table 'view': rows must be a list, got a str"),
        ("presets:\n  - small\n", "presets must be a mapping"),
        ("scales:\n  smoke: [preset, tiny]\n", "scale 'smoke' must be a mapping"),
    ],
)
def test_a_list_where_a_mapping_belongs_is_a_clear_error(catalog, tmp_path, tail, needle):
    path = tmp_path / "registry.yaml"
    path.write_text("schema: 1\nconfigs:\n  full: {pipeline: {}}\n" + tail)
    with pytest.raises(ConfigError) as exc:
        cat_for(catalog, path).entries()
    assert needle in str(exc.value) and "registry.yaml" in str(exc.value)


def test_a_preset_kind_that_is_not_a_mapping_is_refused(catalog, tmp_path):
    cat = cat_for(catalog, write(tmp_path, root=ROOT.replace("sgm_gate: {mid_channels: 8}", "sgm_gate: 8")))
    with pytest.raises(ConfigError, match=r"registry\.yaml:\d+: preset 'small': kinds\.sgm_gate must be a mapping"):
        cat.entries()


@pytest.mark.parametrize(
    ("tail", "needle"),
    [
        ("presets:\n  small: {modle: {}}\n", "preset 'small': unknown key(s) modle; allowed: base, data, eval, kinds,"),
        ("tables:\n  view: {rows: [full], eval_nose: [none]}\n", "table 'view': unknown key(s) eval_nose; allowed:"),
        ("tables:\n  view: {rows: [full], claims: [{text: x, better: full, than: full, nosie: none}]}\n",
         "table 'view': claims[0]: unknown key(s) nosie"),
        ("scales:\n  smoke: {preset: tiny, seed: [0]}\n", "scale 'smoke': unknown key(s) seed; allowed:"),
        ("tables:\n  view: {rows: [full], eval_noise: [loud]}\n",
         "table 'view': eval_noise[0] must be 'none', 'light', 'middle' or 'heavy' (got 'loud')"),
    ],
)
def test_an_unknown_key_of_a_preset_table_claim_or_scale_names_file_and_line(catalog, tmp_path, tail, needle):
    path = tmp_path / "registry.yaml"
    path.write_text("schema: 1\nconfigs:\n  full: {pipeline: {}}\n" + tail)
    with pytest.raises(ConfigError) as exc:
        cat_for(catalog, path).entries()
    assert f"registry.yaml:5: {needle}" in str(exc.value)
