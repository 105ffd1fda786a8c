#!/usr/bin/env bash
# Set up if needed, then run the test suite (unit tests on tiny models plus real ManiSkill smoke
# tests). Extra arguments go to pytest, e.g. `bash scripts/test.sh -k registry`.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
export HF_HUB_OFFLINE=1 TRANSFORMERS_OFFLINE=1 MLFLOW_DISABLE_TELEMETRY=true
exec .venv/bin/python -m pytest -m "not slow and not gpu" "$@"
