"""Table planning for `spatialactor reproduce`: seeds, shards, aggregation, and preset inheritance."""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from spatialactor_core import Catalog, ConfigError, RegistryError, WeightsError
from spatialactor_core.cli import main
from spatialactor_core.experiments import RowResult, aggregate_rows, parse_shard, plan_jobs

REGISTRY = """
schema: 1
presets:
  small:
    model: {width: 48, heads: 4}
    kinds:
      depth_anything_v2: {variant: tiny}
  small-trained:
    base: small
    kinds:
      depth_anything_v2: {weights: {name: my-expert}}
tables:
  t:
    paper: tab:t
    rows: [base-row, no-sgm]
    eval_noise: [none, heavy]
  tm:
    rows: [base-row, no-sgm]
    eval_noise: [none, heavy]
    train_noise: matched
  ft:
    rows: [tuned]
    set: [data.demos_per_task=30]
    row_set: [data.demos_per_task=5, eval.episodes=2]
  scaling:
    rows: [few-demos, base-row]
    scale_sets:
      seeded: {few-demos: [data.demos_per_task=3]}
scales:
  seeded:
    preset: small-trained
    seeds: [3, 4, 5]
    set: [train.steps=7, train.warmup_steps=0]
  unseeded:
    preset: small
    set: ["eval.seeds=[0, 1]"]
configs:
  base-row:
    paper: {table: t, row: r}
    pipeline:
      semantic: {kind: clip, arch: tiny}
      geometry: {kind: depth_resnet}
      depth_expert: {kind: depth_anything_v2, variant: vitb}
      fusion: {kind: sgm_gate}
      posenc: {kind: rotary3d}
      head: {kind: heatmap_se3}
  no-sgm:
    paper: {table: t, row: r2}
    base: base-row
    ablate: [sgm]
  few-demos:
    paper: {table: scaling, row: r}
    base: base-row
    data: {demos_per_task: 2}
  tuned:
    paper: {table: ft, row: r}
    base: base-row
    train: {init_from: "entry:base-row"}
"""


@pytest.fixture
def table_catalog(catalog: Catalog, tmp_path: Path) -> Catalog:
    path = tmp_path / "registry.yaml"
    path.write_text(textwrap.dedent(REGISTRY))
    return Catalog(catalog.pm, catalog.report, registry_path=path)


def test_seeded_scale_plans_one_run_per_row_and_seed_seed_major(table_catalog):
    jobs, _, _ = plan_jobs(table_catalog, "t", "seeded")
    assert [(j.row, j.seed) for j in jobs] == [
        ("base-row", 3), ("no-sgm", 3), ("base-row", 4), ("no-sgm", 4), ("base-row", 5), ("no-sgm", 5),
    ]  # fmt: skip
    for job in jobs:
        cfg = job.resolved.config
        assert (cfg.train.seed, cfg.eval.seeds, cfg.train.steps) == (job.seed, (job.seed,), 7)
    assert len({j.resolved.hash for j in jobs}) == len(jobs)  # every seed is its own run directory


def test_a_subset_of_the_seeds_plans_only_those_in_the_same_order(table_catalog):
    full, _, _ = plan_jobs(table_catalog, "t", "seeded")
    jobs, _, _ = plan_jobs(table_catalog, "t", "seeded", seeds=[5, 3])
    assert [(j.row, j.seed) for j in jobs] == [("base-row", 3), ("no-sgm", 3), ("base-row", 5), ("no-sgm", 5)]
    assert [j.resolved.hash for j in jobs] == [j.resolved.hash for j in full if j.seed in (3, 5)]  # the same runs
    # seed 3 alone is the head of the full plan, so its shards are the full plan's first jobs
    first, _, _ = plan_jobs(table_catalog, "t", "seeded", seeds=[3])
    assert [j.resolved.hash for j in first[0::2]] == [j.resolved.hash for j in full[0::2][: len(first[0::2])]]
    with pytest.raises(ConfigError, match=r"--seeds 9: scale 'seeded' trains with seeds \[3, 4, 5\]"):
        plan_jobs(table_catalog, "t", "seeded", seeds=[3, 9])
    with pytest.raises(ConfigError, match=r"--seeds 0: scale 'unseeded' trains with seeds \[\]"):
        plan_jobs(table_catalog, "t", "unseeded", seeds=[0])


def test_preset_base_applies_first_and_only_to_the_slots_of_its_kind(table_catalog):
    jobs, _, _ = plan_jobs(table_catalog, "t", "seeded")
    full, ablated = jobs[0].resolved.config.pipeline, jobs[1].resolved.config.pipeline
    assert full.model.width == 48  # from the base preset
    assert full.depth_expert.variant == "tiny" and full.depth_expert.weights.name == "my-expert"
    assert ablated.depth_expert is None  # the sgm toggle removed the slot; the preset adds nothing


def test_preset_naming_itself_is_an_error(catalog, tmp_path):
    path = tmp_path / "registry.yaml"
    path.write_text(textwrap.dedent(REGISTRY).replace("base: small\n", "base: small-trained\n"))
    cat = Catalog(catalog.pm, catalog.report, registry_path=path)
    with pytest.raises(RegistryError, match="preset base cycle: small-trained -> small-trained"):
        cat.resolve("base-row", preset="small-trained")


