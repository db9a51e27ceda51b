"""The one browser check of the default run (a few seconds; skipped, saying why, when Chromium is absent):
a small report-style page (one picture, a wide room-solve-like table) and the 3D page of a 3-view room, in
headless Chromium at 1400 x 1000 (tests/report/browser.py): no console error, no picture missing, no table
wider than the window, and the 3D plot drawn over its whole frame (its WebGL canvas and SVG against the
``#view`` box the page records in ``<body data-drawn>``)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from browser import chromium, load_page
from support import MonoFused

from layoutmvs.cli.main import main

pytestmark = pytest.mark.skipif(
    chromium() is None, reason="Chromium is not installed (Debian: apt-get install chromium): browser check skipped"
)
W, H = 1400, 1000


def test_a_small_page_has_its_picture_no_error_and_fits_the_window(tmp_path: Path) -> None:
    from PIL import Image

    from layoutmvs.report.html import figure, page, section, table

    (tmp_path / "img").mkdir()
    Image.fromarray(np.full((40, 80, 3), 90, np.uint8)).save(tmp_path / "img" / "a.png")
    long = "; ".join(f"pano_{k:02d} E{k % 5}: 1.234 -> 1.250 (+0.016)" for k in range(30))
    rows = [[f"wall P{k}", "pano_01, pano_02", "pano_01", long, "1.000", "0.016", "pano_01 3.2"] for k in range(3)]
    body = figure("img/a.png", "a picture") + table(list("abcdefg"), rows, left=4)
    (tmp_path / "index.html").write_text(page("t", ["m"], [("s", "S")], [section("s", "S", body)]), encoding="utf-8")
    load = load_page(
        tmp_path / "index.html",
        width=W,
        height=H,
        full_page=False,
        evaluate={"wide": "document.documentElement.scrollWidth", "window": "window.innerWidth"},
    )
    assert load.errors == [], load.errors
    assert load.values["wide"] <= load.values["window"], load.values  # the table wraps or scrolls in its box
    (tmp_path / "img" / "a.png").unlink()  # the check notices a missing picture
    assert any("image not shown" in e for e in load_page(tmp_path / "index.html", width=W, full_page=False).errors)


def test_the_3d_plot_fills_its_frame(mono_fused: MonoFused, tmp_path: Path) -> None:
    _, _, fused = mono_fused(6)  # the session's seed-6 room (tests/conftest.py), read-only
    assert main(["view", str(fused), "--out", str(tmp_path / "page")]) == 0
    load = load_page(
        tmp_path / "page" / "index.html",
        width=W,
        height=H,
        full_page=False,
        evaluate={"drawn": "document.body.getAttribute('data-drawn')"},
    )
    assert load.errors == [], load.errors
    assert load.values["drawn"], "the page did not record what it drew"
    drawn = json.loads(load.values["drawn"])
    fx, fy, fw, fh = drawn["frame"]
    assert fw >= W - 60 and fy + fh <= H + 1 and fh >= 0.6 * H, drawn  # the frame fills the window below the header
    for part in ("svg", "canvas"):
        x, y, w, h = drawn[part]
        assert abs(x - fx) <= 2 and abs(x + w - (fx + fw)) <= 2, (part, drawn)  # as wide as its frame
        assert y >= fy - 1 and abs(y + h - (fy + fh)) <= 2 and h >= fh - 60, (part, drawn)  # down to its bottom
