#!/usr/bin/env bash
# One command from a fresh clone: set everything up, then run the main job on its built-in default.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
. .venv/bin/activate
fbc demo "$@"
