#!/usr/bin/env bash
# The cpu-scale tables (benchmarks/results/{ablation,noise_clean_trained,noise,views}.{json,md,png}), end to end on a
# 2-core machine: the offline depth expert, the demos, then every table's runs of the first training
# seed split over two single-threaded workers (each takes the next run no other holds: `reproduce
# --worker`; logs in RUNS/logs/seed<S>-worker<W>.log) and every table written from it (`spatialactor
# reproduce TABLE --scale cpu --seeds ...`, which re-uses the finished runs and evaluations; "interim"
# until the last seed). After the first seed come the paper's other tables (backbone, view,
# data_scaling, fewshot, sgm_expert) from training seed 0 alone, so that every ablation has run once
# before any is replicated; then the other seeds in one pass of two workers, each going on to the
# next seed's runs when it finds none of its seed left (logs RUNS/logs/seed1-2-worker<W>.log),
# and every table written after each seed from the seeds done so far. Every step resumes: re-run after a
# kill (a run loses at most the steps since its last checkpoint, train.checkpoint_every). A seed of all
# tables is about 20 runs and 26 evaluations of 30 episodes: at ~25 min per run (Intel Xeon) ~4 hours
# on two cores; on an AMD EPYC (Zen 1) 30-75 min of training per run (1.7-3.3 s per step, the
# entangled baseline fastest, a two-stage run 1.65 times a one-stage one) plus ~5 of evaluation
# each, ~9 hours. Nothing else should run beside it: a third process slows both
# workers (3-4.5 s per step seen with tests running).
#
# Every finished evaluation is also recorded under RECORDS (benchmarks/results/runs/cpu: small json
# files, committed), and a recorded one is re-used instead of trained again: a campaign longer than
# one machine's life goes on from a fresh clone where the last machine stopped. A table whose evaluations
# are all recorded (as `reproduce --status` matches them) is skipped: its demos are not generated again,
# nor its files written again. The demos are
# generated exactly (`exact=True`), so a fresh clone's demos, and with them the runs' names, are
# those the records were made on.
#
# The frozen depth expert of the SGM rows is committed (benchmarks/weights/spatialactor-expert-tiny,
# 0.6 MB, made by the pretrain-expert command below): it saves every fresh machine ~40 CPU minutes
# and keeps the records valid across CPUs whose floating point might give other weights. Delete it
# (or pass another WEIGHTS) and the script pre-trains it again.
#
#   bash benchmarks/cpu_tables.sh                   # DATA=data RUNS=runs WEIGHTS=benchmarks/weights by default
#   TABLES="views" bash benchmarks/cpu_tables.sh    # one table (runs shared with others are re-used)
#   SEEDS="0" bash benchmarks/cpu_tables.sh         # the first seed of every table (interim tables)
#   bash benchmarks/cpu_tables.sh --status          # what is recorded, in training here and left of each table
set -euo pipefail
cd "$(dirname "$0")/.."

