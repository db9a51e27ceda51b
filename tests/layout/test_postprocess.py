"""Network output -> 2D layout post-processing (checked against ground-truth layouts of hand-made rooms)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from shapely.geometry import Point, Polygon

from layoutmvs.layout.layout2d import Layout2D
from layoutmvs.layout.postprocess import find_corner_peaks, postprocess
from layoutmvs.layout.room_layout import room_to_layout2d

H, W = 256, 512
FLOOR_Z, CEIL_Z, CAM_Z = 0.0, 2.8, 1.5
BOX = np.array([[0, 0], [4, 0], [4, 3], [0, 3]], dtype=float)
L_ROOM = np.array([[0, 0], [4, 0], [4, 2], [2, 2], [2, 4], [0, 4]], dtype=float)
PENTAGON = np.array([[0, 0], [5, 0.6], [4.2, 3.5], [1.5, 4.1], [-0.8, 2.0]], dtype=float)


def pose(yaw: float, xy: tuple[float, float]) -> np.ndarray:
    T = np.eye(4)
    T[:2, :2] = [[math.cos(yaw), -math.sin(yaw)], [math.sin(yaw), math.cos(yaw)]]
    T[:3, 3] = (*xy, CAM_Z)
    return T


# the L camera stands in the square shared by both arms, so it sees every corner
ROOMS = {
    "box": (BOX, pose(0.3, (1.2, 1.0))),
    "L": (L_ROOM, pose(0.3, (1.2, 1.3))),
    "pentagon": (PENTAGON, pose(2.5, (2.0, 2.0))),
}


def gt_layout(name: str, height: int = H, yaw: float | None = None) -> Layout2D:
    poly, T = ROOMS[name]
    if yaw is not None:
        T = pose(yaw, tuple(T[:2, 3]))
    return room_to_layout2d(poly, FLOOR_Z, CEIL_Z, T, height, 2 * height)


def perfect_output(layout: Layout2D) -> tuple[np.ndarray, np.ndarray]:
    """(2, W) boundary latitudes and (W,) corner probabilities 0.96 ** (column distance to the nearest corner)."""
    h, w = layout.height, layout.width
    boundary = np.pi * (0.5 - np.stack([layout.ceiling_boundary, layout.floor_boundary]) / h)
    u = np.arange(w) + 0.5
    d = np.abs(u[:, None] - layout.corners[None, :, 0])
    d = np.minimum(d, w - d).min(axis=1)
    return boundary, 0.96**d


def corner_error(pred: Layout2D, gt: Layout2D) -> float:
    """Largest |du| (circular) / |dv| in pixels between corresponding corners (same count and order)."""
    assert pred.num_corners == gt.num_corners, (pred.corners, gt.corners)
    du = np.abs(pred.corners[:, 0] - gt.corners[:, 0])
    du = np.minimum(du, pred.width - du)
    dv = np.abs(pred.corners[:, 1:] - gt.corners[:, 1:])
    return float(max(du.max(), dv.max()))


def lifted_floor(layout: Layout2D) -> np.ndarray:
    """Floor corners in 3D (camera height 1), straight from DESIGN.md's pixel formulas."""
    theta = np.pi * (1 - 2 * layout.corners[:, 0] / layout.width)
    phi = np.pi * (0.5 - layout.corners[:, 2] / layout.height)
    r = 1.0 / np.tan(-phi)
    return np.stack([r * np.cos(theta), r * np.sin(theta)], axis=1)


def assert_valid(layout: Layout2D) -> None:
    c = layout.corners
    assert layout.num_corners >= 3
    assert np.isfinite(c).all()
    assert ((c[:, 0] >= 0) & (c[:, 0] < layout.width)).all()
    assert (c[:, 1] < layout.height / 2).all() and (c[:, 2] > layout.height / 2).all()
    assert np.argmin(c[:, 0]) == 0
    poly = Polygon(lifted_floor(layout))
    assert poly.is_valid and poly.is_simple
    assert poly.contains(Point(0.0, 0.0))


@pytest.mark.parametrize("name", ["box", "L"])
def test_manhattan_recovers_corners(name: str) -> None:
    gt = gt_layout(name)
    out, info = postprocess(*perfect_output(gt), H, W, mode="manhattan", camera_height=CAM_Z, return_info=True)
    assert info["method"] == "manhattan" and info["fallbacks"] == []
    assert corner_error(out, gt) < 1e-3  # measured ~6e-7 px
    assert info["ceiling_height"] == pytest.approx(CEIL_Z - CAM_Z, rel=1e-6)
    assert info["yaw"] is not None
    assert_valid(out)