def test_preset_base_cycle_is_spelled_out(catalog, tmp_path):
    path = tmp_path / "registry.yaml"
    path.write_text(textwrap.dedent(REGISTRY).replace("  small:\n", "  small:\n    base: small-trained\n"))
    cat = Catalog(catalog.pm, catalog.report, registry_path=path)
    with pytest.raises(RegistryError, match="preset base cycle: small-trained -> small -> small-trained"):
        cat.resolve("base-row", preset="small-trained")


def test_unseeded_scale_trains_each_row_once(table_catalog):
    jobs, _, _ = plan_jobs(table_catalog, "t", "unseeded")
    assert [(j.row, j.seed) for j in jobs] == [("base-row", None), ("no-sgm", None)]
    assert jobs[0].resolved.config.eval.seeds == (0, 1)


def test_unknown_table_and_scale_are_named(table_catalog):
    with pytest.raises(ConfigError, match="unknown table 'nope'.*t"):
        plan_jobs(table_catalog, "nope", "seeded")
    with pytest.raises(ConfigError, match="unknown scale 'huge'.*seeded"):
        plan_jobs(table_catalog, "t", "huge")


def test_a_run_lock_is_refused_to_another_process_until_released(tmp_path):
    from spatialactor_core.experiments.locks import run_lock

    probe = ("import sys; from pathlib import Path; from spatialactor_core.experiments.locks import run_lock\n"
             "with run_lock(Path(sys.argv[1]), 'run-a', wait=False) as held: print(held)")  # fmt: skip

    def other_process_gets_it() -> bool:
        out = subprocess.run([sys.executable, "-c", probe, str(tmp_path)], capture_output=True, text=True, check=True)
        return out.stdout.strip() == "True"

    with run_lock(tmp_path, "run-a", wait=True) as held:
        assert held and not other_process_gets_it()
        assert str(__import__("os").getpid()) in (tmp_path / "locks" / "run-a.lock").read_text()  # names its holder
        with run_lock(tmp_path, "run-b", wait=False) as other:
            assert other  # one lock per run
    assert other_process_gets_it()


def test_workers_take_the_jobs_no_other_process_holds(table_catalog, tmp_path, monkeypatch):
    """A worker runs every job of a table except the one another process holds, and writes no
    table; a worker with a shard is refused."""
    from spatialactor_core.experiments import tables
    from spatialactor_core.experiments.locks import run_lock

    ran = []
    monkeypatch.setattr(tables, "ensure_demos", lambda *a, **k: tmp_path / "demos")
    monkeypatch.setattr(tables, "_min_per_task", lambda *a: None)
    monkeypatch.setattr(tables, "run_row", lambda catalog, resolved, **k: ran.append(resolved.hash))
    jobs, _, _ = plan_jobs(table_catalog, "t", "seeded")
    busy = jobs[1].resolved
    args = dict(data_root=tmp_path / "data", runs_dir=tmp_path / "runs", results_dir=tmp_path / "results")
    with run_lock(tmp_path / "runs", f"{busy.name}-{busy.hash}", wait=False) as held:
        assert held
        assert tables.reproduce_table(table_catalog, "t", "seeded", worker=True, **args) is None
    assert ran == [j.resolved.hash for j in jobs if j.resolved.hash != busy.hash] and len(ran) == len(jobs) - 1
    assert not (tmp_path / "results").exists()
    with pytest.raises(ConfigError, match="--worker .* cannot be given a --shard"):
        tables.reproduce_table(table_catalog, "t", "seeded", worker=True, shard=(0, 2), **args)


def test_shard_parsing():
    assert parse_shard(None) == (0, 1)
    assert parse_shard("1/3") == (1, 3)
    for bad in ("3/3", "x/2", "1", "0/0", "-1/2"):
        with pytest.raises(ConfigError, match="--shard"):
            parse_shard(bad)


def test_rows_aggregate_mean_and_std_over_training_seeds(table_catalog):
    jobs, _, _ = plan_jobs(table_catalog, "t", "seeded")
    rates = {("base-row", 3): 0.5, ("base-row", 4): 0.3, ("base-row", 5): 0.1,
             ("no-sgm", 3): 0.0, ("no-sgm", 4): 0.0, ("no-sgm", 5): 0.2}  # fmt: skip
    results = [
        (j, RowResult(j.row, j.resolved.hash, j.resolved.toggles, {n: (rates[j.row, j.seed], 0.0) for n in ("none", "heavy")},
                      f"runs/{j.row}-{j.seed}", episodes={"none": 6, "heavy": 6}))
        for j in jobs
    ]  # fmt: skip
    rows = aggregate_rows(["base-row", "no-sgm"], results, ("none", "heavy"))
    assert [r.name for r in rows] == ["base-row", "no-sgm"]
    mean, std = rows[0].success["none"]
    assert mean == pytest.approx(0.3) and std == pytest.approx((0.08 / 3) ** 0.5)
    assert rows[0].per_seed["heavy"] == {3: 0.5, 4: 0.3, 5: 0.1}
    assert rows[1].run_dirs == ("runs/no-sgm-3", "runs/no-sgm-4", "runs/no-sgm-5")
    assert rows[1].episodes == {"none": 18, "heavy": 18} and rows[1].toggles == ("sgm",)


