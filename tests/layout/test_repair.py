"""No view lost to a layout a network can emit (issue 22, item 1).

The held-out tour's lost view had a corner whose ``u`` fell exactly on a column centre at 256 x 512:
the ray through that vertex missed both walls by rounding, so the element map had a column with no
wall. ``wall_hits`` now lets a ray through a vertex hit an adjacent wall, and a layout whose corner
polygon still cannot be lifted is replaced by the star-shaped room through its corners
(``sanitize.star_layout``), which the report says (``repaired``).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from shapely.geometry import Point, Polygon

from layoutmvs.formats.layout_io import read_horizonnet_json
from layoutmvs.layout.layout2d import Layout2D
from layoutmvs.layout.lift import layout_to_room
from layoutmvs.layout.room_layout import column_directions, room_to_layout2d, wall_hits
from layoutmvs.layout.sanitize import LIFT_HEIGHTS, check_layout, sanitize_layout, star_layout

# The layout of the held-out tour's lost view (HorizonNet JSON of a network trained on real photographs).
LOST_VIEW = {
    "uv": [
        [0.27007216215133667, 0.3914226293563843], [0.27007216215133667, 0.6066242456436157],
        [0.4169921875, 0.41786545515060425], [0.4169921875, 0.5801814198493958],
        [0.4451020359992981, 0.40462344884872437], [0.4451020359992981, 0.5934234261512756],
        [0.4462890625, 0.40551313757896423], [0.4462890625, 0.5925337076187134],
        [0.546875, 0.3846026659011841], [0.546875, 0.6134442090988159],
        [0.5468792915344238, 0.3855200707912445], [0.5468792915344238, 0.6125268340110779],
        [0.5810546875, 0.38785022497177124], [0.5810546875, 0.6101966500282288],
        [0.9086861610412598, 0.20466288924217224], [0.9086861610412598, 0.7933840155601501],
    ]
}  # fmt: skip
ALL_HEIGHTS = (32, 64, 128, 256, 512)


def _lost_view(tmp_path: Path, height: int = 512) -> Layout2D:
    path = tmp_path / "lost.json"
    path.write_text(json.dumps(LOST_VIEW), encoding="utf-8")
    return read_horizonnet_json(path, height, 2 * height)[0]


def test_the_lost_view_reconstructs_at_every_working_size(tmp_path: Path) -> None:
    layout = _lost_view(tmp_path)
    clean, report = sanitize_layout(layout, check_heights=ALL_HEIGHTS)
    check_layout(clean, ALL_HEIGHTS)  # the element maps exist at 256 x 512, where the view was lost
    assert "repaired" not in report  # the rounding fix is enough: its walls are kept
    assert report["merged_corners"] == [[2, 3], [4, 5]]


def test_a_ray_through_a_vertex_hits_a_wall() -> None:
    # an independent square room, rays aimed exactly at each vertex (and at column centres on them)
    rng = np.random.default_rng(0)
    for _ in range(50):
        n = int(rng.integers(3, 9))
        ang = np.sort(rng.uniform(0, 2 * math.pi, n))
        ang = ang[np.concatenate([[True], np.diff(ang) > 0.05])]
        if len(ang) < 3 or np.max(np.diff(np.r_[ang, ang[0] + 2 * math.pi])) >= math.pi - 0.05:
            continue
        rad = rng.uniform(0.5, 5.0, len(ang))
        poly = np.stack([rad * np.cos(ang), rad * np.sin(ang)], 1)
        dirs = torch.as_tensor(poly / np.linalg.norm(poly, axis=1, keepdims=True))
        r, wall, _ = wall_hits(poly, [0.0, 0.0], dirs)
        assert bool((wall >= 0).all())
        np.testing.assert_allclose(r.numpy(), rad, rtol=1e-9)


def _star_polygon(angles: list[float], radii: list[float]) -> np.ndarray:
    ang = np.sort(np.mod(angles, 2 * math.pi))
    return np.stack([np.asarray(radii) * np.cos(ang), np.asarray(radii) * np.sin(ang)], 1)


@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    n=st.integers(3, 8),
    seed=st.integers(0, 2**31 - 1),
    snap=st.sampled_from(ALL_HEIGHTS),
)
def test_corners_on_column_centres_lift_at_every_size(n: int, seed: int, snap: int) -> None:
    # the class of the lost view: a star room whose corners sit exactly on column centres of one size
    rng = np.random.default_rng(seed)
    ang = np.sort(rng.uniform(0, 2 * math.pi, n))
    gaps = np.diff(np.r_[ang, ang[0] + 2 * math.pi])
    if gaps.max() >= 0.9 * math.pi or gaps.min() < 0.08:
        return
    poly = _star_polygon(list(ang), list(rng.uniform(1.0, 4.0, n)))
    lay = room_to_layout2d(poly, -1.0, 1.5, np.eye(4), 512, 1024)
    c = lay.corners.copy()
    step = 1024 / (2 * snap)
    c[:, 0] = (np.floor(c[:, 0] / step) + 0.5) * step  # on a column centre at snap x 2 snap
    snapped = Layout2D(c, 512, 1024, np.zeros(len(c), bool))
    clean, _ = sanitize_layout(snapped, check_heights=ALL_HEIGHTS)
    check_layout(clean, ALL_HEIGHTS)


def _network_layout(data: st.DataObject, heights: tuple[int, ...]) -> None:
    # what a network can emit: 3-12 corners anywhere in u (any order, any occlusion flags), ceiling rows
    # above the horizon and floor rows below it; sanitizing either gives a layout that lifts at every
    # working size or says, in one line, that fewer than 3 distinct corners are left
    n = data.draw(st.integers(3, 12))
    u = data.draw(st.lists(st.floats(0, 1023.99), min_size=n, max_size=n))
    vc = data.draw(st.lists(st.floats(20, 250), min_size=n, max_size=n))
    vf = data.draw(st.lists(st.floats(262, 490), min_size=n, max_size=n))
    occ = data.draw(st.lists(st.booleans(), min_size=n, max_size=n))
    layout = Layout2D(np.stack([u, vc, vf], 1), 512, 1024, np.asarray(occ))
    try:
        clean, report = sanitize_layout(layout, check_heights=heights)
    except ValueError as err:
        assert "fewer than 3 distinct corners" in str(err), str(err)
        return
    check_layout(clean, heights)
    assert report["changed"] or clean is layout


@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=st.data())
def test_any_network_layout_gives_a_usable_room(data: st.DataObject) -> None:
    _network_layout(data, (32, 64, 128))  # the element maps at 256 and 512 cost 0.3 s or more each


@pytest.mark.slow
@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=st.data())
def test_any_network_layout_gives_a_usable_room_at_every_size(data: st.DataObject) -> None:
    _network_layout(data, ALL_HEIGHTS)


def test_a_self_intersecting_layout_is_repaired_and_says_so() -> None:
    # corners whose lifted polygon crosses itself (a bow tie: the occlusion flags keep the order)
    poly = _star_polygon([0.3, 1.9, 3.4, 4.9], [2.0, 3.0, 2.5, 1.5])
    lay = room_to_layout2d(poly, -1.0, 1.4, np.eye(4), 256, 512)
    c = lay.corners[[0, 2, 1, 3]]
    bow = Layout2D(c, 256, 512, np.array([False, True, True, False]))
    with pytest.raises(ValueError):
        check_layout(bow, ALL_HEIGHTS)
    clean, report = sanitize_layout(bow, check_heights=ALL_HEIGHTS)
    check_layout(clean, ALL_HEIGHTS)
    rep = report["repaired"]
    assert rep["method"] == "star" and rep["corners_before"] == 4 and rep["corners_after"] == 4
    assert "cannot be lifted" in rep["reason"] or "not simple" in rep["reason"] or "camera" in rep["reason"]
    # the star room goes through the same corners: the same longitudes, no corner occluded
    np.testing.assert_allclose(np.sort(clean.corners[:, 0]), np.sort(lay.corners[:, 0]), atol=1e-6)
    assert not clean.occluded.any()


def test_the_star_layout_holds_the_camera_and_spans_wide_gaps() -> None:
    # three corners within a quarter turn: the other three quarters need extra corners to close the room
    poly = _star_polygon([0.1, 0.6, 1.2], [2.0, 2.2, 1.8])
    lay = room_to_layout2d(np.r_[poly, [[-2.0, 1.0], [-2.0, -2.0], [2.0, -2.0]]], -1.0, 1.4, np.eye(4), 256, 512)
    few = Layout2D(lay.corners[:3].copy(), 256, 512, np.zeros(3, bool))
    star = star_layout(few)
    assert star.num_corners > 3
    for h in LIFT_HEIGHTS:
        room = layout_to_room(star.resized(h), 1.0)
        assert Polygon(room.polygon_xy).is_valid and Polygon(room.polygon_xy).contains(Point(0, 0))
    # every column sees a wall
    room = layout_to_room(star, 1.0)
    _, wall, _ = wall_hits(room.polygon_xy, [0, 0], column_directions(512, 0.0))
    assert bool((wall >= 0).all())
