"""The order of `benchmarks/cpu_tables.sh`, run with a stand-in `spatialactor` that logs its calls.

The campaign is days of CPU over many machines; what its script runs when, which calls may overlap
and which must not (two writers of one demo set) is checked here in seconds: the stand-in records
each call's start and end and sleeps where the real command would train.
"""

from __future__ import annotations

import os
import shutil
import stat
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]

STAND_IN = r"""#!/usr/bin/env bash
# logs "<start|end> <pid> <args>"; with STUB_VIEW_RUN=1 the first worker to take the view table's run
# "trains" (sleeps), as does the first to take each "TABLE:SEED" of STUB_TRAIN; one process generating a
# demo set sleeps too, data_scaling's STUB_DS_DEMOS seconds. "--status" answers, under each table's
# heading, "N of 2 evaluations recorded": 2 for the tables in STUB_RECORDED and those whose every seed
# asked two worker calls have ended (the two workers: the last to end held its last run), else 0 (none
# for a table in STUB_UNTOLD)
log="$STUB_LOG"
echo "start $$ $*" >> "$log"
args=" $* "
seeds=$(sed -E 's/.* --seeds (([0-9]+ )+).*/\1/' <<<"$args")
[[ $args == *" --seeds "* ]] || seeds=""
if [[ $args == *" --status "* ]]; then
  for table in "${@:2}"; do
    [[ $table == --* ]] && break
    [[ " ${STUB_UNTOLD:-} " == *" $table "* ]] && continue
    echo "# $table at scale cpu: status"; echo; echo "| row | seed |"; echo
    recorded=1
    for seed in $seeds; do
      [[ $(cat "$STUB_DIR/ended-$table-$seed" 2>/dev/null | wc -l) -ge 2 ]] || recorded=0
    done
    if [[ " ${STUB_RECORDED:-} " == *" $table "* || $recorded == 1 ]]; then echo "2 of 2 evaluations recorded; 1 runs"
    else echo "0 of 2 evaluations recorded; 1 runs"; fi
    echo
  done
fi
if [[ ${STUB_VIEW_RUN:-1} == 1 && $args == *" --worker "* && $args == *"reproduce view "* ]] \
    && mkdir "$STUB_DIR/view-run" 2>/dev/null; then
  echo "trains $$ view" >> "$log"
  sleep 3
fi
for run in ${STUB_TRAIN:-}; do
  if [[ $args == *" --worker "* && $args == *"reproduce ${run%:*} "* && " $seeds " == *" ${run#*:} "* ]] \
      && mkdir "$STUB_DIR/run-${run/:/-}" 2>/dev/null; then
    echo "trains $$ $run" >> "$log"
    sleep 3
  fi
done
if [[ $args == *" --demos-only "* && $args == *" --workers 1 "* ]]; then
  if [[ $args == *"reproduce data_scaling "* ]]; then sleep "${STUB_DS_DEMOS:-0.3}"; else sleep 0.3; fi
fi
echo "end $$ $*" >> "$log"
if [[ $args == *" --worker "* && " ${STUB_HELD_ELSEWHERE:-} " != *" $2:${seeds// /} "* ]]; then
  echo "$$" >> "$STUB_DIR/ended-$2-${seeds// /}"
fi
"""


