"""Room -> per-view 2D layout, element planes, element index and layout range (checked independently)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from shapely.geometry import LineString, Polygon

from layoutmvs.geometry import project_points
from layoutmvs.layout.room_layout import (
    layout_wall_order,
    room_element_planes,
    room_layout_range,
    room_to_layout2d,
)

RECT = np.array([[0, 0], [4, 0], [4, 3], [0, 3]], dtype=float)
L_ROOM = np.array([[0, 0], [4, 0], [4, 2], [2, 2], [2, 4], [0, 4]], dtype=float)
SKEW = np.array([[0, 0], [5, 0.6], [4.2, 3.5], [1.5, 4.1], [-0.8, 2.0]], dtype=float)


def pose(yaw: float, c: tuple[float, float, float]) -> np.ndarray:
    T = np.eye(4)
    T[:2, :2] = [[math.cos(yaw), -math.sin(yaw)], [math.sin(yaw), math.cos(yaw)]]
    T[:3, 3] = c
    return T


CASES = [
    (RECT, 0.0, 2.8, pose(0.3, (1.0, 1.2, 1.5))),
    (L_ROOM, 0.0, 2.6, pose(-2.0, (3.5, 1.0, 1.1))),
    (L_ROOM, 0.2, 3.1, pose(1.0, (0.8, 3.1, 1.7))),
    (SKEW, 0.0, 3.0, pose(2.5, (2.0, 2.0, 1.3))),
]


def world_bearings(T: np.ndarray, H: int) -> np.ndarray:
    """(H, W, 3) world ray directions of pixel centres, straight from DESIGN.md's formulas."""
    W = 2 * H
    u = np.arange(W) + 0.5
    v = np.arange(H) + 0.5
    theta = np.pi * (1 - 2 * u / W)[None, :]
    phi = np.pi * (0.5 - v / H)[:, None]
    b = np.stack(np.broadcast_arrays(np.cos(phi) * np.cos(theta), np.cos(phi) * np.sin(theta), np.sin(phi)), -1)
    return b @ T[:3, :3].T


def reference_layout_range(poly: np.ndarray, fz: float, cz: float, T: np.ndarray, H: int) -> np.ndarray:
    """Per-pixel 3D ray intersection with every wall rectangle, the floor and the ceiling (numpy)."""
    b = world_bearings(T, H)
    c = T[:3, 3]
    best = np.full(b.shape[:2], np.inf)
    for k in range(len(poly)):
        a, e = poly[k], poly[(k + 1) % len(poly)] - poly[k]
        n = np.array([e[1], -e[0], 0.0])
        denom = b @ n
        with np.errstate(divide="ignore", invalid="ignore"):
            t = ((np.array([a[0], a[1], 0.0]) - c) @ n) / denom
        p = c + t[..., None] * b
        s = ((p[..., :2] - a) @ e) / (e @ e)
        ok = (t > 0) & (s >= 0) & (s <= 1) & (p[..., 2] >= fz) & (p[..., 2] <= cz)
        best = np.where(ok & (t < best), t, best)
    with np.errstate(divide="ignore", invalid="ignore"):
        tf = (fz - c[2]) / b[..., 2]
        tc = (cz - c[2]) / b[..., 2]
    for t in (tf, tc):
        best = np.where((t > 0) & (t < best), t, best)
    return best


