"""The `spatialactor` command line: listing, resolution, dry-run ablation, and one-line errors."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from spatialactor_core.cli import build_parser, main

from ..core.fakeplugin import make_distribution


def run(capsys, *argv):
    code = main(list(argv))
    out = capsys.readouterr()
    return code, out.out, out.err


def test_plugins_lists_distributions_kinds_and_toggles(capsys):
    code, out, _ = run(capsys, "plugins")
    assert code == 0
    for needle in ("builtins", "spatialactor-clip", "spatialactor-depth-anything", "sgm_gate", "rotary3d",
                   "clip", "dino", "depth_anything_v2", "zoedepth", "decouple", "sgm", "spt"):
        assert needle in out, needle


def test_registry_list_and_show(capsys):
    code, out, _ = run(capsys, "registry", "list")
    assert code == 0 and "spatialactor" in out and "rvt2-baseline" in out and "tab:ablation" in out
    code, out, _ = run(capsys, "registry", "show", "spatialactor-decouple-only")
    doc = yaml.safe_load(out)
    assert code == 0 and len(doc["hash"]) == 12 and doc["ablate"] == ["spt", "sgm"]
    assert doc["config"]["pipeline"]["depth_expert"] is None


def test_ablate_dry_run_prints_config_diff_and_equal_entry(capsys):
    code, out, _ = run(capsys, "ablate", "spatialactor-no-spt", "--disable", "sgm", "--dry-run")
    assert code == 0
    assert "pipeline.fusion.kind: 'sgm_gate' -> 'raw_only'" in out
    assert "pipeline.depth_expert.kind: 'depth_anything_v2' -> '<absent>'" in out
    assert "identical to registry entry: spatialactor-decouple-only" in out
    doc = yaml.safe_load(out)
    assert doc["ablate"] == ["spt", "sgm"]


def test_ablate_with_set_and_preset(capsys):
    code, out, _ = run(capsys, "ablate", "spatialactor", "--disable", "spt", "--preset", "tiny",
                       "--set", "train.steps=3", "--set", "train.warmup_steps=1", "--dry-run")
    doc = yaml.safe_load(out)
    assert code == 0 and doc["config"]["train"]["steps"] == 3 and doc["config"]["pipeline"]["model"]["width"] == 96


@pytest.mark.parametrize(
    "argv, needle",
    [
        (["registry", "show", "nope"], "unknown registry entry 'nope'"),
        (["ablate", "spatialactor", "--disable", "sgn", "--dry-run"], "unknown ablation toggle 'sgn'"),
        (["registry", "show", "spatialactor", "--set", "fusion.mid_chanels=3"], "fusion.mid_chanels: unknown field"),
        (["registry", "show", "spatialactor", "--set", "fusion.kind=gate"], "unknown kind 'gate'"),
        (["registry", "show", "spatialactor", "--set", "nonsense"], "expected PATH=VALUE"),
        (["fields", "fusion.nope"], "unknown kind 'nope'"),
        (["registry", "show", "spatialactor", "--set", "train.steps=true"], "train.steps: Input should be a valid integer"),
        (["registry", "show", "spatialactor", "--set", "train.lr=.inf"], "train.lr: Input should be a finite number"),
        (["--no-plugin", "clipp", "plugins"], "--no-plugin 'clipp': no plugin has that name; plugins: "),
    ],
)
def test_bad_input_is_one_line_and_exit_2(capsys, argv, needle):
    code, _, err = run(capsys, *argv)
    assert code == 2
    assert err.startswith("error: ") and needle in err and err.count("\n") == 1 and "Traceback" not in err


def test_malformed_registry_file(capsys, tmp_path):
    bad = tmp_path / "reg.yaml"
    bad.write_text("schema: 1\nconfigs:\n  a: [\n")
    code, _, err = run(capsys, "--registry", str(bad), "registry", "list")
    assert code == 2 and f"{bad}:" in err and "malformed YAML" in err


def test_debug_shows_the_traceback():
    with pytest.raises(Exception, match="unknown registry entry"):
        main(["--debug", "registry", "show", "nope"])


def test_help_everywhere():
    parser = build_parser()
    sub = next(a for a in parser._actions if a.__class__.__name__ == "_SubParsersAction")
    for name, p in sub.choices.items():
        assert p.format_help(), name
    with pytest.raises(SystemExit) as exc:
        main(["ablate", "--help"])
    assert exc.value.code == 0


def test_fields_describes_settings(capsys):
    code, out, _ = run(capsys, "fields", "train")
    assert code == 0 and "warmup_steps" in out and "Linear warm-up steps." in out
    code, out, _ = run(capsys, "fields", "fusion.sgm_gate")
    assert code == 0 and "mid_channels" in out


def test_broken_plugin_from_the_command_line(tmp_path):
    """A real console-script run: a plugin that fails to import is named, --strict makes it fatal."""
    root = make_distribution(tmp_path, "sa-broken", "sa_broken_mod", "raise RuntimeError('boom at import')\n")
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(root), os.environ.get("PYTHONPATH", "")])}
    exe = Path(sys.executable).with_name("spatialactor")
    cmd = [str(exe)] if exe.exists() else [sys.executable, "-m", "spatialactor_core.cli"]
    ok = subprocess.run([*cmd, "registry", "list"], capture_output=True, text=True, env=env, timeout=300)
    assert ok.returncode == 0, ok.stderr
    assert "warning: plugin 'sa_broken_mod' from distribution 'sa-broken'" in ok.stderr and "boom at import" in ok.stderr
    strict = subprocess.run([*cmd, "--strict", "plugins"], capture_output=True, text=True, env=env, timeout=300)
    assert strict.returncode == 2
    assert strict.stderr.strip().count("\n") == 0 and "sa_broken_mod" in strict.stderr