def _campaign(tmp_path: Path, *script_args: str, **env: str) -> list[tuple[str, str, str]]:
    """Run a copy of the script in ``tmp_path`` against the stand-in; its calls as ``(event, pid, args)``
    in order."""
    (tmp_path / "benchmarks").mkdir(parents=True)
    shutil.copy(ROOT / "benchmarks" / "cpu_tables.sh", tmp_path / "benchmarks" / "cpu_tables.sh")
    stub = tmp_path / ".venv" / "bin" / "spatialactor"
    stub.parent.mkdir(parents=True)
    stub.write_text(STAND_IN)
    stub.chmod(stub.stat().st_mode | stat.S_IEXEC)
    for expert in ("spatialactor-expert-tiny", "spatialactor-zoedepth-tiny"):  # committed: not pre-trained again
        (tmp_path / "weights" / expert).mkdir(parents=True)
        (tmp_path / "weights" / expert / "model.safetensors").write_bytes(b"w")
    log = tmp_path / "calls.log"
    full = {**os.environ, "STUB_LOG": str(log), "STUB_DIR": str(tmp_path), "WEIGHTS": str(tmp_path / "weights"),
            "RUNS": str(tmp_path / "runs"), "RESULTS": str(tmp_path / "results"), **env}  # fmt: skip
    subprocess.run(["bash", str(tmp_path / "benchmarks" / "cpu_tables.sh"), *script_args], cwd=tmp_path, env=full, check=True,
                   timeout=120, capture_output=True)  # fmt: skip
    calls = [tuple(line.split(" ", 2)) for line in log.read_text().splitlines()]
    if "--status" in script_args:
        return calls  # type: ignore[return-value]
    # the campaign's own queries (`pending`) read the records only: left out of the order checked
    asked = {pid for event, pid, args in calls if event == "start" and " --status " in f" {args} "}
    return [c for c in calls if c[1] not in asked]  # type: ignore[misc]


def _span(calls: list[tuple[str, str, str]], match: str) -> list[tuple[int, int]]:
    """(start index, end index) of every call whose arguments contain ``match``."""
    starts = {pid: i for i, (event, pid, args) in enumerate(calls) if event == "start" and match in args}
    return sorted((i, next(j for j, c in enumerate(calls) if c[0] == "end" and c[1] == pid)) for pid, i in starts.items())


@pytest.mark.skipif(shutil.which("flock") is None, reason="needs util-linux flock")
def test_one_seed_then_the_once_tables_whose_demos_are_made_beside_the_last_run(tmp_path):
    calls = _campaign(tmp_path, TABLES="ablation", SEEDS="0 1")
    args = [a for e, _, a in calls if e == "start"]
    tables = [a.split()[1] for a in args]
    # the shared demos first; seed 0's workers, then its table; the once tables; seed 1, then both seeds' table
    assert tables[0] == "ablation" and args[0].endswith("--demos-only")
    seed0_table = args.index(next(a for a in args if "--results" in a and a.endswith("--seeds 0")))
    assert tables[seed0_table] == "ablation" and all("--seeds 0 --worker" in a for a in args[1:seed0_table])
    first_seed1 = next(i for i, a in enumerate(args) if "--seeds 1 --worker" in a)
    assert set(tables[seed0_table + 1 : first_seed1]) == {"backbone", "view", "sgm_expert", "data_scaling", "fewshot"}
    assert set(tables[first_seed1:]) == {"ablation"} and args[-1].endswith("--seeds 0 1") and "--results" in args[-1]

    # the own-demos tables' demos: one process each, begun while the view run still trains
    (trainer,) = [pid for event, pid, _ in calls if event == "trains"]  # the other worker found the run held
    trained = [(s, e) for s, e in _span(calls, "reproduce view --scale cpu --data-root") if calls[s][1] == trainer]
    generations = _span(calls, "--workers 1 --demos-only")
    assert len(trained) == 1 and generations
    assert any(s < trained[0][1] for s, _ in generations)  # beside the training, not after it
    _check_own_demos(calls)


def _check_own_demos(calls: list[tuple[str, str, str]]) -> None:
    """Each own-demos table's demos in one process at a time, and its runs only once they are complete."""
    generated = {a.split()[1] for e, _, a in calls if e == "start" and "--workers 1 --demos-only" in a}
    assert generated == {"data_scaling", "fewshot"}
    for table in generated:
        spans = _span(calls, f"reproduce {table} --scale cpu --data-root data --records")
        spans = [(s, e) for s, e in spans if "--demos-only" in calls[s][2]]
        for (_, end), (start, _) in zip(spans, spans[1:]):
            assert end < start  # under the table's lock: one writer at a time
        runs = [s for s, _ in _span(calls, f"reproduce {table} --scale cpu --data-root data --runs") if "--worker" in calls[s][2]]
        assert runs and min(runs) > spans[0][1]  # after the first generation ended