SA=.venv/bin/spatialactor
# this checkout's code, also when .venv was installed from another checkout (a campaign pinned to a
# commit in a `git worktree`, with .venv linked: docs/experiments.md)
PYTHONPATH="$PWD/src:$PWD/src/plugins:$(printf '%s:' "$PWD"/plugins/*/src)${PYTHONPATH:-}"
export PYTHONPATH
DATA=${DATA:-data}
RUNS=${RUNS:-runs}
WEIGHTS=${WEIGHTS:-benchmarks/weights}
LOGS=${LOGS:-$RUNS/logs}
RESULTS=${RESULTS:-benchmarks/results}
RECORDS=${RECORDS:-$RESULTS/runs/cpu}
# noise_clean_trained first: its two runs per seed are the ablation table's clean rvt2-baseline and
# spatialactor runs, and a worker evaluates a run under the noise levels of the table it took it
# from, so each is evaluated under the three noise levels as soon as it is trained (the ablation's
# worker then adds the clean evaluation from the same checkpoint). Run after the ablation, a
# machine that stopped between the two tables took the checkpoints of runs recorded clean, and
# their noise evaluations needed them trained again. views before noise: the views table says
# whether the cpu-scale tables should look through the cameras or RVT-2's virtual views, so its
# first seed is wanted before more seeds of the others
TABLES=${TABLES:-noise_clean_trained ablation views noise}
SEEDS=${SEEDS:-0 1 2}  # the scale's training seeds
# the paper's other tables, run once after the first seed (run_once_tables, below); set empty
# (ONCE_TABLES_OWN_DEMOS="") to skip them
ONCE_TABLES=${ONCE_TABLES-backbone view sgm_expert}
ONCE_TABLES_OWN_DEMOS=${ONCE_TABLES_OWN_DEMOS-data_scaling fewshot}
export SPATIALACTOR_WEIGHTS=$WEIGHTS
# one thread per process (torch and Mesa's llvmpipe): two processes share the two cores
export OMP_NUM_THREADS=1 MKL_NUM_THREADS=1 LP_NUM_THREADS=1
# `bash benchmarks/cpu_tables.sh --status`: what is recorded, in training here and left of every
# table (`reproduce --status`: reads the records and RUNS, changes nothing), then stop
if [[ "${1:-}" == --status ]]; then
  if [[ -n "${TABLES// }" ]]; then
    $SA reproduce $TABLES --scale cpu --status --records "$RECORDS" --runs "$RUNS" --seeds $SEEDS; echo
  fi
  if [[ -n "${ONCE_TABLES// }${ONCE_TABLES_OWN_DEMOS// }" ]]; then
    $SA reproduce $ONCE_TABLES $ONCE_TABLES_OWN_DEMOS --scale cpu --status --records "$RECORDS" --runs "$RUNS" --seeds 0
  fi
  exit 0
fi
mkdir -p "$LOGS" "$RECORDS"

# the frozen expert KIND pre-trained in simulation into WEIGHTS/NAME, unless it is there (one recipe for both kinds)
pretrain_expert() {
  [ -f "$WEIGHTS/$2/model.safetensors" ] && return 0
  $SA pretrain-expert --suite core --kind "$1" --out "$WEIGHTS/$2" --variant tiny --steps 5000 \
    --scenes 100 --arm-poses 2 --views front,left_shoulder,right_shoulder,wrist --size 128 --pose-jitter 0.04 \
    --batch-size 16 --lr 0.001 --seed 0 --threads 1 --resume --no-progress
}
pretrain_expert depth_anything_v2 spatialactor-expert-tiny
# the training demos and the held-out demos of the keyframe errors (the four tables share them),
# generated here, before the workers start, so that two processes never write one demo set; from the
# seeds the records' demos were made of (a plan that failed on their machine may succeed on this one,
# or the other way round)
$SA reproduce ablation --scale cpu --data-root "$DATA" --records "$RECORDS" --workers 2 --demos-only

# two single-threaded workers over the tables given (`reproduce --worker`: each takes the next run
# that no other process holds, table after table, so that neither waits while the other trains a
# longer run), logging to LOGS/LABEL-worker{0,1}.log. With THEN set to a function, a worker out of
# runs calls it, while the other may still train
run_workers() {
  local label=$1 seed=$2 w pids=()
  shift 2
  for w in 0 1; do
    (
      for table in "$@"; do
        $SA reproduce "$table" --scale cpu --data-root "$DATA" --runs "$RUNS" --seeds "$seed" --worker --records "$RECORDS"
      done
      if [[ -n "${THEN:-}" ]]; then "$THEN"; fi
    ) >"$LOGS/$label-worker$w.log" 2>&1 &
    pids+=($!)
  done
  for pid in "${pids[@]}"; do wait "$pid"; done
}

