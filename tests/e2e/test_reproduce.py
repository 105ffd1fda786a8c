"""`spatialactor reproduce` on the real simulator: a table split over a shard and a worker, then
written from their runs and evaluations, with per-seed success rates and held-out keyframe errors."""

from __future__ import annotations

import json
import shutil

import pytest
import yaml

from spatialactor_core.cli import main


@pytest.mark.sim
def test_reproduce_in_a_shard_and_a_worker_then_the_table(tmp_path, capsys):
    registry = {"schema": 1, "tables": {}, "scales": {}}  # extends the project's registry.yaml
    registry["tables"]["e2e"] = {"paper": "tab:ablation", "rows": ["rvt2-baseline"], "eval_noise": ["none", "heavy"],
                                 "paper_numbers": {"rvt2-baseline": [81.4, 57.0]}}  # fmt: skip
    registry["scales"]["e2e"] = {
        "preset": "tiny", "demos_per_variation": 1, "seeds": [0, 1], "heldout_per_variation": 1,
        "set": ["data.suite=smoke", "data.demos_per_task=2", "train.steps=2", "train.warmup_steps=1", "train.checkpoint_every=1",
                "eval.suite=smoke", "eval.episodes=1", "eval.max_keyframes=2"],
    }  # fmt: skip
    path = tmp_path / "registry.yaml"
    path.write_text(yaml.safe_dump(registry, sort_keys=False))
    common = ["--registry", str(path), "reproduce", "e2e", "--scale", "e2e", "--data-root", str(tmp_path / "data"),
              "--runs", str(tmp_path / "runs"), "--results", str(tmp_path / "results"), "--workers", "1"]  # fmt: skip

    assert main([*common, "--demos-only"]) == 0  # the demo sets, generated before shards start
    assert sorted(p.name for p in (tmp_path / "data").iterdir()) == ["smoke-pv1", "smoke-pv1-heldout"]
    assert not (tmp_path / "runs").exists() or not list((tmp_path / "runs").glob("rvt2-baseline-*"))
    assert main([*common, "--shard", "1/2"]) == 0  # the seed-1 run only
    assert "shard 1/2 of e2e done" in capsys.readouterr().out
    runs = sorted(p.name for p in (tmp_path / "runs").glob("rvt2-baseline-*"))
    assert len(runs) == 1 and not (tmp_path / "results").exists()
    assert main([*common, "--worker"]) == 0  # takes what no process holds: the seed-0 run, the seed-1 one re-used
    assert "worker of e2e done" in capsys.readouterr().out and not (tmp_path / "results").exists()
    runs = sorted((tmp_path / "runs").glob("rvt2-baseline-*"))
    assert len(runs) == 2
    # episode records (with their timings): re-running an episode would change them
    records = {p: json.loads(p.read_text()) for r in runs for p in sorted(r.glob("eval-*/results.json"))}
    assert len(records) == 4  # eval-none-<eval hash> and eval-heavy-<eval hash> of each run

    capsys.readouterr()
    assert main(common) == 0
    out = capsys.readouterr().out
    assert "| rvt2-baseline |" in out and "81.4 / 57.0" in out and "translation (cm)" in out
    assert {p: json.loads(p.read_text()) for p in records} == records  # evaluations re-used, not re-run
    table = json.loads((tmp_path / "results" / "e2e.json").read_text())
    (row,) = table["rows"]
    assert table["spread"] == "std over training seeds" and len(row["run_dirs"]) == 2
    assert sorted(row["per_seed"]["none"]) == ["0", "1"] and row["episodes"] == {"none": 2, "heavy": 2}
    assert set(row["offline"]) == {"none", "heavy"} and row["offline"]["none"]["trans_cm"][0] > 0
    assert table["offline_reference"]["trans_cm"] > 0
    assert (tmp_path / "results" / "e2e.png").stat().st_size > 0
    for r in runs:
        assert json.loads((r / "offline-heavy.json").read_text())["keyframes"] >= 8

    # an interim table from seed 0 alone: the same run, and it says so
    interim = [a if a != str(tmp_path / "results") else str(tmp_path / "interim") for a in common]
    assert main([*interim, "--seeds", "0"]) == 0
    table = json.loads((tmp_path / "interim" / "e2e.json").read_text())
    assert table["training_seeds"] == [0] and table["rows"][0]["run_dirs"] == [row["run_dirs"][0]]
    assert "**Interim**: training seeds [0] of the scale's [0, 1]" in (tmp_path / "interim" / "e2e.md").read_text()

    # run records: the finished evaluations recorded, then the same table on a machine without the runs
    recorded = [a if a != str(tmp_path / "results") else str(tmp_path / "recorded") for a in common]
    assert main([*recorded, "--records", str(tmp_path / "records")]) == 0
    files = sorted(p.relative_to(tmp_path / "records").as_posix() for p in (tmp_path / "records").rglob("*.json")
                   if p.parent.name != "recipes")  # fmt: skip
    # 2 runs x (2 evaluations + 2 keyframe-error files), named by entry, config hash and demo recipe,
    # and the listings of the training and held-out demos those recipes name
    names = {f.split("/")[0] for f in files}
    listings = sorted((tmp_path / "records" / "recipes").glob("r*.json"))
    assert len(listings) == 2 and {n.rsplit("-r", 1)[1] for n in names} <= {p.stem[1:] for p in listings}
    assert len(files) == 8 and len(names) == 2 and all(n.startswith("rvt2-baseline-") and "-r" in n for n in names)
    record = json.loads(next((tmp_path / "records").rglob("eval-none-*.json")).read_text())
    assert record["provenance"]["steps"] == 2 and "machine" in record["provenance"] and len(record["episodes"]) == 1
    assert record["provenance"]["run_dir"] in {r.name for r in runs}
    assert record["provenance"]["timed_steps"] == 2 and record["provenance"]["train_seconds"] > 0  # its cost
    for r in runs:
        shutil.rmtree(r)
    fresh = [a if a != str(tmp_path / "results") else str(tmp_path / "fresh") for a in common]
    assert main([*fresh, "--records", str(tmp_path / "records")]) == 0
    assert not list((tmp_path / "runs").glob("rvt2-baseline-*"))  # nothing trained or evaluated again
    again = json.loads((tmp_path / "fresh" / "e2e.json").read_text())
    keys = ("success", "per_seed", "episodes", "offline")
    first = json.loads((tmp_path / "results" / "e2e.json").read_text())
    assert [{k: r[k] for k in keys} for r in again["rows"]] == [{k: r[k] for k in keys} for r in first["rows"]]
    # the runs too, relative to the table's directory (the absolute paths a campaign passed were this machine's)
    assert sorted(again["rows"][0]["run_dirs"]) == sorted(f"../records/{n}" for n in names)
    sources = again["records"].pop("sources")
    assert again["records"] == {"dir": "../records", "evaluations": 4, "reused": 4}  # from the table's directory
    assert len(sources) == 1 and " on " in sources[0]  # one commit, one machine
    assert "Run records: [../records](../records) (4 of the 4 evaluations re-used" in (tmp_path / "fresh" / "e2e.md").read_text()
