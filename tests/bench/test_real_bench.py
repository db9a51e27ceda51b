"""Tests of layoutmvs.bench.real: the truth of each real fixture and the figures' plumbing."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from shapely.geometry import Polygon, box

from layoutmvs.bench.real import lgtnet_demo_figures, real_layout_figures, visible_region

REAL = Path(__file__).resolve().parents[2].parent / "shared" / "fixtures" / "real"
DEMO = REAL / "lgtnet_demo"


def test_visible_region_of_a_convex_room_is_the_room() -> None:
    room = np.array([[0.0, 0.0], [5.0, 0.0], [5.0, 3.0], [0.0, 3.0]])
    seen = Polygon(visible_region(room, np.array([1.0, 2.0]), num_rays=2048))
    assert seen.symmetric_difference(Polygon(room)).area / Polygon(room).area < 2e-3


def test_visible_region_cuts_off_what_a_corner_hides() -> None:
    # an L room: the arm x in [0, 2], y in [0, 6] plus the arm x in [0, 6], y in [0, 2]; from (5, 1) the
    # upper part of the vertical arm hides behind the inner corner (2, 2)
    L = np.array([[0.0, 0.0], [6.0, 0.0], [6.0, 2.0], [2.0, 2.0], [2.0, 6.0], [0.0, 6.0]])
    o = np.array([5.0, 1.0])
    seen = Polygon(visible_region(L, o, num_rays=4096))
    # independent: what is visible from o is the L minus the part of the vertical arm beyond the line
    # through o and the inner corner (2, 2)
    d = np.array([2.0, 2.0]) - o
    n = np.array([d[1], -d[0]])  # towards the hidden side (the side of (0, 6))
    assert d[0] * (6 - o[1]) - d[1] * (0 - o[0]) < 0 and d[0] * n[1] - d[1] * n[0] < 0
    half = Polygon([o - 100 * d, o + 100 * d, o + 100 * d + 100 * n, o - 100 * d + 100 * n])
    hidden = half.intersection(box(0, 2, 2, 6))
    want = Polygon(L).difference(hidden)
    assert seen.symmetric_difference(want).area / want.area < 5e-3
    with pytest.raises(ValueError, match="inside"):
        visible_region(L, np.array([10.0, 10.0]))


@pytest.mark.skipif(not (DEMO / "demo.json").is_file(), reason=f"real fixture lgtnet_demo not found at {DEMO}")
def test_lgtnet_demo_figures_of_the_truth_are_perfect() -> None:
    from PIL import Image

    from layoutmvs.importers.write import panoannotator_layout

    data = json.loads((DEMO / "demo.json").read_text())
    with Image.open(DEMO / "demo.png") as im:
        H = im.size[1]
    truth = panoannotator_layout(data, height=H)

    def oracle(image):
        assert image.shape[:2] == (H, 2 * H)
        return truth, None

    fig = lgtnet_demo_figures(DEMO, oracle)
    assert fig["iou_2d"] == pytest.approx(1.0) and fig["iou_visible"] == pytest.approx(1.0)
    assert fig["depth_rmse"] == pytest.approx(0.0, abs=1e-9)


@pytest.mark.skipif(not REAL.is_dir(), reason=f"real fixtures not found at {REAL}")
def test_bench_real_prints_the_figures_of_the_shipped_network(tmp_path: Path) -> None:
    run = subprocess.run(
        [sys.executable, "-m", "layoutmvs.cli.main", "bench", "real", "--fixtures", str(REAL)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert run.returncode == 0, run.stderr
    out = json.loads(run.stdout)
    for fig in (out["lgtnet_demo"], out["zind_pair_1050"]):
        if fig is not None:
            assert 0.0 <= fig["iou_visible"] <= 1.0
    if out["zind_pair_1050"] is not None:
        assert len(out["zind_pair_1050"]["views"]) == 2
    with pytest.raises(FileNotFoundError, match="neither"):
        real_layout_figures(tmp_path)
    bad = subprocess.run(
        [sys.executable, "-m", "layoutmvs.cli.main", "bench", "real", "--fixtures", str(tmp_path / "nope")],
        capture_output=True,
        text=True,
    )
    assert bad.returncode == 2 and len(bad.stderr.strip().splitlines()) == 1


@pytest.mark.skipif(not (DEMO / "demo.json").is_file(), reason=f"real fixture lgtnet_demo not found at {DEMO}")
def test_line_prior_figures_alone_and_combined(tmp_path: Path) -> None:
    from layoutmvs.bench.real import line_prior_figures

    (tmp_path / "lgtnet_demo").symlink_to(DEMO, target_is_directory=True)  # one fixture: the other is None
    out = line_prior_figures(tmp_path)
    assert set(out) == {"alone", "combined"}
    for tag in ("alone", "combined"):
        fig = out[tag]["lgtnet_demo"]
        assert 0.0 <= fig["iou_visible"] <= 1.0 and 0.0 <= fig["iou_2d"] <= 1.0 and fig["depth_rmse"] >= 0.0
        assert out[tag]["zind_pair_1050"] is None
    # the prior alone on this photograph: measured 0.658 (the network alone 0.303; docs/training.md)
    assert out["alone"]["lgtnet_demo"]["iou_2d"] > 0.5
