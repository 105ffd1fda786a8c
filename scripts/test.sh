#!/usr/bin/env bash
# Set up if needed, then run the test suite (unit tests on tiny models plus real ManiSkill smoke
# tests). Extra arguments go to pytest, e.g. `bash scripts/test.sh -k registry`.
#
# The suite runs in one pytest-xdist process per core (at most 4, SPATIALACTOR_TEST_WORKERS to
# choose), each with one thread for torch, OpenMP and Mesa's llvmpipe: two processes with two
# threads each on two cores ran ~10x slower per step than one alone. Test files are the unit of
# distribution (`--dist loadfile`), so a module's demos are generated once.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
export HF_HUB_OFFLINE=1 TRANSFORMERS_OFFLINE=1 MLFLOW_DISABLE_TELEMETRY=true
# (nproc counts OMP_NUM_THREADS as the core count: read the cores without it)
cores=$(env -u OMP_NUM_THREADS -u OMP_THREAD_LIMIT nproc)
export OMP_NUM_THREADS=1 MKL_NUM_THREADS=1 LP_NUM_THREADS=1
workers=${SPATIALACTOR_TEST_WORKERS:-$((cores < 4 ? cores : 4))}
exec .venv/bin/python -m pytest -m "not slow and not gpu" -n "$workers" --dist loadfile "$@"
