"""README's main job end to end on the real simulator, at a budget that fits CI."""

from __future__ import annotations

import json
import sqlite3

import pytest

from spatialactor_core.cli import main


@pytest.mark.sim
def test_quickstart_end_to_end(tmp_path, capsys):
    code = main([
        "quickstart", "--out", str(tmp_path), "--per-variation", "1", "--steps", "2",
        "--episodes", "1", "--workers", "1",
    ])  # fmt: skip
    out = capsys.readouterr().out
    assert code == 0, out
    assert "| spatialactor (tiny, trained) |" in out and "| random |" in out
    results = json.loads((tmp_path / "results.json").read_text())
    for summary in results.values():
        assert sum(t["episodes"] for t in summary["tasks"].values()) >= 1
    assert (tmp_path / "results.png").stat().st_size > 0
    db = sqlite3.connect(tmp_path / "runs" / "mlflow.db")
    keys = {k for (k,) in db.execute("select distinct key from metrics")}
    assert "train/total" in keys and any(k.startswith("eval/") for k in keys)
    # a second run re-uses the demos and the finished training run
    assert main(["quickstart", "--out", str(tmp_path), "--per-variation", "1", "--steps", "2",
                 "--episodes", "1", "--workers", "1"]) == 0  # fmt: skip
    # the trained run evaluates from the command line with the views it was trained on
    run_dir = next((tmp_path / "runs").glob("spatialactor-*"))
    capsys.readouterr()
    assert main(["eval", "--policy", str(run_dir), "--suite", "smoke", "--episodes", "1", "--seeds", "0",
                 "--out", str(tmp_path / "cli-eval")]) == 0  # fmt: skip
    assert "mean success" in capsys.readouterr().out
    assert main(["eval", "--policy", str(tmp_path / "nothing-here"), "--suite", "smoke"]) == 2
