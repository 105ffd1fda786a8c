"""CLI wiring of ``demos`` and ``eval`` (no simulator)."""

from __future__ import annotations

import argparse

import pytest

from spatialactor_core.sim.cli import spatialactor_add_commands


def _parser():
    p = argparse.ArgumentParser(prog="spatialactor")
    spatialactor_add_commands(subparsers=p.add_subparsers(dest="cmd"))
    return p


@pytest.mark.parametrize("cmd", ["demos", "eval"])
def test_help(cmd, capsys):
    with pytest.raises(SystemExit) as e:
        _parser().parse_args([cmd, "--help"])
    assert e.value.code == 0
    assert "--suite" in capsys.readouterr().out


def test_bad_suite_is_one_line_error(capsys):
    args = _parser().parse_args(["demos", "--suite", "nope", "--per-variation", "1", "--out", "x"])
    assert args.func(args) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "--suite" in err and "core" in err


def test_missing_checkpoint(capsys, tmp_path):
    args = _parser().parse_args(["eval", "--policy", str(tmp_path / "m.pt"), "--suite", "smoke"])
    assert args.func(args) == 2
    assert "m.pt" in capsys.readouterr().err


@pytest.mark.parametrize(("flags", "exact"), [([], True), (["--no-exact"], False)])
def test_demos_are_exact_unless_asked_otherwise(flags, exact, monkeypatch, tmp_path, capsys):
    seen = {}

    def fake_generate(*args, **kwargs):
        seen.update(kwargs)
        return {"episodes": 0}

    monkeypatch.setattr("spatialactor_core.sim.demos.generate_demos", fake_generate)
    args = _parser().parse_args(["demos", "--suite", "smoke", "--per-variation", "1", "--out", str(tmp_path / "d"), *flags])
    assert args.func(args) == 0
    assert seen["exact"] is exact



def test_demos_reuse_from_a_directory_that_is_no_demo_set_is_a_one_line_error_naming_it(tmp_path, capsys):
    out = tmp_path / "d"
    args = _parser().parse_args(["demos", "--suite", "SA-PickColorCube-v1", "--per-variation", "1", "--out", str(out),
                                 "--reuse-from", str(tmp_path / "small"), "--reuse-from", str(tmp_path)])  # fmt: skip
    assert args.reuse_from == [str(tmp_path / "small"), str(tmp_path)]
    assert args.func(args) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and f"reuse_from: {tmp_path / 'small'} is not a demo set" in err
    assert not out.exists()
