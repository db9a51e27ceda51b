#!/usr/bin/env bash
# Run the whole default test suite inside the project's virtual environment (created on first use).
# Extra arguments go to pytest (e.g. `-m slow` for the long tests).
set -euo pipefail
here="$(cd "$(dirname "$0")/.." && pwd)"
bash "$here/scripts/setup.sh"
cd "$here"
exec "${LAYOUTMVS_VENV:-.venv}/bin/python" -m pytest "$@"
