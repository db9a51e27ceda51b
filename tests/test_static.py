"""The static checks CI runs: mypy (settings in pyproject's ``[tool.mypy]``) and ruff's lint and format check.

Run with the venv's own interpreter (``sys.executable -m ...``), so the pinned versions of the ``dev`` extra are
the ones checked; each must exit 0, and a failure shows the tool's output.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

CHECKS = {
    "mypy": ["mypy"],
    "ruff check": ["ruff", "check"],
    "ruff format": ["ruff", "format", "--check", "layoutmvs", "tests"],
}


@pytest.mark.parametrize("name", sorted(CHECKS))
def test_static_check(name: str) -> None:
    cmd = [sys.executable, "-m", *CHECKS[name]]
    proc = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, f"{' '.join(cmd)} exited {proc.returncode}:\n{proc.stdout}\n{proc.stderr}"