@pytest.mark.skipif(shutil.which("flock") is None, reason="needs util-linux flock")
def test_once_runs_that_end_at_once_leave_the_two_workers_one_demo_set_each(tmp_path):
    # the once pass's runs pending but ending at once (none trains): both workers reach the demos together
    calls = _campaign(tmp_path, TABLES="ablation", SEEDS="0", STUB_VIEW_RUN="0", STUB_DS_DEMOS="3")
    _check_own_demos(calls)
    generations = _span(calls, "--workers 1 --demos-only")
    data_scaling = next(s for s in generations if "reproduce data_scaling" in calls[s[0]][2])
    fewshot = [s for s in generations if "reproduce fewshot" in calls[s[0]][2]]
    assert fewshot[0][0] < data_scaling[1]  # both demo sets at once, by different workers
    assert calls[fewshot[0][0]][1] != calls[data_scaling[0]][1]
    fewshot_runs = [s for s, _ in _span(calls, "reproduce fewshot --scale cpu --data-root data --runs") if "--worker" in calls[s][2]]
    assert min(fewshot_runs) < data_scaling[1]  # trained while data_scaling's demos are still being generated


@pytest.mark.skipif(shutil.which("flock") is None, reason="needs util-linux flock")
def test_a_worker_out_of_a_seeds_runs_goes_on_to_the_next_and_each_seed_is_written_once_complete(tmp_path):
    # seed 1's run trains (sleeps) in one worker: the other starts seed 2 instead of waiting for it
    calls = _campaign(tmp_path, TABLES="ablation", SEEDS="0 1 2", ONCE_TABLES="", ONCE_TABLES_OWN_DEMOS="",
                      STUB_TRAIN="ablation:1")  # fmt: skip
    (trainer,) = [pid for event, pid, _ in calls if event == "trains"]
    (seed1_run,) = [(s, e) for s, e in _span(calls, "--seeds 1 --worker") if calls[s][1] == trainer]
    seed2_runs = _span(calls, "--seeds 2 --worker")
    assert len(seed2_runs) == 2 and min(s for s, _ in seed2_runs) < seed1_run[1]  # no core idle at the seed's end
    writes = [(i, a) for i, (event, _, a) in enumerate(calls) if event == "start" and "--results" in a]
    assert [a.split("--seeds ")[-1] for _, a in writes] == ["0", "0 1", "0 1 2"]  # each seed once, in order
    assert writes[1][0] > seed1_run[1]  # seeds 0 and 1 written once seed 1's last run ended
    assert writes[2][0] > max(e for _, e in seed2_runs)
    assert len({calls[s][1] for s, _ in seed2_runs}) == 2  # one call of each worker

    # a seed-2 run held by a process elsewhere (no worker here records it): the workers write no
    # table of seed 2, and the table-writing call after them does, from every seed
    calls = _campaign(tmp_path / "elsewhere", TABLES="ablation", SEEDS="0 1 2", ONCE_TABLES="",
                      ONCE_TABLES_OWN_DEMOS="", STUB_HELD_ELSEWHERE="ablation:2")  # fmt: skip
    writes = [(i, a) for i, (event, _, a) in enumerate(calls) if event == "start" and "--results" in a]
    assert [a.split("--seeds ")[-1] for _, a in writes] == ["0", "0 1", "0 1 2"]
    assert writes[-1][0] > max(e for _, e in _span(calls, "--seeds 2 --worker"))