# the tables of "$@" (after SEEDS=...) with an evaluation of those seeds not in RECORDS
# (`reproduce --status`, which reads the records only; one process for all, each table's answer under
# its "# TABLE at scale cpu: status" heading): a table whose runs are all recorded needs neither its
# demos, which a fresh machine would otherwise generate again, nor a worker, nor to be written again
# (its files are committed)
pending() {
  local seeds=$1 answer
  shift
  (($#)) || return 0
  answer=$($SA reproduce "$@" --scale cpu --status --records "$RECORDS" --runs "$RUNS" --seeds $seeds) || return 1
  awk -v asked="$*" '
    /^# [^ ]+ at scale [^ ]+: status$/ { table = $2 }
    /^[0-9]+ of [0-9]+ evaluations recorded/ { told[table] = 1; if ($1 != $3) print table }
    END { n = split(asked, want, " ")
          for (i = 1; i <= n; i++) if (!(want[i] in told)) { print "no status of " want[i] > "/dev/stderr"; exit 1 } }
  ' <<<"$answer"
}

# the tables "$1" written from the seeds "${@:2}" (re-using their recorded runs and evaluations;
# interim unless the seeds end at the scale's last)
write_tables() {
  local table
  for table in $1; do
    $SA reproduce "$table" --scale cpu --data-root "$DATA" --runs "$RUNS" --records "$RECORDS" --results "$RESULTS" \
      --seeds "${@:2}"
  done
}

# the first training seed of TABLES, then every table written from it (interim); nothing where every
# evaluation of that seed is recorded
run_seed() {
  local open
  open=$(pending "$1" $TABLES)
  if [[ -z "$open" ]]; then echo "seed $1: every evaluation recorded"; return 0; fi
  run_workers "seed$1" "$1" $open
  write_tables "$TABLES" "$1"
}

# the paper's other tables once, training seed 0 (interim tables: one seed, no verdicts), so
# that every ablation of the paper has run in simulation: 1 new run each for backbone (DINO) and view
# (the front camera alone, on virtual views with two stages), 2 for sgm_expert (ZoeDepth instead of Depth-Anything-V2, clean and heavy; its tiny
# expert is pre-trained the same way first unless committed: benchmarks/results/depth_expert.md
# compares the two offline), 4 for data_scaling (16 to 320 demos per task) and 2 pre-training runs
# on the core suite and 2 fine-tuning runs for fewshot. ONCE_TABLES train on the demos above and
# start at once; ONCE_TABLES_OWN_DEMOS have demo sets of their own (data_scaling's 320 per task and
# fewshot's core suite: 1920 and 512 demos, of which the 384 the ablation's set holds are linked
# from it, the rest ~1.5 hours and ~10 minutes in one process beside the other). A worker out of
# ONCE_TABLES' runs generates, in one process, each of those demo sets that the other worker is not
# generating, then trains their runs, a table as soon as its demos are complete: a fresh machine
# trains before it generates demos that only later runs need, the two workers generate one demo set
# each, and the first done trains while the other still generates. With every ONCE_TABLES run
# recorded (`pending`) both cores generate the own-demos sets first, then their workers start.

# the demo sets of ONCE_TABLES_OWN_DEMOS with $1 processes (generated or completed)
own_demos() {
  local table
  for table in $ONCE_TABLES_OWN_DEMOS; do
    $SA reproduce "$table" --scale cpu --data-root "$DATA" --records "$RECORDS" --workers "$1" --demos-only
  done
}

# a worker out of ONCE_TABLES' runs (run_workers' THEN): every ONCE_TABLES_OWN_DEMOS demo set no
# other worker holds, in one process under its lock (LOGS/demos-TABLE.lock: never two writers), then
# those tables' runs, each table once its lock is free (its demos complete: whoever held the lock
# made them) and the tables still being generated after, checked every 10 s
own_demos_then_runs() {
  local table rc pending left
  for table in $ONCE_TABLES_OWN_DEMOS; do
    rc=0
    (flock -n 9 || exit 75
     $SA reproduce "$table" --scale cpu --data-root "$DATA" --records "$RECORDS" --workers 1 --demos-only
    ) 9>"$LOGS/demos-$table.lock" || rc=$?
    [[ $rc == 0 || $rc == 75 ]] || return "$rc"  # 75: the other worker is generating them
  done
  pending=($ONCE_TABLES_OWN_DEMOS)
  while ((${#pending[@]})); do
    left=()
    for table in "${pending[@]}"; do
      if flock -n "$LOGS/demos-$table.lock" true; then
        $SA reproduce "$table" --scale cpu --data-root "$DATA" --runs "$RUNS" --seeds 0 --worker --records "$RECORDS"
      else
        left+=("$table")
      fi
    done
    pending=(${left[@]+"${left[@]}"})
    if ((${#pending[@]})); then sleep 10; fi
  done
}

run_once_tables() {
  local table open once="" own=""
  open=$(pending 0 $ONCE_TABLES $ONCE_TABLES_OWN_DEMOS)
  for table in $open; do
    if [[ " $ONCE_TABLES_OWN_DEMOS " == *" $table "* ]]; then own+=" $table"; else once+=" $table"; fi
  done
  if [[ " $once " == *" sgm_expert "* || " $own " == *" sgm_expert "* ]]; then
    pretrain_expert zoedepth spatialactor-zoedepth-tiny
  fi
  for table in $once; do  # no demos to generate unless DATA lacks the set above
    $SA reproduce "$table" --scale cpu --data-root "$DATA" --records "$RECORDS" --workers 2 --demos-only
  done
  # each worker out of ONCE_TABLES' runs generates the other tables' demos no other worker holds,
  # then trains their runs; with no ONCE_TABLES run left, both cores generate those demos first
  if [[ -n "${once// }" ]]; then ONCE_TABLES_OWN_DEMOS=$own THEN=own_demos_then_runs run_workers once 0 $once; fi
  ONCE_TABLES_OWN_DEMOS=$own own_demos 2  # every demo set complete before the workers start
  if [[ -n "${own// }" ]]; then run_workers once-own-demos 0 $own; fi
  write_tables "$once $own" 0
}

# every table written from the seeds "$@" (interim unless they end at the scale's last) by the first
# worker to find all their evaluations recorded, once per pass ($MARKS: the pass's marks, one per last
# seed written), under a lock: the worker that ends a seed's last run writes its tables
write_tables_once() {
  local left
  (
    flock 9
    [[ -e "$MARKS/${*: -1}" ]] && exit 0
    left=$(pending "$*" $TABLES)
    [[ -z "$left" ]] || exit 0  # a run of these seeds is still held by the other worker
    write_tables "$TABLES" "$@"
    touch "$MARKS/${*: -1}"
  ) 9>"$MARKS/lock"
}

# the seeds after the first ("$@" is every seed) in one pass of two workers, each taking seed after
# seed: a worker that finds no run of its seed left starts the next seed's while the other trains the
# last (one pass per seed idled a core for up to a two-stage run, ~50 minutes, at every seed's end);
# after each seed the tables, from every seed up to it (write_tables_once). A seed whose evaluations
# are all recorded before the pass is neither run nor written again
run_later_seeds() {
  local all=("$@") open=() i w label pids=() any=""
  for ((i = 1; i < ${#all[@]}; i++)); do
    open[i]=$(pending "${all[i]}" $TABLES)
    if [[ -z "${open[i]}" ]]; then echo "seed ${all[i]}: every evaluation recorded"; else any=1; fi
  done
  [[ -n "$any" ]] || return 0
  label="seed$(IFS=-; echo "${all[*]:1}")"
  MARKS=$(mktemp -d)
  for w in 0 1; do
    (
      for ((i = 1; i < ${#all[@]}; i++)); do
        [[ -n "${open[i]}" ]] || continue
        for table in ${open[i]}; do
          $SA reproduce "$table" --scale cpu --data-root "$DATA" --runs "$RUNS" --seeds "${all[i]}" --worker \
            --records "$RECORDS"
        done
        write_tables_once "${all[@]:0:i+1}"
      done
    ) >"$LOGS/$label-worker$w.log" 2>&1 &
    pids+=($!)
  done
  for pid in "${pids[@]}"; do wait "$pid"; done
  # an evaluation neither worker recorded (its run held by a process elsewhere on the runs directory):
  # the tables from the table-writing call, which waits for such a run or trains what is missing
  if [[ ! -e "$MARKS/${all[-1]}" ]]; then write_tables "$TABLES" "${all[@]}"; fi
  rm -rf "$MARKS"
}

# the first seed of every table, then every ablation of the paper once, then the other seeds: each
# ablation is evaluated in simulation before any is replicated
seeds=($SEEDS)
run_seed "${seeds[0]}"
run_once_tables
run_later_seeds "${seeds[@]}"
