"""The notebooks of ``notebooks/`` (DESIGN.md: "executed by the test suite on tiny settings").

Every notebook is parsed (nbformat 4 JSON), checked for stored outputs and IPython magics, then its
code cells are run in order in one fresh namespace with ``LAYOUTMVS_NOTEBOOK_TINY=1``, the working
directory and ``tempfile``'s folder in ``tmp_path``. Notebooks with a checker below are then held
to the results they leave in that namespace. IPython is not needed: no magics, and a picture is
the last expression of its cell (Jupyter shows it; here it is simply evaluated).
"""

from __future__ import annotations

import json
import math
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest

NOTEBOOKS = Path(__file__).resolve().parents[1] / "notebooks"
ALL_NOTEBOOKS = sorted(p.name for p in NOTEBOOKS.glob("*.ipynb"))


def _source(cell: dict[str, Any]) -> str:
    src = cell.get("source", "")
    return "".join(src) if isinstance(src, list) else str(src)


def _load_clean(name: str) -> dict[str, Any]:
    """The notebook's JSON, checked: nbformat 4, no outputs, no execution counts, no magics."""
    nb = json.loads((NOTEBOOKS / name).read_text(encoding="utf-8"))
    assert nb.get("nbformat") == 4, f"{name}: not an nbformat 4 notebook"
    assert nb.get("cells"), f"{name}: no cells"
    for i, cell in enumerate(nb["cells"]):
        assert cell["cell_type"] in ("markdown", "code", "raw"), f"{name}: cell {i}: type {cell['cell_type']!r}"
        if cell["cell_type"] != "code":
            continue
        assert cell.get("outputs") == [], f"{name}: cell {i} has stored outputs"
        assert cell.get("execution_count") is None, f"{name}: cell {i} has an execution count"
        for line in _source(cell).splitlines():
            assert not line.lstrip().startswith(("%", "!")), f"{name}: cell {i} has an IPython magic: {line!r}"
    return nb


