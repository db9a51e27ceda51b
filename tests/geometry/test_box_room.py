"""Correctness of the layout homography on an analytic box room, trusting none of the code under test.

The panoramas are rendered here with numpy alone: DESIGN.md's pixel -> bearing formula written out again,
a ray / axis-aligned-box intersection, and a texture that is a smooth function of the world point, so every
view sees the same colour at the same surface point. The warp under test (layout_homography_grids +
warp_volume) must then (a) reproduce the reference inside each layout element when given that element's
true plane, and (b) over 20 random camera pairs, have its photometric error along D shared hypotheses
smallest within one hypothesis step of the true distance, for the ceiling, the floor and every wall.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

from layoutmvs.geometry import layout_homography_grids, warp_volume

H, W = 128, 256
# World normals of the six box planes: ceiling, floor, walls x = sx, y = sy, x = 0, y = 0.
WORLD_NORMALS = np.array([[0, 0, 1], [0, 0, -1], [1, 0, 0], [0, 1, 0], [-1, 0, 0], [0, -1, 0]], dtype=np.float64)


def texture_params(rng: np.random.Generator, n_waves: int = 6) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    dirs = rng.normal(size=(3, n_waves, 3))
    dirs /= np.linalg.norm(dirs, axis=-1, keepdims=True)
    wavelengths = rng.uniform(0.35, 1.2, size=(3, n_waves, 1))
    phases = rng.uniform(0, 2 * np.pi, size=(3, n_waves))
    amps = rng.uniform(0.05, 0.1, size=(3, n_waves))
    return dirs * (2 * np.pi / wavelengths), phases, amps


def texture(points: np.ndarray, params: tuple[np.ndarray, np.ndarray, np.ndarray]) -> np.ndarray:
    """(..., 3) world points -> (3, ...) colours: a sum of plane waves, a smooth function of the 3D point."""
    freqs, phases, amps = params
    out = []
    for c in range(3):
        arg = points @ freqs[c].T + phases[c]
        out.append(0.5 + (amps[c] * np.sin(arg)).sum(-1))
    return np.stack(out)


def yaw_matrix(yaw: float) -> np.ndarray:
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])


def render_box(size: np.ndarray, centre: np.ndarray, yaw: float, params) -> tuple[np.ndarray, np.ndarray]:
    """Render the panorama of a box room [0,sx]x[0,sy]x[0,sz] from a camera; returns image (3,H,W), index."""
    u = np.arange(W) + 0.5
    v = np.arange(H) + 0.5
    theta = np.pi * (1 - 2 * u[None, :] / W)
    phi = np.pi * (0.5 - v[:, None] / H)
    b_cam = np.stack(np.broadcast_arrays(np.cos(phi) * np.cos(theta), np.cos(phi) * np.sin(theta), np.sin(phi)), -1)
    b = b_cam @ yaw_matrix(yaw).T  # world directions
    bounds = [(2, size[2]), (2, 0.0), (0, size[0]), (1, size[1]), (0, 0.0), (1, 0.0)]
    ts = []
    for axis, value in bounds:
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (value - centre[axis]) / b[..., axis]
        ts.append(np.where(t > 0, t, np.inf))
    ts = np.stack(ts)
    index = ts.argmin(0)
    rng = ts.min(0)
    image = texture(centre + b * rng[..., None], params)
    return image, index


def random_pair(rng: np.random.Generator):
    size = np.array([rng.uniform(3.5, 6.0), rng.uniform(3.0, 5.5), rng.uniform(2.4, 3.2)])
    margin = 0.6
    while True:
        ref = np.array(
            [rng.uniform(margin, size[0] - margin), rng.uniform(margin, size[1] - margin), rng.uniform(1.0, 1.7)]
        )
        ang = rng.uniform(0, 2 * np.pi)
        step = rng.uniform(0.6, 1.5)
        src = ref + np.array([step * np.cos(ang), step * np.sin(ang), rng.uniform(-0.2, 0.2)])
        if margin <= src[0] <= size[0] - margin and margin <= src[1] <= size[1] - margin:
            return size, ref, src, rng.uniform(-np.pi, np.pi), rng.uniform(-np.pi, np.pi)


def true_planes(size: np.ndarray, centre: np.ndarray, yaw: float) -> tuple[np.ndarray, np.ndarray]:
    """Element planes (n, d) in the camera frame, n from the camera towards the plane."""
    d = np.array([size[2] - centre[2], centre[2], size[0] - centre[0], size[1] - centre[1], centre[0], centre[1]])
    n_cam = WORLD_NORMALS @ yaw_matrix(yaw)  # rows: R^T n
    return n_cam, d


def setup_pair(seed: int):
    rng = np.random.default_rng(seed)
    size, c_ref, c_src, yaw_ref, yaw_src = random_pair(rng)
    params = texture_params(rng)
    ref_img, ref_idx = render_box(size, c_ref, yaw_ref, params)
    src_img, _ = render_box(size, c_src, yaw_src, params)
    T_world_ref = np.eye(4)
    T_world_ref[:3, :3], T_world_ref[:3, 3] = yaw_matrix(yaw_ref), c_ref
    T_world_src = np.eye(4)
    T_world_src[:3, :3], T_world_src[:3, 3] = yaw_matrix(yaw_src), c_src
    T_src_ref = np.linalg.inv(T_world_src) @ T_world_ref
    normals, dists = true_planes(size, c_ref, yaw_ref)
    t = lambda a, dt=torch.float64: torch.as_tensor(np.ascontiguousarray(a), dtype=dt)  # noqa: E731
    return {
        "ref": t(ref_img),
        "src": t(src_img),
        "index": t(ref_idx, torch.int64)[None],
        "normals": t(normals)[None],
        "dists": dists,
        "T_src_ref": t(T_src_ref)[None, None],
    }


def test_true_plane_reproduces_reference():
    """(a) With each element's true plane the warped source equals the reference inside that element.

    Bound: the only error is bilinear interpolation of the source at 128 x 256 (worst where the source sees
    the element from far away, so the texture is minified), plus samples that straddle a crease of the
    box in the source view: mean absolute error < 0.015 and 99th percentile < 0.05 per element, on
    colours in about [0, 1] whose waves have amplitude up to 0.6 (measured: means 0.002-0.011).
    """
    for seed in range(3):
        p = setup_pair(seed)
        per_element = torch.as_tensor(p["dists"])[None, :, None]  # (1, E, 1): the true distance only
        grids, valid = layout_homography_grids(p["normals"], p["index"], per_element, p["T_src_ref"])
        warped = warp_volume(p["src"][None, None], grids, valid)[0, 0, :, 0]  # (3, H, W)
        err = (warped - p["ref"]).abs().mean(0)
        true_mean = err[valid[0, 0, 0]].mean()
        for e in range(6):
            m = (p["index"][0] == e) & valid[0, 0, 0]
            assert m.sum() > 100, f"element {e} too small in seed {seed}"
            assert (p["index"][0] == e).sum() == m.sum()  # every element pixel is valid with the true plane
            e_err = err[m]
            assert e_err.mean() < 0.015, (seed, e, float(e_err.mean()))
            assert torch.quantile(e_err, 0.99) < 0.05, (seed, e, float(torch.quantile(e_err, 0.99)))
        # A wrong plane (10% too far) does much worse: the test can fail.
        wrong = per_element * 1.1
        grids, valid = layout_homography_grids(p["normals"], p["index"], wrong, p["T_src_ref"])
        warped = warp_volume(p["src"][None, None], grids, valid)[0, 0, :, 0]
        assert (warped - p["ref"]).abs().mean(0)[valid[0, 0, 0]].mean() > 3 * true_mean


def test_true_plane_grids_match_independent_projection():
    """The sampling position of every reference pixel, with its element's true plane, is where the source
    camera sees the surface point hit by the reference ray (numpy: ray/box hit, then DESIGN.md's
    longitude/latitude in the source frame), to 1e-9 in normalised coordinates."""
    for seed in range(3):
        rng = np.random.default_rng(seed)
        size, c_ref, c_src, yaw_ref, yaw_src = random_pair(rng)
        p = setup_pair(seed)
        per_element = torch.as_tensor(p["dists"])[None, :, None]
        grids, valid = layout_homography_grids(p["normals"], p["index"], per_element, p["T_src_ref"])
        u = np.arange(W) + 0.5
        v = np.arange(H) + 0.5
        theta = np.pi * (1 - 2 * u[None, :] / W)
        phi = np.pi * (0.5 - v[:, None] / H)
        b_cam = np.stack(np.broadcast_arrays(np.cos(phi) * np.cos(theta), np.cos(phi) * np.sin(theta), np.sin(phi)), -1)
        b = b_cam @ yaw_matrix(yaw_ref).T
        bounds = [(2, size[2]), (2, 0.0), (0, size[0]), (1, size[1]), (0, 0.0), (1, 0.0)]
        with np.errstate(divide="ignore", invalid="ignore"):
            ts = np.stack([np.where((t := (val - c_ref[ax]) / b[..., ax]) > 0, t, np.inf) for ax, val in bounds])
        X = c_ref + b * ts.min(0)[..., None]
        Xs = (X - c_src) @ yaw_matrix(yaw_src)  # world -> source camera: R^T (X - c)
        th = np.arctan2(Xs[..., 1], Xs[..., 0])
        ph = np.arctan2(Xs[..., 2], np.hypot(Xs[..., 0], Xs[..., 1]))
        expected = np.stack([-th / np.pi, -2 * ph / np.pi], -1)
        got = grids[0, 0, 0].numpy()
        dx = np.abs(got[..., 0] - expected[..., 0])
        dx = np.minimum(dx, 2 - dx)  # the seam: x = -1 and x = 1 are the same meridian
        assert valid[0, 0, 0].all()
        assert dx.max() < 1e-9 and np.abs(got[..., 1] - expected[..., 1]).max() < 1e-9


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_photometric_minimum_at_true_distance(dtype):
    """(b) Over 20 random camera pairs, the photometric error along D = 64 shared hypotheses is smallest
    within one hypothesis step of the true distance, for the ceiling, the floor and every wall."""
    hyp = torch.linspace(0.5, 6.5, 64, dtype=dtype)
    step = float(hyp[1] - hyp[0])
    misses = []
    for seed in range(20):
        p = setup_pair(100 + seed)
        grids, valid = layout_homography_grids(p["normals"].to(dtype), p["index"], hyp[None], p["T_src_ref"].to(dtype))
        vol = warp_volume(p["src"].to(dtype)[None, None], grids, valid)[0, 0]  # (3, D, H, W)
        err = (vol - p["ref"].to(dtype)[:, None]).abs().mean(0)  # (D, H, W)
        for e in range(6):
            m = (p["index"][0] == e) & valid[0, 0].all(0)
            cost = err[:, m].mean(1)
            best = float(hyp[cost.argmin()])
            if abs(best - p["dists"][e]) > step + 1e-9:
                misses.append((seed, e, best, float(p["dists"][e])))
    assert not misses, f"minimum off by more than one step ({step:.3f} m): {misses}"
