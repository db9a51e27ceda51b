"""HorizonNet-style boundary / corner targets, checked against hand computations."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from layoutmvs.layout.layout2d import Layout2D
from layoutmvs.layout.room_layout import room_to_layout2d
from layoutmvs.layout.targets import boundary_to_rows, horizonnet_targets, rows_to_boundary

BOX = (0.0, 4.0, 0.0, 3.0)  # x_min, x_max, y_min, y_max
BOX_POLY = np.array([[0, 0], [4, 0], [4, 3], [0, 3]], dtype=float)
FLOOR_Z, CEIL_Z = 0.0, 2.8
CAM = (1.0, 1.2, 1.5)
YAW = 0.3


def box_pose() -> np.ndarray:
    T = np.eye(4)
    T[:2, :2] = [[math.cos(YAW), -math.sin(YAW)], [math.sin(YAW), math.cos(YAW)]]
    T[:3, 3] = CAM
    return T


def hand_box_latitudes(width: int) -> np.ndarray:
    """(2, W) ceiling/floor boundary latitudes of the box room, from DESIGN.md's formulas in plain numpy."""
    u = np.arange(width) + 0.5
    ang = np.pi * (1 - 2 * u / width) + YAW  # world azimuth of each column centre
    dx, dy = np.cos(ang), np.sin(ang)
    x0, x1, y0, y1 = BOX
    cx, cy, cz = CAM
    with np.errstate(divide="ignore"):
        tx = np.where(dx > 0, (x1 - cx) / dx, (x0 - cx) / dx)
        ty = np.where(dy > 0, (y1 - cy) / dy, (y0 - cy) / dy)
    r = np.minimum(np.where(np.isfinite(tx), tx, np.inf), np.where(np.isfinite(ty), ty, np.inf))
    return np.stack([np.arctan2(CEIL_Z - cz, r), np.arctan2(FLOOR_Z - cz, r)])


@pytest.mark.parametrize("height,width", [(32, None), (32, 128), (64, 48)])
def test_boundary_matches_hand_computation(height: int, width: int | None) -> None:
    lay = room_to_layout2d(BOX_POLY, FLOOR_Z, CEIL_Z, box_pose(), height, 2 * height)
    boundary, corner = horizonnet_targets(lay, width)
    W = 2 * height if width is None else width
    assert boundary.shape == (2, W) and boundary.dtype == np.float32
    assert corner.shape == (W,) and corner.dtype == np.float32
    np.testing.assert_allclose(boundary, hand_box_latitudes(W), atol=2e-6)
    assert (boundary[0] > 0).all() and (boundary[1] < 0).all()


def test_boundary_equals_true_room_boundaries_for_occluded_room() -> None:
    poly = np.array([[0, 0], [4, 0], [4, 2], [2, 2], [2, 4], [0, 4]], dtype=float)
    T = np.eye(4)
    T[:3, 3] = (3.5, 1.0, 1.5)
    lay = room_to_layout2d(poly, 0.0, 2.8, T, 32, 64)
    assert lay.occluded.any()
    boundary, corner = horizonnet_targets(lay)
    np.testing.assert_allclose(boundary_to_rows(boundary.astype(np.float64), 32)[0], lay.ceiling_boundary, atol=1e-4)
    np.testing.assert_allclose(boundary_to_rows(boundary.astype(np.float64), 32)[1], lay.floor_boundary, atol=1e-4)
    # corner target: nearest *visible* corner only (HorizonNet); with include_occluded all corners count
    cols = np.arange(64) + 0.5
    for include, us in ((False, lay.corners[~lay.occluded, 0]), (True, lay.corners[:, 0])):
        _, cor = horizonnet_targets(lay, include_occluded=include)
        d = np.array([min(min(abs(c - u), 64 - abs(c - u)) for u in us) for c in cols])
        np.testing.assert_allclose(cor, 0.96**d, rtol=1e-6)


def square_layout(us: list[float], height: int = 32) -> Layout2D:
    """A square room around the camera, corners at the given columns (latitudes +-45 deg)."""
    return Layout2D([[u, height / 4, 3 * height / 4] for u in us], height, 2 * height)


def test_corner_target_peaks_and_wraps() -> None:
    lay = square_layout([14.5, 30.5, 46.5, 62.5])
    _, corner = horizonnet_targets(lay)
    for j in (14, 30, 46, 62):
        assert corner[j] == pytest.approx(1.0)
    for k in range(1, 8):
        assert corner[14 + k] == pytest.approx(0.96**k, rel=1e-6)
        assert corner[14 - k] == pytest.approx(0.96**k, rel=1e-6)
    # across the seam: column 63 is 1 away from the corner at 62.5, columns 0, 1 are 2, 3 away
    assert corner[63] == pytest.approx(0.96, rel=1e-6)
    assert corner[0] == pytest.approx(0.96**2, rel=1e-6)
    assert corner[1] == pytest.approx(0.96**3, rel=1e-6)
    assert corner.max() == pytest.approx(1.0) and corner.min() > 0
    # another width rescales u: at 128 columns the corners sit at u = 29, 61, 93, 125 (between two columns)
    _, c2 = horizonnet_targets(lay, 128)
    assert c2[28] == pytest.approx(0.96**0.5, rel=1e-6) and c2[29] == pytest.approx(0.96**0.5, rel=1e-6)
    assert c2[124] == pytest.approx(0.96**0.5, rel=1e-6) and c2[125] == pytest.approx(0.96**0.5, rel=1e-6)
    assert c2[127] == pytest.approx(0.96**2.5, rel=1e-6) and c2[0] == pytest.approx(0.96**3.5, rel=1e-6)
    # another base
    _, c3 = horizonnet_targets(lay, p_base=0.5)
    assert c3[16] == pytest.approx(0.25)


def test_rows_boundary_round_trip() -> None:
    rows = np.array([[0.0, 8.0, 16.0], [16.0, 24.0, 32.0]])
    phi = rows_to_boundary(rows, 32)
    np.testing.assert_allclose(phi, [[math.pi / 2, math.pi / 4, 0.0], [0.0, -math.pi / 4, -math.pi / 2]])
    np.testing.assert_allclose(boundary_to_rows(phi, 32), rows)
    t = torch.tensor(rows, dtype=torch.float64)
    out = boundary_to_rows(rows_to_boundary(t, 32), 32)
    assert isinstance(out, torch.Tensor)
    torch.testing.assert_close(out, t)


def test_bad_inputs() -> None:
    lay = square_layout([14.5, 30.5, 46.5, 62.5])
    with pytest.raises(ValueError, match="width"):
        horizonnet_targets(lay, 63)
    with pytest.raises(ValueError, match="p_base"):
        horizonnet_targets(lay, p_base=1.5)
    bad = Layout2D([[u, 8, 12] for u in (14.5, 30.5, 46.5, 62.5)], 32, 64)  # floor rows above the horizon
    with pytest.raises(ValueError, match="horizon"):
        horizonnet_targets(bad)
    with pytest.raises(ValueError, match="height"):
        rows_to_boundary(np.zeros(3), 0)
