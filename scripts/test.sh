#!/usr/bin/env bash
# Run the whole default test suite inside the project's virtual environment (created on first use).
# Extra arguments go to pytest (e.g. `-m slow` for the long tests, or `-n 0` to run in one process).
# The tests run in parallel processes (pytest-xdist, one file per worker at a time): one per core, at most 4
# (LAYOUTMVS_TEST_WORKERS=N to choose; 1 runs them in this process). Each worker keeps to one thread
# (tests/conftest.py), so N workers use N cores.
set -euo pipefail
here="$(cd "$(dirname "$0")/.." && pwd)"
bash "$here/scripts/setup.sh"
cd "$here"
workers=${LAYOUTMVS_TEST_WORKERS:-$(nproc 2>/dev/null || echo 1)}
if ! [[ "$workers" =~ ^[1-9][0-9]*$ ]]; then
  echo "scripts/test.sh: LAYOUTMVS_TEST_WORKERS=$workers: not a positive whole number" >&2
  exit 2
fi
[ -n "${LAYOUTMVS_TEST_WORKERS:-}" ] || [ "$workers" -le 4 ] || workers=4
parallel=()
[ "$workers" -eq 1 ] || parallel=(-n "$workers" --dist loadfile)
exec "${LAYOUTMVS_VENV:-.venv}/bin/python" -m pytest "${parallel[@]}" "$@"