def _execute(name: str, monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> dict[str, Any]:
    nb = _load_clean(name)
    monkeypatch.setenv("LAYOUTMVS_NOTEBOOK_TINY", "1")
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    ns: dict[str, Any] = {"__name__": "__main__"}
    for i, cell in enumerate(nb["cells"]):
        if cell["cell_type"] == "code":
            exec(compile(_source(cell), f"{name}:cell{i}", "exec"), ns)
    return ns


def _check_explore(ns: dict[str, Any], tmp_path: Path) -> None:
    from PIL import Image

    assert ns["TINY"] is True
    out = Path(ns["OUT"]).resolve()
    assert out.is_relative_to(tmp_path.resolve()), f"the notebook wrote outside tmp_path: {out}"
    assert len(ns["scene_dirs"]) == 1 and len(ns["scene"].panoramas) == 2
    metrics = ns["metrics"]
    assert set(metrics) == {f"{m} ({lay} layouts)" for m in ns["METHODS"] for lay in ns["LAYOUTS"]}
    assert {"photometric", "learned"} <= set(ns["METHODS"]) and "true" in ns["LAYOUTS"]
    for name, m in metrics.items():
        for key in ("depth_rmse", "scale_error"):
            assert m[key] is not None and math.isfinite(m[key]) and m[key] >= 0, (name, key, m[key])
    # measured on this tiny scene: 0.002 m / 0.007 m (photometric), 0.06 m / 0.09 m (learned)
    assert metrics["photometric (true layouts)"]["scale_error"] < 0.3
    assert metrics["photometric (true layouts)"]["depth_rmse"] < 0.3
    assert metrics["learned (true layouts)"]["scale_error"] < 0.5
    for (layouts, method, scene_name), summary in ns["summaries"].items():
        assert summary["method"] == method
        assert (out / "pred" / layouts / method / scene_name / "summary.json").is_file()
    # the fusion step: one room, fused views evaluated; the photometric views agree, so fusion keeps them
    # at least as close to the truth as before (a generous 2 cm margin) and within one room
    for layouts, fused in ns["fused_results"].items():
        base = ns["results"][f"photometric ({layouts} layouts)"]["mean"]
        assert fused["mean"]["scale_error"] <= base["scale_error"] + 0.02
        assert 0.0 < fused["room_mean"]["iou_2d"] <= 1.0
    assert len(ns["scene_layout"]["rooms"]) == 1
    assert isinstance(ns["top_view"], Image.Image)
    assert ns["top_view"].width >= 2 * 400 and ns["top_view"].height >= 400
    assert (out / "top_view_true.png").is_file()


def _check_geometry(ns: dict[str, Any], tmp_path: Path) -> None:
    assert ns["TINY"] is True
    # the projected room corners are the 2D layout's corners; the sphere sweep at the true ranges
    # samples where the layout homography with the true planes does
    assert ns["corner_error_px"] < 1e-6
    assert ns["sphere_grid_diff"] < 1e-4
    # the true floor plane reproduces the reference, a wrong one does not (measured 0.007 vs 0.053)
    assert ns["err_true"] < ns["err_wrong"]
    assert ns["err_true"] < 0.5 * ns["err_wrong"]
    assert ns["err_true"] < 0.03
    assert ns["element_errors"] and max(ns["element_errors"].values()) < 0.05
    # the floor's sweep finds the camera height within one hypothesis step
    assert abs(ns["best_height"] - ns["true_height"]) <= ns["step"] * (1 + 1e-6)


def _check_real(ns: dict[str, Any], tmp_path: Path) -> None:
    if not ns["AVAILABLE"]:
        pytest.skip(f"the real fixture {ns['FIXTURE']} is absent")
    heights = ns["camera_heights"]
    # one floor for the room: both cameras (at the same z in the pose file) get the same height, within 5 %
    # of the truth (0.98 with the shipped network; tests/pipeline/test_consensus.py asks 2 % of reconstruct)
    assert len(heights) == 2 and len(set(heights.values())) == 1, heights
    assert all(0.95 <= h <= 1.05 for h in heights.values()), heights
    # the notebook works in a temporary folder (here under tmp_path, tempfile's folder), never in notebooks/
    work = ns["WORK"]
    assert tmp_path in work.parents and (work / "floor_plan.png").is_file()
    assert len(ns["overlays"]) == 2 and ns["overlays"][0].shape == (1024, 2048, 3)
    assert (work / "layouts.png").is_file()
    # the Python API: the fused room in memory, its GeoJSON in camera heights (ZInD's unit), never "m"
    fused = ns["fused"]
    assert len(fused.rooms) == 1 and fused.units == "camera-heights"
    plan = json.loads((work / "plan.geojson").read_text())
    ring = np.asarray(plan["features"][0]["geometry"]["coordinates"][0][:-1])
    room = np.asarray(fused.rooms[0]["floor_polygon"])  # the export draws the storey plan's room: the same
    assert len(ring) == len(room)  # corners, maybe from another first corner
    assert any(np.allclose(np.roll(ring, k, axis=0), room, atol=1e-6) for k in range(len(ring)))


CHECKS: dict[str, Callable[[dict[str, Any], Path], None]] = {
    "explore_reconstruction.ipynb": _check_explore,
    "geometry_ops.ipynb": _check_geometry,
    "real_capture.ipynb": _check_real,
}


def test_notebooks_exist() -> None:
    assert set(CHECKS) <= set(ALL_NOTEBOOKS), f"missing notebooks: {sorted(set(CHECKS) - set(ALL_NOTEBOOKS))}"


@pytest.mark.parametrize("name", ALL_NOTEBOOKS)
def test_notebook_runs(name: str, monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    ns = _execute(name, monkeypatch, tmp_path)
    check = CHECKS.get(name)
    if check is not None:
        check(ns, tmp_path)
