#!/usr/bin/env bash
# Create .venv (if absent) and install fbconstrain with its test tools. torch is installed first, pinned,
# so that pip never pulls a multi-GB CUDA build on a CPU machine (override with TORCH_SPEC=...).
set -euo pipefail
cd "$(dirname "$0")/.."
PYTHON=${PYTHON:-python3}
TORCH_SPEC=${TORCH_SPEC:-torch==2.13.0}
if [ ! -x .venv/bin/python ]; then
  "$PYTHON" -m venv .venv
fi
. .venv/bin/activate
python -m pip install -q --disable-pip-version-check --upgrade pip 2>&1 | grep -v "^WARNING: Location" || true
if ! python -c "import torch" 2>/dev/null; then
  python -m pip install -q --disable-pip-version-check "$TORCH_SPEC" 2>&1 | grep -v "^WARNING: Location" || true
fi
python -m pip install -q --disable-pip-version-check -e ".[dev,plot,ray]" 2>&1 | grep -v "^WARNING: Location" || true
python -c "import torch, fbconstrain" || { echo "setup failed: torch/fbconstrain not importable" >&2; exit 1; }