_OPEN_STORE = """
import sys
from spatialactor_core.tracking import Tracker
print(Tracker(experiment="spatialactor", run_name=sys.argv[2], tracking_uri=sys.argv[1], tags={}).run_id)
"""


def test_processes_sharing_a_new_sqlite_store_do_not_race(tmp_path):
    """Table shards start at the same time on one runs directory; the store is created once."""
    uri = f"sqlite:///{tmp_path / 'mlflow.db'}"
    procs = [
        subprocess.Popen([sys.executable, "-c", _OPEN_STORE, uri, name], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        for name in ("a", "b")
    ]
    outs = [p.communicate(timeout=300) for p in procs]
    assert [p.returncode for p in procs] == [0, 0], [err[-2000:] for _, err in outs]
    assert len({out.strip() for out, _ in outs}) == 2


def test_table_sets_apply_to_rows_and_row_sets_not_to_their_init_runs(table_catalog):
    jobs, _, _ = plan_jobs(table_catalog, "ft", "seeded")
    assert [(j.row, j.seed) for j in jobs] == [("tuned", 3), ("tuned", 4), ("tuned", 5)]
    cfg = jobs[0].resolved.config
    assert (cfg.data.demos_per_task, cfg.eval.episodes, cfg.train.steps) == (5, 2, 7)
    assert cfg.train.init_from == "entry:base-row"
    init = table_catalog.resolve("base-row", preset=jobs[0].resolved.preset, sets=jobs[0].resolved.init_sets)
    assert (init.config.data.demos_per_task, init.config.train.seed, init.config.eval.episodes) == (30, 3, 25)


def test_a_scale_that_sets_what_tells_rows_apart_needs_scale_sets_or_is_refused(table_catalog, catalog, tmp_path):
    jobs, _, _ = plan_jobs(table_catalog, "scaling", "unseeded")  # sets no demos per task: the rows' own
    assert [j.resolved.config.data.demos_per_task for j in jobs] == [2, 100]
    jobs, _, _ = plan_jobs(table_catalog, "scaling", "seeded", seeds=[3])
    assert [j.resolved.config.data.demos_per_task for j in jobs] == [3, 100]
    path = tmp_path / "flat.yaml"
    path.write_text(textwrap.dedent(REGISTRY).replace("set: [train.steps=7,", "set: [data.demos_per_task=9, train.steps=7,")
                    .replace("      seeded: {few-demos: [data.demos_per_task=3]}\n", "      unseeded: {few-demos: []}\n"))
    flat = Catalog(catalog.pm, catalog.report, registry_path=path)
    with pytest.raises(ConfigError, match="rows 'few-demos' and 'base-row' are the same run .* scale_sets.seeded"):
        plan_jobs(flat, "scaling", "seeded")
    path.write_text(textwrap.dedent(REGISTRY).replace("seeded: {few-demos:", "seeded: {tuned:"))
    with pytest.raises(ConfigError, match=r"flat.yaml:\d+: table .scaling.: scale_sets.seeded: .tuned. is not a row"):
        plan_jobs(Catalog(catalog.pm, catalog.report, registry_path=path), "scaling", "seeded")


def _row(name: str, success: tuple[float, float], trans: tuple[float, float] | None = None) -> RowResult:
    offline = {"heavy": {"trans_cm": trans}} if trans else {}
    return RowResult(name, "h", (), {"heavy": success}, "runs/x", offline=offline)


@pytest.mark.parametrize(
    ("a", "b", "verdict"),
    [((0.6, 0.05), (0.4, 0.05), "reproduces"), ((0.3, 0.1), (0.4, 0.1), "inconclusive"),
     ((0.1, 0.02), (0.4, 0.02), "contradicted"), ((0.0, 0.0), (0.0, 0.0), "untested (both 0 %)")],
)  # fmt: skip
def test_claims_are_judged_against_the_seed_spread(a, b, verdict):
    from spatialactor_core.experiments import judge_claim

    claim = {"text": "a beats b", "better": "a", "than": "b", "noise": "heavy"}
    judged = judge_claim(claim, [_row("a", a, (10.0, 1.0)), _row("b", b, (20.0, 1.0))])
    assert judged["verdict"] == verdict
    assert judged["offline_verdict"] == "reproduces" and judged["trans_cm"] == [10.0, 20.0]
    one = judge_claim(claim, [_row("a", a, (10.0, 0.0)), _row("b", b, (20.0, 0.0))], training_seeds=1)
    assert one["verdict"] == one["offline_verdict"] == "untested (1 training seed; 3 needed)"  # no spread to judge by
    assert one["success"] == [a[0], b[0]]  # the numbers stay
    two = judge_claim(claim, [_row("a", a, (10.0, 0.5)), _row("b", b, (20.0, 0.5))], training_seeds=2)
    assert two["verdict"] == two["offline_verdict"] == "untested (2 training seeds; 3 needed)"  # half a difference
    three = judge_claim(claim, [_row("a", a, (10.0, 1.0)), _row("b", b, (20.0, 1.0))], training_seeds=3)
    assert three["verdict"] == verdict and three["offline_verdict"] == "reproduces"


def test_a_row_spread_is_never_below_one_evaluation_sampling_error():
    from spatialactor_core.experiments import judge_claim
    from spatialactor_core.experiments.claims import episode_spread

    claim = {"text": "a beats b", "better": "a", "than": "b", "noise": "heavy"}
    # three seeds of 30 episodes each: a scores 50 % at every seed, b 47.8 % on average (43 of 90)
    a = RowResult("a", "h", (), {"heavy": (0.5, 0.0)}, "runs/a", per_seed={"heavy": {0: 0.5, 1: 0.5, 2: 0.5}},
                  episodes={"heavy": 90})  # fmt: skip
    b = RowResult("b", "h", (), {"heavy": (0.478, 0.016)}, "runs/b", per_seed={"heavy": {0: 0.467, 1: 0.467, 2: 0.5}},
                  episodes={"heavy": 90})  # fmt: skip
    assert episode_spread(a, "heavy") == pytest.approx((0.25 / 30) ** 0.5)  # 30 episodes per seed, not 90
    assert judge_claim(claim, [a, b], training_seeds=3)["verdict"] == "inconclusive"  # 2 episodes in 90
    # without the episode counts only the seeds' spread is known: the same gap reads as a verdict
    bare = [RowResult(r.name, "h", (), r.success, r.run_dir, per_seed=r.per_seed) for r in (a, b)]
    assert judge_claim(claim, bare, training_seeds=3)["verdict"] == "reproduces"
    # a gap beyond both evaluations' sampling error still reproduces
    a.success["heavy"] = (0.8, 0.0)
    assert judge_claim(claim, [a, b], training_seeds=3)["verdict"] == "reproduces"


def test_claims_naming_other_rows_or_unevaluated_noise_fail_at_load(catalog, tmp_path):
    for claim, message in [("{text: x, better: nope, than: no-sgm}", "better='nope' is not a row"),
                           ("{text: x, better: base-row, than: no-sgm, noise: light}", "noise='light' is not evaluated"),
                           ("{text: x, better: base-row}", r"claims\[0\]\.than is required")]:  # fmt: skip
        path = tmp_path / "registry.yaml"
        path.write_text(textwrap.dedent(REGISTRY).replace("    eval_noise: [none, heavy]\n", f"    eval_noise: [none, heavy]\n    claims: [{claim}]\n"))
        with pytest.raises(ConfigError, match=message):
            Catalog(catalog.pm, catalog.report, registry_path=path).registry_file


def test_keyframe_errors_say_nothing_when_neither_row_beats_the_reference():
    from spatialactor_core.experiments import judge_claim

    claim = {"text": "a beats b", "better": "a", "than": "b", "noise": "heavy"}
    rows = [_row("a", (0.0, 0.0), (20.0, 0.1)), _row("b", (0.0, 0.0), (25.0, 0.1))]
    assert judge_claim(claim, rows, reference_cm=30.0)["offline_verdict"] == "reproduces"
    assert judge_claim(claim, rows, reference_cm=12.0)["offline_verdict"].startswith("untested")


def test_success_claims_wait_until_a_row_beats_the_task_mean_reference():
    from spatialactor_core.experiments import judge_claim

    claim = {"text": "a beats b", "better": "a", "than": "b", "noise": "heavy"}
    rows = [_row("a", (0.6, 0.05), (20.0, 0.1)), _row("b", (0.4, 0.05), (25.0, 0.1))]
    assert judge_claim(claim, rows, reference_cm=30.0)["verdict"] == "reproduces"
    assert judge_claim(claim, rows, reference_cm=12.0)["verdict"].startswith("untested (held-out error")


def test_matched_training_noise_plans_one_run_per_level_trained_and_evaluated_under_it(table_catalog):
    jobs, _, _ = plan_jobs(table_catalog, "tm", "seeded")
    assert [(j.row, j.seed, j.noise) for j in jobs[:4]] == [
        ("base-row", 3, "none"), ("base-row", 3, "heavy"), ("no-sgm", 3, "none"), ("no-sgm", 3, "heavy"),
    ]  # fmt: skip
    assert len(jobs) == 12 and len({j.resolved.hash for j in jobs}) == 12
    for job in jobs:
        assert job.resolved.config.train.noise == job.resolved.config.eval.noise == job.noise
    clean = plan_jobs(table_catalog, "t", "seeded")[0]
    assert jobs[0].resolved.hash == clean[0].resolved.hash  # the clean column is the clean-trained run
    rates = {("base-row", "none"): 0.6, ("base-row", "heavy"): 0.4, ("no-sgm", "none"): 0.5, ("no-sgm", "heavy"): 0.1}
    results = [
        (j, RowResult(j.row, j.resolved.hash, j.resolved.toggles, {j.noise: (rates[j.row, j.noise] + 0.01 * j.seed, 0.0)},
                      f"runs/{j.row}-{j.seed}-{j.noise}", episodes={j.noise: 6}))
        for j in jobs
    ]  # fmt: skip
    rows = aggregate_rows(["base-row", "no-sgm"], results, ("none", "heavy"))
    assert rows[0].success["heavy"][0] == pytest.approx(0.44) and rows[1].success["none"][0] == pytest.approx(0.54)
    assert rows[0].per_seed["heavy"] == pytest.approx({3: 0.43, 4: 0.44, 5: 0.45})
    assert rows[0].episodes == {"none": 18, "heavy": 18} and len(rows[0].run_dirs) == 6


def test_unknown_training_noise_mode_fails_at_load(catalog, tmp_path):
    path = tmp_path / "registry.yaml"
    path.write_text(textwrap.dedent(REGISTRY).replace("train_noise: matched", "train_noise: always"))
    with pytest.raises(ConfigError, match="train_noise must be 'none'.*or 'matched'"):
        Catalog(catalog.pm, catalog.report, registry_path=path).registry_file


def test_run_records_are_reused_only_for_the_same_weights_and_name_a_corrupt_file(tmp_path):
    from spatialactor_core.experiments.records import RunRecords

    results = tmp_path / "results.json"
    results.write_text(json.dumps({"config": {"episodes": 1}, "episodes": {"t|0|0": {"success": True}},
                                   "summary": {"mean": 1.0, "std": 0.0}}))  # fmt: skip
    book = RunRecords(tmp_path / "records")
    path = book.save_eval("run-a", "none", "0123456789ab", results, {"steps": 3, "weights": {"expert": "aa"}})
    assert path == tmp_path / "records" / "run-a" / "eval-none-01234567.json"
    record = book.load_eval("run-a", "none", "0123456789ab", {"expert": "aa"})
    assert record["summary"]["mean"] == 1.0 and record["provenance"]["steps"] == 3 and "date" in record["provenance"]
    assert book.load_eval("run-a", "none", "0123456789ab", {"expert": "bb"}) is None  # other pretrained weights
    assert book.load_eval("run-a", "heavy", "0123456789ab", {"expert": "aa"}) is None  # another noise level
    assert book.load_eval("run-a", "none", "fedcba987654", {"expert": "aa"}) is None  # another eval protocol
    book.save_offline("run-a", "none", "d" * 16, {"key": {"data": "/local/path"}, "trans_cm": 2.5}, {"weights": {}})
    offline = book.load_offline("run-a", "none", "d" * 16, {})
    assert (tmp_path / "records" / "run-a" / "offline-none-rdddddddd.json").is_file()
    assert offline["trans_cm"] == 2.5 and "key" not in offline  # the machine-local cache key is not recorded
    path.write_text("{ not json")
    with pytest.raises(ConfigError, match="eval-none-01234567.json: not a readable run record"):
        book.load_eval("run-a", "none", "0123456789ab", {"expert": "aa"})


def test_an_offline_record_gains_a_new_metric_only_from_the_same_measurement(tmp_path):
    """A metric added after a record was made is written into it from a recomputation whose other
    metrics agree with the record's; a recomputation that disagrees writes nothing."""
    from spatialactor_core.experiments.records import RunRecords

    book = RunRecords(tmp_path / "records")
    old = {"trans_cm": 2.5, "within_5cm": 0.75, "keyframes": 4, "tasks": {"t": {"trans_cm": 2.5, "keyframes": 4}}}
    path = book.save_offline("run-a", "none", "d" * 16, old, {"weights": {}})
    again = {**old, "first_within_5cm": 0.5, "tasks": {"t": {"trans_cm": 2.5, "keyframes": 4, "first_within_5cm": 0.5}}}
    other = {**again, "tasks": {"t": {**again["tasks"]["t"], "trans_cm": 2.6}}}
    with pytest.raises(ConfigError, match="t trans_cm recomputed as 2.6, recorded 2.5"):
        book.amend_offline(path, other)
    assert "first_within_5cm" not in json.loads(path.read_text())
    assert book.amend_offline(path, again) == ["first_within_5cm"]
    record = json.loads(path.read_text())
    assert record["first_within_5cm"] == 0.5 and record["tasks"]["t"]["first_within_5cm"] == 0.5
    assert record["provenance"]["amended"][0]["metrics"] == ["first_within_5cm"]
    assert book.amend_offline(path, again) == []  # nothing left to add


def test_run_records_list_their_demos_and_say_how_another_machines_demos_differ(tmp_path):
    from spatialactor_core.experiments.records import RunRecords

    book = RunRecords(tmp_path / "records")
    gen = {"format": 1, "seed0": 0, "camera_rig": None, "exact": True}
    theirs = {"manifest": gen, "episodes": [["SA-A-v1", "v00_i0000_s0", 3], ["SA-A-v1", "v01_i0000_s7", 5]]}
    book.save_recipe(theirs, "aaaaaaaa11112222")
    results = tmp_path / "results.json"
    results.write_text(json.dumps({"config": {}, "episodes": {}, "summary": {"mean": 0.5, "std": 0.0}}))
    book.save_eval("row-0123456789ab-raaaaaaaa", "none", "e" * 12, results, {"weights": {}})
    assert json.loads((tmp_path / "records" / "recipes" / "raaaaaaaa.json").read_text())["recipe"] == "aaaaaaaa11112222"

    assert book.recipe_mismatch("row-0123456789ab", theirs, "aaaaaaaa11112222") is None  # recorded for these demos
    assert book.recipe_mismatch("other-0123456789ab", theirs, "aaaaaaaa11112222") is None  # nothing recorded
    ours = {"manifest": gen, "episodes": [["SA-A-v1", "v00_i0000_s0", 4], ["SA-A-v1", "v01_i0000_s9", 5]]}
    note = book.recipe_mismatch("row-0123456789ab", ours, "bbbbbbbb33334444")
    assert "recipe rbbbbbbbb" in note and "raaaaaaaa: 1 demos only there (first: SA-A-v1/v01_i0000_s7)" in note
    assert "1 only here (first: SA-A-v1/v01_i0000_s9)" in note
    assert "1 with other keyframe counts (first: SA-A-v1/v00_i0000_s0, 3 there, 4 here)" in note
    (tmp_path / "records" / "recipes" / "raaaaaaaa.json").unlink()
    assert "raaaaaaaa (its demos were not listed)" in book.recipe_mismatch("row-0123456789ab", ours, "bbbbbbbb33334444")


def test_run_records_give_the_seeds_of_the_demos_most_records_were_made_on(tmp_path):
    from spatialactor_core.experiments.records import RunRecords

    book = RunRecords(tmp_path / "records")
    gen = {"format": 1, "seed0": 0, "camera_rig": None, "exact": True}
    assert book.demo_seeds(gen) == {}  # nothing listed yet
    results = tmp_path / "results.json"
    results.write_text(json.dumps({"config": {}, "episodes": {}, "summary": {"mean": 0.5, "std": 0.0}}))
    book.save_recipe({"manifest": gen, "episodes": [["SA-A-v1", "v00_i0000_s0", 3]]}, "aaaaaaaa11112222")
    book.save_recipe({"manifest": gen, "episodes": [["SA-A-v1", "v00_i0000_s1", 3], ["SA-A-v1", "v02_i0003_s203001", 4]]},
                     "bbbbbbbb33334444")  # fmt: skip
    book.save_recipe({"manifest": {**gen, "seed0": 5}, "episodes": [["SA-A-v1", "v00_i0000_s9", 3]]}, "cccccccc55556666")
    for run in ("row-0123456789ab-rbbbbbbbb", "other-0123456789ab-rbbbbbbbb", "row-0123456789ab-raaaaaaaa"):
        book.save_eval(run, "none", "e" * 12, results, {"weights": {}})
    assert book.demo_seeds(gen) == {("SA-A-v1", 0, 0): 1, ("SA-A-v1", 2, 3): 203001}  # two records against one
    assert book.demo_seeds({**gen, "seed0": 5}) == {("SA-A-v1", 0, 0): 9}  # held out: no run is named by it
    assert book.demo_seeds({**gen, "exact": False}) == {}
    (tmp_path / "records" / "recipes" / "rbbbbbbbb.json").write_text('{"manifest": {}, "episodes": [')
    with pytest.raises(ConfigError, match="rbbbbbbbb.json: not a readable recipe listing"):
        book.demo_seeds(gen)
    book.save_recipe({"manifest": gen, "episodes": [["SA-A-v1", "v00-i0000-s1", 3]]}, "dddddddd77778888")
    (tmp_path / "records" / "recipes" / "rbbbbbbbb.json").unlink()
    book.save_eval("x-0123456789ab-rdddddddd", "none", "e" * 12, results, {"weights": {}})
    book.save_eval("y-0123456789ab-rdddddddd", "none", "e" * 12, results, {"weights": {}})
    with pytest.raises(ConfigError, match="'v00-i0000-s1' is not a demo name"):
        book.demo_seeds(gen)


def test_weights_digests_cover_the_weight_files_only(tmp_path):
    from spatialactor_core.experiments.records import weights_digests

    class Resolver:
        def resolve_weights(self, ref):
            return tmp_path / ref.name

    expert = tmp_path / "my-expert"
    (expert / "train").mkdir(parents=True)
    (expert / "model.safetensors").write_bytes(b"weights")
    (expert / "expert_card.json").write_text('{"seconds": 1}')
    pipeline = {"kinds": [{"weights": {"name": "my-expert", "path": None}}], "other": {"weights": None}}
    before = weights_digests(Resolver(), pipeline)
    (expert / "expert_card.json").write_text('{"seconds": 2}')  # timings and training state differ by machine
    (expert / "train" / "state.safetensors").write_bytes(b"optimizer")
    assert weights_digests(Resolver(), pipeline) == before and set(before) == {"my-expert"}
    (expert / "model.safetensors").write_bytes(b"other weights")
    assert weights_digests(Resolver(), pipeline) != before


@pytest.mark.parametrize("scale", ["cpu", "paper"])
def test_every_table_of_the_registry_plans_distinct_runs_at_the_cpu_and_paper_scales(catalog, scale):
    """No table of registry.yaml shows one run as two rows at the scales its numbers come from (the
    cpu scale's 64 demos per task once made the five data-scaling rows one run)."""
    seeds = [0] if scale == "cpu" else None  # the paper scale trains each row once
    for table in catalog.registry_file.tables:
        jobs, _, _ = plan_jobs(catalog, table, scale, seeds)  # refuses two rows that are one run
        assert len({(j.resolved.hash, j.noise) for j in jobs}) == len(jobs), table
    jobs, _, _ = plan_jobs(catalog, "data_scaling", scale, seeds)
    demos = [j.resolved.config.data.demos_per_task for j in jobs]
    assert demos == sorted(demos) and demos[-1] == 5 * demos[2]  # the paper's 25 / 50 / 100 / 200 / 500


def test_a_benchmark_report_is_written_whole_and_quotes_its_command(tmp_path, monkeypatch):
    from spatialactor_core.experiments import report

    out = tmp_path / "new" / "probe"
    report.write_report(out, {"b": 1, "a": [0.5]}, "# probe")
    assert json.loads(out.with_suffix(".json").read_text()) == {"a": [0.5], "b": 1}
    assert out.with_suffix(".md").read_text() == "# probe\n"
    assert sorted(p.name for p in out.parent.iterdir()) == ["probe.json", "probe.md"]  # no temporary left

    real_write = Path.write_text

    def killed(self, text, *a, **k):  # the process dies halfway through writing the new report
        real_write(self, text[: len(text) // 2])
        raise KeyboardInterrupt

    monkeypatch.setattr(Path, "write_text", killed)
    with pytest.raises(KeyboardInterrupt):
        report.write_report(out, {"c": 2}, "# other")
    monkeypatch.undo()
    assert json.loads(out.with_suffix(".json").read_text()) == {"a": [0.5], "b": 1}
    assert sorted(p.name for p in out.parent.iterdir()) == ["probe.json", "probe.md"]
    assert report.command_line("benchmarks/x.py", ["--out", "a b"]) == "python benchmarks/x.py --out 'a b'"


def test_a_value_of_one_training_seed_is_shown_without_a_spread():
    """One seed's std is 0 by construction: the table shows the value alone, and the spread once
    there are seeds to spread over (or evaluation seeds of an unseeded scale)."""
    from spatialactor_core.experiments.report import format_offline, format_rows

    offline = {"heavy": {"trans_cm": (2.6, 0.0), "within_5cm": (0.894, 0.0), "rot_deg": (19.2, 0.0),
                         "gripper_acc": (0.992, 0.0)}}  # fmt: skip
    one = RowResult("sa", "h", (), {"heavy": (0.4, 0.0)}, "r", per_seed={"heavy": {0: 0.4}}, offline=offline)
    two = RowResult("sa", "h", (), {"heavy": (0.45, 0.05)}, "r", per_seed={"heavy": {0: 0.4, 1: 0.5}})
    unseeded = RowResult("sa", "h", (), {"heavy": (0.4, 0.1)}, "r", per_seed={"heavy": {None: 0.4}})
    assert "| 40.0 |" in format_rows([one], ("heavy",)) and "±" not in format_rows([one], ("heavy",))
    assert "| 2.6 | 89.4 | - | 19.2 | 99.2 |" in format_offline([one], ("heavy",))  # a record older than a metric
    offline["heavy"]["first_within_5cm"] = (0.625, 0.0)
    assert "| 2.6 | 89.4 | 62.5 | 19.2 | 99.2 |" in format_offline([one], ("heavy",))
    assert "45.0 ± 5.0" in format_rows([two], ("heavy",)) and "40.0 ± 10.0" in format_rows([unseeded], ("heavy",))


def _checkpoint(run_dir: Path, step: int) -> None:
    """A complete training checkpoint of ``run_dir`` at ``step``, as the trainer writes it."""
    from spatialactor_core.checkpoints.training import CONFIG_FILE, LATEST_FILE, OPTIMIZER_FILE, STATE_FILE, WEIGHTS_FILE

    name = f"step-{step:07d}"
    (run_dir / "checkpoints" / name).mkdir(parents=True)
    for file in (WEIGHTS_FILE, CONFIG_FILE, OPTIMIZER_FILE, STATE_FILE):
        (run_dir / "checkpoints" / name / file).write_text("{}")
    (run_dir / "checkpoints" / LATEST_FILE).write_text(name)


def test_status_of_a_fine_tuned_row_says_how_far_its_pre_training_is(table_catalog, tmp_path):
    from spatialactor_core.experiments import format_status, table_status

    (job,) = plan_jobs(table_catalog, "ft", "unseeded")[0]
    # the pre-training run as training resolves it: the scale's and table's sets, not the row's
    upstream = table_catalog.resolve("base-row", preset="small", sets=job.resolved.init_sets)
    (state,) = table_status(table_catalog, "ft", "unseeded", runs_dir=tmp_path / "runs")
    assert state.init_run == f"{upstream.name}-{upstream.hash}" and state.state == "to train, after its pre-training"

    _checkpoint(tmp_path / "runs" / f"{upstream.name}-{upstream.hash}-d0123abcd", 4)
    (state,) = table_status(table_catalog, "ft", "unseeded", runs_dir=tmp_path / "runs")
    steps = upstream.config.train.steps
    assert state.state == f"to train; pre-training at step 4 of {steps}"
    assert "1 of their pre-training runs part-trained here (at steps 4)" in format_status("ft", "unseeded", [state])

    _checkpoint(tmp_path / "runs" / f"{upstream.name}-{upstream.hash}-d0123abcd", steps)
    (state,) = table_status(table_catalog, "ft", "unseeded", runs_dir=tmp_path / "runs")
    assert state.state == "to train (pre-trained)" and "pre-training runs" not in format_status("ft", "unseeded", [state])
    _checkpoint(tmp_path / "runs" / f"{job.resolved.name}-{job.resolved.hash}-d0123abcd", 2)  # the row itself
    (state,) = table_status(table_catalog, "ft", "unseeded", runs_dir=tmp_path / "runs")
    assert state.state == f"at step 2 of {job.resolved.config.train.steps}"
    (bare,) = table_status(table_catalog, "t", "unseeded")[:1]  # a row trained from scratch
    assert bare.init_run is None and bare.state == "to train"


def test_status_says_what_is_recorded_in_training_and_left_without_touching_a_lock(table_catalog, tmp_path, monkeypatch, capsys):
    """`reproduce --status` reads the records (on any training demos) and the runs directory's
    checkpoints: one evaluation recorded, one run part-trained, the rest to train; nothing is
    written and no lock is taken. Without the pretrained weights the records were made with, no
    record can match: every evaluation says so instead of showing "to train"."""
    from spatialactor_core.experiments import format_status, table_status
    from spatialactor_core.experiments.records import RunRecords, weights_digests
    from spatialactor_core.experiments.locks import run_lock

    (tmp_path / "weights" / "my-expert").mkdir(parents=True)  # the seeded scale's pretrained expert
    (tmp_path / "weights" / "my-expert" / "model.safetensors").write_bytes(b"expert")
    monkeypatch.setenv("SPATIALACTOR_WEIGHTS", str(tmp_path / "weights"))
    jobs, _, _ = plan_jobs(table_catalog, "tm", "seeded", seeds=[3])
    done, training = jobs[0].resolved, jobs[1].resolved
    results = tmp_path / "results.json"
    results.write_text(json.dumps({"config": {}, "episodes": {}, "summary": {"mean": 0.5, "std": 0.0, "episodes": 30}}))
    book = RunRecords(tmp_path / "records")
    weights = weights_digests(table_catalog, done.config.pipeline.model_dump(mode="json"))
    run = f"{done.name}-{done.hash}"
    book.save_eval(f"{run}-r0123abcd", jobs[0].noise, done.eval_hash, results, {"weights": weights, "train_seconds": 600.0})
    book.save_offline(f"{run}-r0123abcd", jobs[0].noise, "e" * 16, {"trans_cm": 2.25}, {"weights": weights})
    _checkpoint(tmp_path / "runs" / f"{training.name}-{training.hash}-d89abcdef", 5)
    before = sorted(p for p in tmp_path.rglob("*"))

    states = table_status(table_catalog, "tm", "seeded", seeds=[3], records=tmp_path / "records", runs_dir=tmp_path / "runs")
    assert [(s.row, s.noise) for s in states] == [(j.row, j.noise) for j in jobs]
    assert [s.state for s in states] == ["recorded", "at step 5 of 7", "to train", "to train"]
    assert states[0].success == 0.5 and states[0].trans_cm == 2.25
    text = format_status("tm", "seeded", states)
    assert "| base-row | 3 | none |" in text and "50.0 % (15 / 30) | 2.2 cm |" in text
    assert "1 of 4 evaluations recorded; 4 runs, of which 2 to train from the start and 1 part-trained here (newest checkpoints at steps 5)" in text
    assert "Training time recorded for 1 of its runs: 0.2 hours in all, a median of 10 minutes" in text
    # the command: several tables in one process, each under its heading, in the order given
    cli = ["--registry", str(tmp_path / "registry.yaml"), "reproduce", "tm", "t", "--scale", "seeded"]
    where = ["--records", str(tmp_path / "records"), "--runs", str(tmp_path / "runs"), "--seeds", "3"]
    capsys.readouterr()
    assert main([*cli, "--status", *where]) == 0
    out = capsys.readouterr().out
    assert out.startswith(text + "\n# t at scale seeded: status\n") and out.count(" evaluations recorded;") == 2
    assert sorted(p for p in tmp_path.rglob("*")) == before  # nothing written, no lock file made
    assert main([*cli, *where]) == 2  # a table is run one at a time
    assert "tables tm, t: one at a time (several only with --status)" in capsys.readouterr().err
    assert sorted(p for p in tmp_path.rglob("*")) == before
    with run_lock(tmp_path / "runs", f"{training.name}-{training.hash}", wait=False) as held:
        assert held

    monkeypatch.delenv("SPATIALACTOR_WEIGHTS")
    states = table_status(table_catalog, "tm", "seeded", seeds=[3], records=tmp_path / "records", runs_dir=tmp_path / "runs")
    assert [s.state for s in states] == [("to train" if j.row == "no-sgm" else "pretrained weights not found") for j in jobs]
    text = format_status("tm", "seeded", states)
    assert "Not matched against the records: weights 'my-expert' not found locally" in text
    assert "of which 2 to train from the start and 0 part-trained here; 2 not known" in text
    with pytest.raises(WeightsError, match="'my-expert' must be found here"):
        weights_digests(table_catalog, done.config.pipeline.model_dump(mode="json"))