def test_each_worker_takes_the_clean_runs_noise_levels_before_the_ablation(tmp_path):
    # noise_clean_trained's runs are the ablation's clean ones: a worker that trains one evaluates it
    # under noise at once, before a machine's stop can take its checkpoint between the two tables
    calls = _campaign(tmp_path, SEEDS="0", ONCE_TABLES="", ONCE_TABLES_OWN_DEMOS="")
    workers = [a.split()[1] for e, _, a in calls if e == "start" and "--seeds 0 --worker" in a]
    assert workers[:2] == ["noise_clean_trained"] * 2
    assert sorted(set(workers)) == ["ablation", "noise", "noise_clean_trained", "views"]
    ablation = [s for s, _ in _span(calls, "reproduce ablation --scale cpu --data-root data --runs") if "--worker" in calls[s][2]]
    noise_clean = _span(calls, "reproduce noise_clean_trained --scale cpu --data-root data --runs")
    assert len(ablation) == 2 and min(ablation) > min(end for _, end in noise_clean)


def test_empty_once_tables_are_skipped_and_status_only_reads(tmp_path):
    calls = _campaign(tmp_path / "a", TABLES="ablation", SEEDS="0", ONCE_TABLES="", ONCE_TABLES_OWN_DEMOS="")
    assert {a.split()[1] for e, _, a in calls if e == "start"} == {"ablation"}

    calls = [a for e, _, a in _campaign(tmp_path / "b", "--status", TABLES="ablation noise", SEEDS="0 1") if e == "start"]
    assert [a.split(" --")[0] for a in calls] == ["reproduce ablation noise",  # one process per seed range
                                                  "reproduce backbone view sgm_expert data_scaling fewshot"]
    assert all("--status" in a for a in calls)  # nothing generated or trained
    assert calls[0].endswith("--seeds 0 1") and calls[1].endswith("--seeds 0")


@pytest.mark.skipif(shutil.which("flock") is None, reason="needs util-linux flock")
def test_recorded_tables_are_skipped_and_the_one_left_gets_both_cores_for_its_demos(tmp_path):
    # a fresh machine where seed 0 of every table but data_scaling is recorded
    recorded = "ablation backbone view sgm_expert fewshot"
    calls = _campaign(tmp_path, TABLES="ablation", SEEDS="0", STUB_RECORDED=recorded, STUB_VIEW_RUN="0")
    args = [a for e, _, a in calls if e == "start"]
    assert args[0].startswith("reproduce ablation") and args[0].endswith("--demos-only")  # the shared demos
    assert {a.split()[1] for a in args[1:]} == {"data_scaling"}  # nothing of a recorded table, its table file neither
    demos = [a for a in args if "--demos-only" in a][1:]
    assert demos == [a for a in demos if "--workers 2" in a] and demos  # one process of two workers, alone
    first_run = next(i for i, a in enumerate(args) if "--worker " in a + " ")
    assert all("--demos-only" in a for a in args[1:first_run])
    runs = [a for a in args if "--seeds 0 --worker" in a]
    assert len(runs) == 2  # the two workers
    assert args[-1].endswith("--seeds 0") and "--results" in args[-1]  # its table, from the records


def test_the_records_are_asked_once_per_pass_and_a_table_left_untold_stops_the_campaign(tmp_path):
    calls = _campaign(tmp_path / "a", TABLES="ablation noise", SEEDS="0",
                      STUB_RECORDED="ablation noise backbone view sgm_expert data_scaling fewshot")  # fmt: skip
    log = [line.split(" ", 2) for line in (tmp_path / "a" / "calls.log").read_text().splitlines()]
    asked = [a.split(" --")[0] for e, _, a in log if e == "start" and " --status " in f" {a} "]
    assert asked == ["reproduce ablation noise", "reproduce backbone view sgm_expert data_scaling fewshot"]
    assert [a for _, _, a in calls if "--demos-only" not in a] == []  # every table recorded: nothing run

    with pytest.raises(subprocess.CalledProcessError) as failed:
        _campaign(tmp_path / "b", TABLES="ablation noise", SEEDS="0", STUB_UNTOLD="noise")
    assert "no status of noise" in failed.value.stderr.decode()
    log = (tmp_path / "b" / "calls.log").read_text()
    assert " --worker " not in log  # no run started on a status it could not read
