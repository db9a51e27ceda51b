"""Tests of the PF step (robust fixed-orientation plane fit per layout element) of the MVSNet + PF baseline.

The ranges come from an analytic box room computed here with numpy alone: DESIGN.md's pixel -> bearing
formula written out again and a ray / plane test against the room's six planes (the nearest plane in
front of the ray wins), so neither the layout code nor the geometry module produces the ground truth.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from layoutmvs.models.plane_fit import plane_fit_elements

H, W = 48, 96


def bearings_np(h: int, w: int) -> np.ndarray:
    """(h, w, 3) unit bearings of the pixel centres (DESIGN.md: theta = pi (1 - 2u/W), phi = pi (1/2 - v/H))."""
    u = np.arange(w) + 0.5
    v = np.arange(h) + 0.5
    theta = np.pi * (1 - 2 * u[None, :] / w)
    phi = np.pi * (0.5 - v[:, None] / h)
    return np.stack(np.broadcast_arrays(np.cos(phi) * np.cos(theta), np.cos(phi) * np.sin(theta), np.sin(phi)), -1)


def box_room(yaw: float, ceiling: float, floor: float, walls: tuple[float, float, float, float], h: int = H):
    """Planes (6, 4) in the camera frame (0 ceiling, 1 floor, 2..5 walls), range (h, 2h) and index (h, 2h)."""
    normals = [[0.0, 0.0, 1.0], [0.0, 0.0, -1.0]]
    for k in range(4):
        a = yaw + k * math.pi / 2
        normals.append([math.cos(a), math.sin(a), 0.0])
    planes = np.concatenate([np.array(normals), np.array([ceiling, floor, *walls])[:, None]], axis=1)
    b = bearings_np(h, 2 * h)
    cos = b @ planes[:, :3].T  # (h, w, 6)
    with np.errstate(divide="ignore"):
        ranges = np.where(cos > 1e-9, planes[:, 3] / np.where(cos > 1e-9, cos, 1.0), np.inf)
    index = ranges.argmin(-1)
    return planes, ranges.min(-1), index


def as_batch(planes, rng, index, dtype=torch.float64):
    return (
        torch.as_tensor(rng, dtype=dtype)[None],
        torch.as_tensor(planes[:, :3], dtype=dtype)[None],
        torch.as_tensor(index, dtype=torch.int64)[None],
    )


ROOM = dict(yaw=0.3, ceiling=1.25, floor=1.55, walls=(2.1, 1.3, 3.2, 0.9))


def test_exact_room_recovers_every_plane(dtype):
    planes, rng, index = box_room(**ROOM)
    out = plane_fit_elements(*as_batch(planes, rng, index, dtype))
    assert out["distance"].dtype == dtype
    assert out["measured"].all()
    rel = (out["distance"][0].double().numpy() - planes[:, 3]) / planes[:, 3]
    assert np.abs(rel).max() < (1e-9 if dtype == torch.float64 else 5e-5)  # float32: scatter sums
    assert torch.allclose(out["inlier_fraction"], torch.ones_like(out["inlier_fraction"]))


def test_furniture_and_noise_are_rejected():
    planes, rng, index = box_room(**ROOM)
    gen = np.random.default_rng(7)
    rng = rng * (1 + 0.002 * gen.standard_normal(rng.shape))  # 0.2% range noise everywhere
    wall = np.flatnonzero(index.reshape(-1) == 2)
    bad = gen.choice(wall, size=int(0.3 * wall.size), replace=False)
    flat = rng.reshape(-1).copy()
    flat[bad] = flat[bad] * gen.uniform(0.3, 0.85, size=bad.size) * (1 + 0.02 * gen.standard_normal(bad.size))
    rng = flat.reshape(rng.shape)
    out = plane_fit_elements(*as_batch(planes, rng, index))
    rel = (out["distance"][0].numpy() - planes[:, 3]) / planes[:, 3]
    assert np.abs(rel).max() < 1e-3, rel
    frac = out["inlier_fraction"][0].numpy()
    assert abs(frac[2] - 0.7) < 0.02  # the furniture pixels are the outliers
    assert (np.delete(frac, 2) > 0.98).all()
    # a plain mean of the votes would be far off: the robust fit is what makes it work
    b = bearings_np(H, W).reshape(-1, 3)
    votes = rng.reshape(-1)[wall] * (b[wall] @ planes[2, :3])
    assert abs(votes.mean() / planes[2, 3] - 1) > 0.05


def test_pixel_weight_removes_votes():
    planes, rng, index = box_room(**ROOM)
    flat = rng.reshape(-1).copy()
    wall = np.flatnonzero(index.reshape(-1) == 3)
    flat[wall[::2]] *= 0.5  # half the wall is wrong ...
    weight = np.ones_like(flat)
    weight[wall[::2]] = 0.0  # ... and weighted out
    r, n, i = as_batch(planes, flat.reshape(rng.shape), index)
    out = plane_fit_elements(r, n, i, pixel_weight=torch.as_tensor(weight.reshape(rng.shape))[None])
    assert torch.allclose(out["distance"][0], torch.as_tensor(planes[:, 3]), rtol=1e-9)
    assert out["inlier_fraction"][0, 3] == pytest.approx(1.0)


def test_too_few_pixels_and_invalid_votes():
    planes, rng, index = box_room(**ROOM)
    index = index.copy()
    rng = rng.copy()
    # element 6: a padding-like element with 5 pixels (fewer than min_pixels = 10); element 7 none
    index[0, :5] = 6
    # element 5 (a wall) keeps its pixels but only 3 valid ranges
    wall = np.flatnonzero(index.reshape(-1) == 5)
    flat = rng.reshape(-1)
    flat[wall[3:]] = np.where(np.arange(wall.size - 3) % 2, 0.0, np.nan)
    normals = np.concatenate([planes[:, :3], [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]])
    out = plane_fit_elements(
        torch.as_tensor(flat.reshape(rng.shape))[None],
        torch.as_tensor(normals)[None],
        torch.as_tensor(index)[None],
    )
    assert out["measured"][0].tolist() == [True, True, True, True, True, False, False, False]
    assert torch.isnan(out["distance"][0, 5:]).all()
    assert (out["inlier_fraction"][0, 5:] == 0).all()
    assert torch.isfinite(out["distance"][0, :5]).all()


def test_batch_consistency():
    p1, r1, i1 = box_room(**ROOM)
    p2, r2, i2 = box_room(yaw=-1.1, ceiling=1.6, floor=1.2, walls=(0.7, 2.5, 1.9, 4.0))
    r2 = r2 * np.where(np.arange(r2.size).reshape(r2.shape) % 3 == 0, 0.6, 1.0)  # outliers in view 2
    a = plane_fit_elements(*as_batch(p1, r1, i1))
    b = plane_fit_elements(*as_batch(p2, r2, i2))
    rng = torch.as_tensor(np.stack([r1, r2]))
    normals = torch.as_tensor(np.stack([p1[:, :3], p2[:, :3]]))
    index = torch.as_tensor(np.stack([i1, i2]))
    both = plane_fit_elements(rng, normals, index)
    for key in ("distance", "inlier_fraction", "measured"):
        assert torch.equal(both[key], torch.cat([a[key], b[key]])), key
    assert torch.allclose(both["distance"][1], torch.as_tensor(p2[:, 3]), rtol=1e-9)


def test_bad_inputs_name_the_argument():
    planes, rng, index = box_room(**ROOM)
    r, n, i = as_batch(planes, rng, index)
    with pytest.raises(ValueError, match="pixel_range"):
        plane_fit_elements(r[0], n, i)
    with pytest.raises(ValueError, match="pixel_range"):
        plane_fit_elements(r[..., :-1], n, i[..., :-1])  # not 2:1
    with pytest.raises(ValueError, match="element_index"):
        plane_fit_elements(r, n, i[..., :-2, :])
    with pytest.raises(ValueError, match="element_normals"):
        plane_fit_elements(r, n[..., :2], i)
    with pytest.raises(ValueError, match="element_normals"):
        plane_fit_elements(r, 2 * n, i)
    with pytest.raises(ValueError, match="pixel_weight"):
        plane_fit_elements(r, n, i, pixel_weight=r[:, :-1])
    with pytest.raises(TypeError, match="element_index"):
        plane_fit_elements(r, n, i.double())
    with pytest.raises(ValueError, match="tol"):
        plane_fit_elements(r, n, i, tol=0.0)