def test_general_recovers_pentagon() -> None:
    gt = gt_layout("pentagon")
    out, info = postprocess(*perfect_output(gt), H, W, mode="general", return_info=True)
    assert info["method"] == "general"
    assert corner_error(out, gt) < 1.0  # measured 0.14 px
    assert_valid(out)


@pytest.mark.parametrize("name", ["box", "L", "pentagon"])
def test_general_on_every_room(name: str) -> None:
    gt = gt_layout(name)
    out = postprocess(*perfect_output(gt), H, W, mode="general")
    assert corner_error(out, gt) < 1.0  # measured <= 0.33 px


def test_manhattan_on_pentagon_is_still_valid() -> None:
    out, info = postprocess(*perfect_output(gt_layout("pentagon")), H, W, mode="manhattan", return_info=True)
    assert info["method"] in ("manhattan", "general")
    assert_valid(out)


@pytest.mark.parametrize("name", ["box", "L", "pentagon"])
def test_coarser_network_columns(name: str) -> None:
    """Wc = W / 4: the output is rescaled to the requested image size."""
    gt_small = gt_layout(name, height=H // 4)
    boundary, corner = perfect_output(gt_small)
    assert boundary.shape == (2, W // 4)
    mode = "general" if name == "pentagon" else "manhattan"
    out = postprocess(boundary, corner, H, W, mode=mode)
    assert (out.height, out.width) == (H, W)
    err = corner_error(out, gt_small.resized(H))
    assert err < (1e-3 if mode == "manhattan" else 2.0)  # measured 6e-7 (manhattan), 0.70 px (general; 4 px columns)


@pytest.mark.parametrize("mode", ["manhattan", "general"])
def test_corner_at_seam_found_once(mode: str) -> None:
    u0 = gt_layout("box").corners[:, 0].min()
    gt = gt_layout("box", yaw=0.3 + (0.3 - u0) * 2 * np.pi / W)
    assert gt.corners[0, 0] == pytest.approx(0.3, abs=1e-6)
    boundary, corner = perfect_output(gt)
    out, info = postprocess(boundary, corner, H, W, mode=mode, return_info=True)
    assert len(info["peaks"]) == 4  # not 5: column W - 1 is suppressed by column 0 across the seam
    assert out.num_corners == 4
    assert corner_error(out, gt) < 1.0  # measured 7e-7 (manhattan), 0.22 px (general)


@pytest.mark.parametrize("name", ["box", "L"])
def test_manhattan_with_noisy_boundaries(name: str) -> None:
    """sigma = 0.01 rad (0.8 px at H = 256): corners within 2 px (measured max 0.81 px over 20 seeds)."""
    gt = gt_layout(name)
    boundary, corner = perfect_output(gt)
    errors = []
    for seed in range(10):
        rng = np.random.default_rng(seed)
        out = postprocess(boundary + rng.normal(0.0, 0.01, boundary.shape), corner, H, W)
        assert_valid(out)
        errors.append(corner_error(out, gt))
    assert max(errors) < 2.0, errors


def random_input(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, int, str, int]:
    height = int(rng.choice([4, 16, 64, 256]))
    wc = int(rng.choice([1, 2, 3, 5, 8, 9, 16, 64, 256, 512]))
    kind = int(rng.integers(0, 8))
    if kind == 0:
        b = rng.normal(0.0, 1.0, (2, wc))
    elif kind == 1:
        b = np.zeros((2, wc))
    elif kind == 2:
        b = rng.choice([-1e300, 1e300, 0.0, np.pi / 2, -np.pi / 2, 1e-300], (2, wc))
    elif kind == 3:
        b = np.full((2, wc), rng.normal())
    elif kind == 4:  # both boundaries on the wrong side of the horizon
        b = np.stack([-np.abs(rng.normal(0.5, 0.3, wc)), np.abs(rng.normal(0.5, 0.3, wc))])
    elif kind == 5:
        b = np.stack([np.full(wc, 0.4), np.full(wc, -0.4)]) + rng.normal(0.0, 0.3, (2, wc))
    elif kind == 6:
        b = rng.uniform(-1e3, 1e3, (2, wc))
    else:
        b = np.stack([np.abs(rng.normal(0.5, 0.05, wc)), -np.abs(rng.normal(0.5, 0.05, wc))])
    corners = [
        rng.uniform(0.0, 1.0, wc),
        np.zeros(wc),
        np.ones(wc),
        rng.choice([0.0, 1.0, 1e300, -1e300], wc),
        (rng.uniform(0.0, 1.0, wc) > 0.9).astype(float),
    ]
    c = corners[int(rng.integers(0, len(corners)))]
    return b, c, height, ("manhattan", "general")[int(rng.integers(0, 2))], int(rng.integers(3, 6))


def test_random_inputs_always_give_a_valid_layout() -> None:
    rng = np.random.default_rng(1234)
    methods = set()
    for _ in range(200):
        b, c, height, mode, min_corners = random_input(rng)
        out, info = postprocess(b, c, height, 2 * height, mode=mode, min_corners=min_corners, return_info=True)
        assert isinstance(out, Layout2D) and (out.height, out.width) == (height, 2 * height)
        assert_valid(out)
        assert info["method"] in ("manhattan", "general", "hull", "box")
        assert (info["method"] == mode) == (info["fallbacks"] == [])
        methods.add(info["method"])
    assert methods == {"manhattan", "general", "hull", "box"}


def test_fallbacks_are_reported() -> None:
    # constant boundary, no corner evidence: the peaks cluster near u = 0 -> the hull of the boundary points
    b = np.stack([np.full(64, 0.5), np.full(64, -0.5)])
    out, info = postprocess(b, np.zeros(64), 32, 64, mode="general", return_info=True)
    assert info["method"] == "hull" and info["fallbacks"][0].startswith("general:")
    assert 3 <= out.num_corners <= 20
    assert_valid(out)
    # two columns: nothing to fit -> the box
    out, info = postprocess(np.array([[0.5, 0.5], [-0.5, -0.5]]), np.array([1.0, 0.0]), 32, 64, return_info=True)
    assert info["method"] == "box" and len(info["fallbacks"]) == 3
    assert_valid(out)
    # wrong side of the horizon is clamped and counted
    _, info = postprocess(-b, np.zeros(64), 32, 64, return_info=True)
    assert info["n_clamped"] == 128


def test_find_corner_peaks_wraps_and_thresholds() -> None:
    c = np.zeros(100)
    c[[0, 99, 50, 25]] = [0.9, 0.8, 0.7, 0.01]
    assert find_corner_peaks(c, nms_radius=3, threshold=0.05, min_corners=2).tolist() == [0, 50]
    assert find_corner_peaks(c, nms_radius=3, threshold=0.05, min_corners=3).tolist() == [0, 25, 50]
    assert find_corner_peaks(c, nms_radius=3, threshold=0.05, min_corners=2, max_corners=1).tolist() == [0]


def test_torch_input_accepted() -> None:
    gt = gt_layout("box")
    b, c = perfect_output(gt)
    out = postprocess(torch.as_tensor(b, dtype=torch.float32), torch.as_tensor(c, dtype=torch.float32), H, W)
    assert corner_error(out, gt) < 0.05  # float32 latitudes


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_input_raises(bad: float) -> None:
    b, c = perfect_output(gt_layout("box"))
    b_bad = b.copy()
    b_bad[1, 7] = bad
    with pytest.raises(ValueError, match="^boundary"):
        postprocess(b_bad, c, H, W)
    c_bad = c.copy()
    c_bad[3] = bad
    with pytest.raises(ValueError, match="^corner"):
        postprocess(b, c_bad, H, W)


def test_bad_arguments_raise() -> None:
    b, c = perfect_output(gt_layout("box"))
    with pytest.raises(ValueError, match="^boundary"):
        postprocess(b[0], c, H, W)
    with pytest.raises(ValueError, match="^corner"):
        postprocess(b, c[:-1], H, W)
    with pytest.raises(ValueError, match="^mode"):
        postprocess(b, c, H, W, mode="cuboid")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="^height"):
        postprocess(b, c, H, H)
    with pytest.raises(ValueError, match="^camera_height"):
        postprocess(b, c, H, W, camera_height=0.0)
    with pytest.raises(ValueError, match="^min_corners"):
        postprocess(b, c, H, W, min_corners=2)
