"""layoutmvs.layout.draw: the overlay's pixels lie on the boundaries projected from the 3D room.

The truth is computed here, independently of the layout code: points sampled densely along each
wall's top and bottom edge of a known room are moved into the camera frame and projected with the
camera model (geometry.camera.project_points). The overlay only gets the layout's corners (no
per-column boundaries), so it must lift and re-project them itself.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from layoutmvs.geometry.camera import project_points
from layoutmvs.layout.draw import boundary_polylines, overlay_layout
from layoutmvs.layout.layout2d import Layout2D
from layoutmvs.layout.room_layout import room_to_layout2d

RED = np.array([255, 0, 0])


def _pose(x: float, y: float, z: float, yaw: float) -> np.ndarray:
    T = np.eye(4)
    T[:2, :2] = [[math.cos(yaw), -math.sin(yaw)], [math.sin(yaw), math.cos(yaw)]]
    T[:3, 3] = [x, y, z]
    return T


def _projected_edges(poly: np.ndarray, z: float, T: np.ndarray, H: int, W: int) -> np.ndarray:
    """``(M, 2)`` pixels of points sampled along the room's edges at height ``z`` (world)."""
    pts = []
    for i in range(len(poly)):
        a, b = poly[i], poly[(i + 1) % len(poly)]
        t = np.linspace(0, 1, 4000)[:, None]
        xy = a + t * (b - a)
        pts.append(np.c_[xy, np.full(len(xy), z)])
    X = np.concatenate(pts)
    Tcw = np.linalg.inv(T)
    Xc = X @ Tcw[:3, :3].T + Tcw[:3, 3]
    uv, _ = project_points(torch.from_numpy(Xc), H, W)
    return uv.numpy()


def _distance_to(points: np.ndarray, ref: np.ndarray, W: int) -> np.ndarray:
    """Per point the distance (px) to the nearest reference point, ``u`` wrapping around."""
    du = np.abs(points[:, None, 0] - ref[None, :, 0])
    du = np.minimum(du, W - du)
    dv = points[:, None, 1] - ref[None, :, 1]
    return np.sqrt(du**2 + dv**2).min(axis=1)


@pytest.mark.parametrize("scale", [1, 2])
def test_overlay_pixels_lie_on_the_projected_boundary(scale: int):
    H, W = 64, 128
    poly = np.array([[0.0, 0.0], [4.0, 0.0], [4.5, 3.0], [0.5, 3.5]])  # convex: every wall fully seen
    floor_z, ceiling_z = 0.0, 2.6
    T = _pose(2.0, 1.5, 1.4, 0.7)
    true = room_to_layout2d(poly, floor_z, ceiling_z, T, H, W)
    corners_only = Layout2D(true.corners, H, W, true.occluded)  # no boundaries: the overlay must derive them
    image = np.zeros((H * scale, W * scale, 3), np.uint8)
    out = overlay_layout(image, corners_only, corners=False)
    assert out.shape == image.shape
    rows, cols = np.nonzero((out == RED).all(axis=-1))
    assert len(rows) > W * scale  # both boundaries drawn
    drawn = np.c_[cols + 0.5, rows + 0.5] / scale  # pixel centres, in the layout's pixels
    edges = np.concatenate([_projected_edges(poly, z, T, H, W) for z in (floor_z, ceiling_z)])
    dist = _distance_to(drawn, edges, W) * scale  # in output pixels
    assert dist.max() <= 1.5, f"a drawn pixel lies {dist.max():.2f} px off the projected boundary"
    # and the whole boundary is drawn: every column has a red pixel near each projected edge row
    for z in (floor_z, ceiling_z):
        proj = _projected_edges(poly, z, T, H, W) * scale
        for j in range(0, W * scale, 3):
            near = proj[np.abs(proj[:, 0] - (j + 0.5)) < 0.5]
            red = rows[cols == j] + 0.5
            assert len(red) and np.abs(red[:, None] - near[None, :, 1]).min() <= 1.5, f"column {j}, z {z}"


def test_the_image_outside_the_lines_is_untouched():
    H, W = 32, 64
    T = _pose(1.0, 1.0, 1.2, 0.0)
    lay = room_to_layout2d(np.array([[0.0, 0.0], [3.0, 0.0], [3.0, 2.5], [0.0, 2.5]]), 0.0, 2.5, T, H, W)
    rng = np.random.default_rng(0)
    image = rng.integers(0, 200, (H, W, 3), dtype=np.uint8)  # never pure red
    out = overlay_layout(image, lay)
    changed = (out != image).any(axis=-1)
    assert 0 < changed.mean() < 0.25
    colours = np.array([RED, [255, 255, 0], [0, 255, 255]])  # boundaries, corner columns (visible, occluded)
    assert (out[changed][:, None, :] == colours[None]).all(axis=-1).any(axis=1).all()
    assert (out[changed] == [255, 255, 0]).all(axis=-1).any()


def test_polylines_are_cut_at_an_occluding_wall():
    """An L-shaped room seen from its short arm: the boundary jumps where a wall hides another; no line
    is drawn across the jump."""
    H, W = 64, 128
    poly = np.array([[0.0, 0.0], [6.0, 0.0], [6.0, 2.0], [2.0, 2.0], [2.0, 5.0], [0.0, 5.0]])
    lay = room_to_layout2d(poly, 0.0, 2.5, _pose(1.0, 4.0, 1.3, 0.3), H, W)
    assert lay.occluded.any()
    steps = np.abs(np.diff(lay.floor_boundary))
    assert steps.max() > 2 * np.sort(steps)[-2]  # one jump (the occluding wall's edge) stands out
    jump = 0.5 * steps.max()
    lines = boundary_polylines(lay, max_jump=jump)
    assert len(lines["floor"]) == 2  # cut at the jump
    for part in lines["floor"] + lines["ceiling"]:
        assert np.abs(np.diff(part[:, 1])).max(initial=0) <= jump
    assert sum(len(p) for p in lines["floor"]) == W  # one point per column, none lost
    assert len(boundary_polylines(lay, max_jump=2 * steps.max())["floor"]) == 1
