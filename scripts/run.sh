#!/usr/bin/env bash
# Run the layoutmvs command line inside the project's virtual environment (created on first use).
set -euo pipefail
here="$(cd "$(dirname "$0")/.." && pwd)"
bash "$here/scripts/setup.sh"
exec "$here/${LAYOUTMVS_VENV:-.venv}/bin/layoutmvs" "$@"
