"""``layoutmvs.geometry`` imports its ops on first use: the constants and angle formulas need no torch, and
every export is the op of its submodule."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

import layoutmvs.geometry as geometry
from layoutmvs.geometry import angles, camera, sweep

REPO = Path(__file__).resolve().parents[2]


def test_the_angles_module_needs_no_torch() -> None:
    code = (
        "import sys\nfrom layoutmvs.geometry.angles import FIXED_CAMERA_HEIGHT\nimport layoutmvs.geometry as g\n"
        "assert g.FIXED_CAMERA_HEIGHT == FIXED_CAMERA_HEIGHT and 'torch' not in sys.modules\n"
        "g.bearing_grid\nassert 'torch' in sys.modules\n"
    )
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")])}
    res = subprocess.run([sys.executable, "-c", code], cwd=REPO, env=env, capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr[-2000:]


def test_every_export_is_its_submodules_op() -> None:
    assert geometry.bearing_grid is camera.bearing_grid and geometry.warp_volume is sweep.warp_volume
    assert geometry.row_to_latitude is angles.row_to_latitude
    assert set(geometry.__all__) <= set(dir(geometry))
    for name in geometry.__all__:
        assert getattr(geometry, name).__module__.startswith("layoutmvs.geometry."), name
    assert geometry.sweep is sweep  # a submodule is an attribute too


def test_an_unknown_name_is_an_attribute_error() -> None:
    with pytest.raises(AttributeError, match="no attribute 'nosuch'"):
        geometry.nosuch  # noqa: B018
    with pytest.raises(ImportError):
        from layoutmvs.geometry import nosuch  # noqa: F401
