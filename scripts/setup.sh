#!/usr/bin/env bash
# Create (or refresh) the project's virtual environment in .venv.
# Idempotent: does nothing when .venv already matches pyproject.toml.
set -euo pipefail
exec 1>&2  # setup talks on stderr only: stdout belongs to the command it prepares
cd "$(dirname "$0")/.."
VENV=${LAYOUTMVS_VENV:-.venv}
PY=${PYTHON:-python3}
stamp="$VENV/.layoutmvs-stamp"
want=$(sha256sum pyproject.toml scripts/setup.sh | sha256sum | cut -d' ' -f1)
if [ -x "$VENV/bin/python" ] && [ -f "$stamp" ] && [ "$(cat "$stamp")" = "$want" ]; then
  exit 0
fi
echo "[setup] setting up the virtual environment in $VENV (missing, or pyproject.toml / scripts/setup.sh changed)" >&2
[ -x "$VENV/bin/python" ] || "$PY" -m venv "$VENV"
"$VENV/bin/python" -m pip install -q --upgrade pip >/dev/null 2>&1 || true
# The CPU build of torch (a wheel on this machine's disk); the package itself asks only for a range.
"$VENV/bin/python" -m pip install -q "torch==2.13.0" 2>&1 | grep -v "^WARNING: Location" || true
"$VENV/bin/python" -m pip install -q -e ".[dev]" 2>&1 | grep -v "^WARNING: Location" || true
"$VENV/bin/python" -c "import torch, kornia, pytorch_lightning, hydra, skimage, layoutmvs" 
echo "$want" > "$stamp"