@pytest.mark.parametrize("case", range(len(CASES)))
def test_layout_range_matches_reference(case: int) -> None:
    poly, fz, cz, T = CASES[case]
    H = 48
    rng, elem = room_layout_range(poly, fz, cz, T, H, 2 * H)
    ref = reference_layout_range(poly, fz, cz, T, H)
    assert rng.shape == (H, 2 * H) and elem.shape == (H, 2 * H)
    assert np.isfinite(ref).all()
    np.testing.assert_allclose(rng.numpy(), ref, rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize("case", range(len(CASES)))
def test_element_points_lie_on_their_planes(case: int) -> None:
    poly, fz, cz, T = CASES[case]
    H = 40
    rng, elem = room_layout_range(poly, fz, cz, T, H, 2 * H)
    planes = room_element_planes(poly, fz, cz, T)
    assert planes.shape == (len(poly) + 2, 4)
    assert (planes[:, 3] > 0).all()
    np.testing.assert_allclose(np.linalg.norm(planes[:, :3], axis=1), 1.0)
    np.testing.assert_allclose(planes[0], [0, 0, 1, cz - T[2, 3]])
    np.testing.assert_allclose(planes[1], [0, 0, -1, T[2, 3] - fz])
    b_cam = world_bearings(T, H) @ T[:3, :3]  # back to the camera frame
    X = b_cam * rng.numpy()[..., None]
    e = elem.numpy()
    resid = (X * planes[e, :3]).sum(-1) - planes[e, 3]
    assert np.abs(resid).max() < 1e-9
    # every wall plane holds both of its corners (wall i runs from layout corner i to i + 1)
    order = layout_wall_order(poly, T)
    Tinv = np.linalg.inv(T)
    for i in range(len(poly)):
        for vtx in (order[i], order[(i + 1) % len(poly)]):
            for z in (fz, cz):
                p = Tinv[:3, :3] @ np.array([*poly[vtx], z]) + Tinv[:3, 3]
                assert abs(planes[2 + i, :3] @ p - planes[2 + i, 3]) < 1e-9


def _visible(poly: np.ndarray, c: np.ndarray, q: np.ndarray) -> bool:
    """Shapely: the segment from the camera to just short of corner q stays inside the room."""
    end = q + (c - q) * (1e-6 / np.linalg.norm(c - q))
    return Polygon(poly).buffer(1e-9).contains(LineString([c, end]))


@pytest.mark.parametrize("case", range(len(CASES)))
def test_layout2d_corners_and_boundaries(case: int) -> None:
    poly, fz, cz, T = CASES[case]
    H = 64
    W = 2 * H
    lay = room_to_layout2d(poly, fz, cz, T, H, W)
    _, elem = room_layout_range(poly, fz, cz, T, H, W)
    e = elem.numpy()
    n = len(poly)
    assert lay.corners.shape == (n, 3)
    # corners are the projections of the 3D corners (geometry module), in clockwise order from smallest u
    Tinv = torch.as_tensor(np.linalg.inv(T))
    order = layout_wall_order(poly, T)
    pts = torch.as_tensor([[*poly[k], z] for k in order for z in (cz, fz)], dtype=torch.float64)
    uv, _ = project_points(pts @ Tinv[:3, :3].T + Tinv[:3, 3], H, W)
    uv = uv.numpy().reshape(n, 2, 2)
    np.testing.assert_allclose(lay.corners[:, 0], uv[:, 0, 0], atol=1e-9)
    np.testing.assert_allclose(lay.corners[:, 1], uv[:, 0, 1], atol=1e-9)
    np.testing.assert_allclose(lay.corners[:, 2], uv[:, 1, 1], atol=1e-9)
    assert np.argmin(lay.corners[:, 0]) == 0
    signed = np.sum(poly[:, 0] * np.roll(poly[:, 1], -1) - np.roll(poly[:, 0], -1) * poly[:, 1])
    ordered = poly[order]
    assert np.sum(ordered[:, 0] * np.roll(ordered[:, 1], -1) - np.roll(ordered[:, 0], -1) * ordered[:, 1]) < 0 < signed
    # occlusion flags against shapely visibility
    c = T[:2, 3]
    expect = np.array([not _visible(poly, c, poly[k]) for k in order])
    np.testing.assert_array_equal(lay.occluded, expect)
    # the element index at the horizon changes exactly at the columns of visible corners
    row = e[H // 2]
    changes = set(np.flatnonzero(row != np.roll(row, -1)).tolist())
    corner_cols = {
        int(np.floor(u - 0.5)) % W for u, occ in zip(lay.corners[:, 0], lay.occluded, strict=True) if not occ
    }
    assert changes == corner_cols
    # per-column boundaries: ceiling above, floor below
    v = np.arange(H)[:, None] + 0.5
    np.testing.assert_array_equal(e == 0, v < lay.ceiling_boundary[None, :])
    np.testing.assert_array_equal(e == 1, v > lay.floor_boundary[None, :])
    # at a visible corner the boundary on one side at least (both unless a nearer wall ends there) passes
    # through (v_ceiling, v_floor), within the boundary's slope over half a pixel
    for u, vc, vf in lay.corners[~lay.occluded]:
        js = [int(np.floor(u - 0.5)) % W, int(np.floor(u + 0.5)) % W]
        assert min(abs(lay.ceiling_boundary[j] - vc) + abs(lay.floor_boundary[j] - vf) for j in js) < 1.0


def test_l_room_occlusion_known() -> None:
    T = pose(0.0, (3.5, 1.0, 1.5))
    lay = room_to_layout2d(L_ROOM, 0, 2.8, T, 32, 64)
    order = layout_wall_order(L_ROOM, T)
    hidden = {tuple(L_ROOM[k]) for k, occ in zip(order, lay.occluded, strict=True) if occ}
    assert hidden == {(0.0, 4.0), (2.0, 4.0)}


def test_bad_inputs() -> None:
    T = pose(0.0, (1.0, 1.0, 1.5))
    tilted = T.copy()
    tilted[:3, :3] = [[1, 0, 0], [0, math.cos(0.1), -math.sin(0.1)], [0, math.sin(0.1), math.cos(0.1)]]
    with pytest.raises(ValueError, match="gravity"):
        room_layout_range(RECT, 0, 2.8, tilted, 16, 32)
    with pytest.raises(ValueError, match="counter-clockwise"):
        room_layout_range(RECT[::-1], 0, 2.8, T, 16, 32)
    with pytest.raises(ValueError, match="inside"):
        room_layout_range(RECT, 0, 2.8, pose(0.0, (9.0, 1.0, 1.5)), 16, 32)
    with pytest.raises(ValueError, match="inside"):
        room_to_layout2d(RECT, 0, 2.8, pose(0.0, (9.0, 1.0, 1.5)), 16, 32)
    with pytest.raises(ValueError, match="between floor"):
        room_element_planes(RECT, 0, 2.8, pose(0.0, (1.0, 1.0, 3.0)))
    with pytest.raises(ValueError):
        room_to_layout2d(RECT, 0, 2.8, T, 16, 30)
