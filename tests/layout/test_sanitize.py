"""``layoutmvs.layout.sanitize``: messy 2D layouts from other tools made usable, clean ones untouched."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from layoutmvs.formats.layout_io import layout_from_corner_pairs
from layoutmvs.layout.elements import batch_elements
from layoutmvs.layout.layout2d import Layout2D
from layoutmvs.layout.lift import layout_to_room
from layoutmvs.layout.sanitize import MERGE_FRAC, sanitize_layout
from layoutmvs.methods.record_builder import layout_to_json
from layoutmvs.synthetic.generate import GeneratorConfig, generate_scene

HEIGHTS = (64, 128, 256, 512)
FURNISHED = GeneratorConfig(preset="furnished", height=128, views_min=3, views_max=3)
# seeds 5 and 8 hold walls seen nearly edge-on (corners 0.26 % of the width apart in u) and occluded corners
SEEDS = (0, 5, 8)


@pytest.fixture(scope="module")
def true_layouts() -> list[Layout2D]:
    return [p.layout for s in SEEDS for p in generate_scene(s, 0, FURNISHED).panoramas]


def _box(height: int = 512) -> Layout2D:
    """A 4 x 6 m room, camera 1.5 m above the floor and 1.1 m below the ceiling, off-centre."""
    xy = np.array([[2.5, 1.5], [-1.5, 2.5], [-1.5, -1.5], [2.5, -3.5]])[::-1]  # clockwise seen from above
    W = 2 * height
    theta = np.arctan2(xy[:, 1], xy[:, 0])
    r = np.linalg.norm(xy, axis=1)
    u = np.mod(W * (1 - theta / np.pi) / 2, W)
    vf = height * (0.5 + np.arctan2(1.5, r) / np.pi)
    vc = height * (0.5 - np.arctan2(1.1, r) / np.pi)
    c = np.stack([u, vc, vf], axis=1)
    c = np.roll(c, -int(np.argmin(u)), axis=0)
    return Layout2D(c, height, W)


def _guarantee(layout: Layout2D, input_height: int) -> None:
    assert layout.num_corners >= 3
    layout_to_room(layout, 1.0)
    for h in (*HEIGHTS, input_height):
        small = layout.resized(h)
        layout_to_room(small, 1.0)
        assert bool(batch_elements([small], h)["valid"].any())
    u = layout.corners[:, 0]
    assert u.min() == u[0] and (u >= 0).all() and (u < layout.width).all()
    H = layout.height
    assert (layout.corners[:, 1] > 0).all() and (layout.corners[:, 1] < H / 2).all()
    assert (layout.corners[:, 2] > H / 2).all() and (layout.corners[:, 2] < H).all()


def _json_bytes(layout: Layout2D) -> bytes:
    return json.dumps(layout_to_json(layout)).encode()


# ------------------------------------------------------------------------------------------- unit cases


def test_near_duplicate_corners_measured_failure() -> None:
    """Two corners 0.0001 apart in normalised u (what a real tour had): merged, valid at every height.

    The tour's failure at the working size did not reproduce with this lifting code (the layout below,
    and some 3,000 fuzzed variants, also lift at 128 x 256 before sanitizing), so only the repair is
    asserted, not the failure.
    """
    box = _box(512)
    c = box.corners.copy()
    dup = c[1].copy()
    dup[0] += 0.0001 * box.width
    dup[1:] += [0.3, -0.2]
    messy = Layout2D(np.insert(c, 2, dup, axis=0), 512, 1024)
    layout_to_room(messy, 1.0)  # passes the up-front check at full size
    out, rep = sanitize_layout(messy)
    assert rep["changed"] and rep["merged_corners"] == [[1, 2]] and not rep["reordered"]
    assert out.num_corners == 4
    np.testing.assert_allclose(out.corners[1, 0], c[1, 0] + 0.00005 * box.width)
    np.testing.assert_allclose(out.corners[[0, 2, 3]], c[[0, 2, 3]])
    _guarantee(out, 512)
    assert bool(batch_elements([out.resized(128)], 128)["valid"].any())
    json.dumps(rep, allow_nan=False)


def test_clean_layout_unchanged() -> None:
    box = _box(512)
    out, rep = sanitize_layout(box)
    assert out is box and rep["changed"] is False
    assert rep == {
        "merged_corners": [],
        "dropped_walls": [],
        "reordered": False,
        "wrapped_u": 0,
        "swapped_rows": 0,
        "clamped_v": 0,
        "changed": False,
    }


def test_true_synthetic_layouts_unchanged(true_layouts: list[Layout2D]) -> None:
    assert any(lay.occluded.any() for lay in true_layouts)
    for lay in true_layouts:
        before = _json_bytes(lay)
        out, rep = sanitize_layout(lay)
        assert rep["changed"] is False, rep
        assert _json_bytes(out) == before
        np.testing.assert_array_equal(out.corners, lay.corners)


def test_reversed_and_rotated_order() -> None:
    box = _box(256)
    messy = Layout2D(np.roll(box.corners[::-1], 2, axis=0), 256, 512)
    out, rep = sanitize_layout(messy)
    assert rep["reordered"] and rep["changed"] and not rep["merged_corners"]
    np.testing.assert_array_equal(out.corners, box.corners)


def test_shuffled_order_sorted_by_u() -> None:
    box = _box(256)
    messy = Layout2D(box.corners[[0, 2, 1, 3]], 256, 512)
    out, rep = sanitize_layout(messy)
    assert rep["reordered"]
    np.testing.assert_array_equal(out.corners, box.corners)


def test_exact_duplicate_corners() -> None:
    box = _box(256)
    messy = Layout2D(np.repeat(box.corners, [1, 2, 1, 3], axis=0), 256, 512)
    out, rep = sanitize_layout(messy)
    assert rep["merged_corners"] == [[1, 2], [4, 5, 6]]
    np.testing.assert_array_equal(out.corners, box.corners)


def test_duplicate_across_the_seam() -> None:
    box = _box(256)
    c = box.corners.copy()
    c[:, 0] = c[:, 0] - c[0, 0] + 0.1  # corner 0 just right of u = 0
    dup = c[0].copy()
    dup[0] = box.width - 0.1  # 0.2 px away, across the seam
    messy = Layout2D(np.vstack([c, dup[None]]), 256, 512)
    out, rep = sanitize_layout(messy)
    assert rep["merged_corners"] == [[0, 4]] and out.num_corners == 4
    assert out.corners[0, 0] == pytest.approx(0.0, abs=1e-9) or out.corners[-1, 0] > box.width - 1
    _guarantee(out, 256)


def test_zero_length_wall_dropped() -> None:
    """A wall wider than the merge tolerance in u but short in 3D (a few % of the room at this fraction)."""
    box = _box(512)
    c = box.corners.copy()
    mid = c[1].copy()
    mid[0] += 0.0051 * box.width
    mid[2] = c[1, 2]
    messy = Layout2D(np.insert(c, 2, mid, axis=0), 512, 1024)
    out, rep = sanitize_layout(messy, min_wall_frac=0.2)
    assert rep["dropped_walls"] and out.num_corners == 4
    _guarantee(out, 512)


def test_near_pole_and_horizon_rows_clamped() -> None:
    box = _box(128)
    c = box.corners.copy()
    c[0, 1] = 0.0  # ceiling on the pole
    c[1, 2] = 128.0  # floor on the other pole
    c[2, 1] = 64.0  # ceiling on the horizon (its corner's ceiling height is then ignored by the median)
    out, rep = sanitize_layout(Layout2D(c, 128, 256))
    assert rep["clamped_v"] == 3 and rep["changed"]
    _guarantee(out, 128)


def test_swapped_rows_and_wrapped_u() -> None:
    box = _box(128)
    c = box.corners.copy()
    c[1, 1:] = c[1, 2:0:-1]
    c[2, 0] += 256.0
    out, rep = sanitize_layout(Layout2D(c, 128, 256))
    assert rep["swapped_rows"] == 1 and rep["wrapped_u"] == 1
    np.testing.assert_allclose(out.corners, box.corners)


@pytest.mark.parametrize(
    "corners, match",
    [
        ([[10.0, 20.0, 90.0], [10.2, 21.0, 90.3], [10.4, 20.0, 90.0]], "fewer than 3 distinct corners"),
        ([[10.0, 20.0, 60.0], [90.0, 20.0, 90.0], [180.0, 20.0, 90.0]], "corner 0: expected ceiling row"),
    ],
)
def test_errors_one_line(corners, match: str) -> None:
    with pytest.raises(ValueError, match=match) as e:
        sanitize_layout(Layout2D(np.array(corners), 128, 256))
    assert "\n" not in str(e.value)


def test_occluded_visible_pair_keeps_the_visible_corner() -> None:
    box = _box(256)
    c = box.corners.copy()
    dup = c[2].copy()
    dup[0] += 0.5
    dup[2] += 0.5
    messy = Layout2D(np.insert(c, 3, dup, axis=0), 256, 512, occluded=np.array([0, 0, 0, 1, 0], bool))
    out, rep = sanitize_layout(messy)
    assert rep["merged_corners"] == [[2, 3]] and not out.occluded.any()
    np.testing.assert_array_equal(out.corners, box.corners)


def test_corner_pairs_then_sanitize() -> None:
    """What a file gives: ``layout_from_corner_pairs`` accepts near-duplicates, sanitizing removes them."""
    box = _box(512)
    c = np.insert(box.corners, 1, box.corners[0] + [0.05, 0.0, 0.0], axis=0)
    c = c[::-1]  # the file goes the other way round
    pts = np.stack([c[:, [0, 1]], c[:, [0, 2]]], axis=1).reshape(-1, 2)
    lay, _ = layout_from_corner_pairs(pts, 512, 1024)
    out, rep = sanitize_layout(lay)
    assert out.num_corners == 4 and rep["merged_corners"]
    _guarantee(out, 512)


# ------------------------------------------------------------------------------------------------- fuzz


@st.composite
def messy_layouts(draw) -> Layout2D:
    height = draw(st.sampled_from([64, 96, 128, 250]))
    base = _box(height)
    c = base.corners.copy()
    W = 2 * height
    for _ in range(draw(st.integers(0, 3))):  # near-duplicates
        i = draw(st.integers(0, len(c) - 1))
        d = c[i].copy()
        d[0] += draw(st.floats(-1.5, 1.5)) * MERGE_FRAC * W
        d[1:] += [draw(st.floats(-2, 2)), draw(st.floats(-2, 2))]
        c = np.insert(c, i + 1, d, axis=0)
    c = c + np.array([[draw(st.floats(-1, 1)) * 0.01 * W, 0.0, 0.0] for _ in range(len(c))])  # jitter
    if draw(st.booleans()):
        c = c[::-1]
    c = np.roll(c, draw(st.integers(0, len(c) - 1)), axis=0)
    if draw(st.booleans()):  # rows on or near the poles
        i = draw(st.integers(0, len(c) - 1))
        c[i, 1] = draw(st.floats(0.0, 0.002)) * height
        c[i, 2] = height - draw(st.floats(0.0, 0.002)) * height
    if draw(st.booleans()):  # u outside [0, W)
        c[draw(st.integers(0, len(c) - 1)), 0] += draw(st.sampled_from([-W, W]))
    return Layout2D(c, height, W)


@settings(max_examples=50, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])
@given(messy_layouts())
def test_fuzz_sanitized_or_clear_error(layout: Layout2D) -> None:
    try:
        out, rep = sanitize_layout(layout)
    except ValueError as e:
        msg = str(e)
        assert msg.startswith("layout: ") and "\n" not in msg
        return
    json.dumps(rep, allow_nan=False)
    _guarantee(out, layout.height)
