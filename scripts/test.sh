#!/usr/bin/env bash
# Set up (idempotent) and run the whole test suite. CI calls exactly this (.ci/run).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
. .venv/bin/activate
export FBC_NO_PROGRESS=1
python -m pytest -q "$@"
