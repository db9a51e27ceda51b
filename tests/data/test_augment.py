"""Tests of layoutmvs.data.augment: roll / flip keep the geometry true, jitter touches only the image."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from layoutmvs.data.augment import (
    Augment,
    flip_layout_corners,
    flip_pose,
    flip_sample,
    photometric_jitter,
    roll_layout_corners,
    roll_pose,
    roll_sample,
)
from layoutmvs.data.multiview import MultiViewDataset
from layoutmvs.formats.scene import Panorama, Room, Scene
from layoutmvs.layout.layout2d import Layout2D

BOX = np.array([[0.0, 0.0], [4.0, 0.0], [4.0, 3.0], [0.0, 3.0]])
FLOOR_Z, CEIL_Z = 0.0, 2.8
H, W = 16, 32
M3 = np.diag([1.0, -1.0, 1.0])


def yaw_T(yaw: float, t: tuple[float, float, float]) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0, t[0]], [s, c, 0, t[1]], [0, 0, 1, t[2]], [0, 0, 0, 1]], dtype=np.float64)


def project_np(T: np.ndarray, X: np.ndarray, h: int = H) -> np.ndarray:
    """Independent numpy projection (DESIGN.md longitude/latitude) of world points ``(N, 3)``."""
    Xc = (X - T[:3, 3]) @ T[:3, :3]
    theta = np.arctan2(Xc[:, 1], Xc[:, 0])
    phi = np.arctan2(Xc[:, 2], np.hypot(Xc[:, 0], Xc[:, 1]))
    return np.stack([np.mod(h * (1 - theta / np.pi), 2 * h), h * (0.5 - phi / np.pi)], -1)


def bearing_np(u: np.ndarray, v: np.ndarray, h: int = H) -> np.ndarray:
    theta = np.pi * (1 - 2 * u / (2 * h))
    phi = np.pi * (0.5 - v / h)
    return np.stack([np.cos(phi) * np.cos(theta), np.cos(phi) * np.sin(theta), np.sin(phi)], -1)


def box_layout(T: np.ndarray, polygon: np.ndarray = BOX, h: int = H) -> np.ndarray:
    """Corners ``(N, 3)`` of a convex room seen from ``T``, sorted by ``u`` (all visible)."""
    ceil = project_np(T, np.c_[polygon, np.full(len(polygon), CEIL_Z)], h)
    floor = project_np(T, np.c_[polygon, np.full(len(polygon), FLOOR_Z)], h)
    c = np.c_[ceil[:, 0], ceil[:, 1], floor[:, 1]]
    return c[np.argsort(c[:, 0])]


POSES = [yaw_T(0.3, (1.0, 1.0, 1.4)), yaw_T(2.0, (2.5, 1.8, 1.5)), yaw_T(-2.2, (3.1, 0.7, 1.3))]


def make_sample() -> dict:
    rng = np.random.default_rng(0)
    panos = []
    for k, T in enumerate(POSES):
        d = rng.uniform(0.5, 5.0, (H, W)).astype(np.float32)
        panos.append(
            Panorama(
                f"p{k}",
                T,
                "r0",
                image=rng.integers(0, 256, (H, W, 3), dtype=np.uint8),
                semantic=rng.integers(0, 7, (H, W), dtype=np.uint8),
                depth=d,
                layout_depth=d * 1.5,
                layout=Layout2D(box_layout(T), H, W, occluded=np.arange(4) == k),
            )
        )
    scene = Scene("aug", panos, [Room("r0", FLOOR_Z, CEIL_Z, BOX)])
    return MultiViewDataset([scene], num_sources=2, height=H)[0]


def world_points_at_pixel_centres(T: np.ndarray, n: int, rng: np.random.Generator) -> tuple[np.ndarray, ...]:
    """World points seen exactly at random pixel centres (row i, column j) of a camera ``T``."""
    i = rng.integers(1, H - 1, n)
    j = rng.integers(0, W, n)
    b = bearing_np(j + 0.5, i + 0.5)
    X = T[:3, 3] + (b * rng.uniform(0.5, 4.0, (n, 1))) @ T[:3, :3].T
    return X, i, j


def rel_np(T: np.ndarray) -> np.ndarray:
    return np.stack([np.linalg.inv(Ts) @ T[0] for Ts in T[1:]])


# ------------------------------------------------------------------------------ roll


@pytest.mark.parametrize("s", [0, 1, 5, 17, 31, -3])
def test_roll_pose_moves_projection_right(s: int) -> None:
    rng = np.random.default_rng(1)
    T = torch.from_numpy(np.stack(POSES))
    Tn = roll_pose(T, [s] * 3, W).numpy()
    for v in range(3):
        X = rng.uniform([0, 0, 0], [4, 3, 2.8], (50, 3))
        uv_old, uv_new = project_np(POSES[v], X), project_np(Tn[v], X)
        du = np.mod(uv_new[:, 0] - uv_old[:, 0] - s + W / 2, W) - W / 2
        np.testing.assert_allclose(du, 0.0, atol=1e-9)
        np.testing.assert_allclose(uv_new[:, 1], uv_old[:, 1], atol=1e-9)
        R = Tn[v, :3, :3]
        np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
        np.testing.assert_allclose(Tn[v, :3, 3], POSES[v][:3, 3])


def test_roll_sample_content_and_geometry() -> None:
    sample = make_sample()
    shifts = [3, 0, 29]
    out = roll_sample(sample, shifts)
    rng = np.random.default_rng(2)
    T_new = out["T_world_cam"].double().numpy()
    for v in range(3):
        T_old = sample["T_world_cam"][v].double().numpy()
        X, i, j = world_points_at_pixel_centres(T_old, 40, rng)
        uv = project_np(T_new[v], X)
        j_new = np.floor(uv[:, 0] + 1e-6).astype(int) % W
        i_new = np.floor(uv[:, 1] + 1e-6).astype(int)
        assert (j_new == (j + shifts[v]) % W).all() and (i_new == i).all()
        for key in ("image", "semantic", "depth", "layout_depth"):
            a = sample[key][v][..., i, j]
            b = out[key][v][..., i_new, j_new]
            assert torch.equal(a, b), key
    np.testing.assert_allclose(out["T_src_ref"].numpy(), rel_np(T_new), atol=1e-5)
    for key in ("semantic", "depth", "camera_height", "floor_z", "has_depth"):
        assert out[key].dtype == sample[key].dtype
    assert out["T_world_cam"].dtype == torch.float32
    assert not torch.equal(out["image"], sample["image"])  # the input is not modified ...
    torch.testing.assert_close(roll_sample(sample, [0, 0, 0])["image"], sample["image"])  # ... and 0 is a no-op


def test_roll_layout_corners_follow_the_pose() -> None:
    sample = make_sample()
    shifts = [11, 25, 4]
    out = roll_sample(sample, shifts)
    for v in range(3):
        got = out["layout_corners"][v].double().numpy()
        expect = box_layout(out["T_world_cam"][v].double().numpy())
        np.testing.assert_allclose(got, expect, atol=1e-3)
        assert np.all(np.diff(got[:, 0]) > 0)  # starts at the smallest u
        # cyclic order kept; occluded flags travel with their corner
        old = sample["layout_corners"][v].double().numpy()
        k = int(np.argmin(np.mod(old[:, 0] + shifts[v], W)))
        np.testing.assert_allclose(got[:, 1:], np.roll(old, -k, axis=0)[:, 1:], atol=1e-5)
        assert torch.equal(out["layout_occluded"][v], torch.roll(sample["layout_occluded"][v], -k))


def test_roll_layout_corners_function() -> None:
    c = np.array([[2.0, 5.0, 11.0], [10.0, 6.0, 10.0], [20.0, 5.5, 10.5], [28.0, 4.0, 12.0]])
    out, occ = roll_layout_corners(c, 5, W, np.array([False, False, True, False]))
    np.testing.assert_allclose(out[:, 0], [1.0, 7.0, 15.0, 25.0])
    np.testing.assert_allclose(out[0, 1:], c[3, 1:])
    assert occ.tolist() == [False, False, False, True]


# ------------------------------------------------------------------------------ flip


def test_flip_pose_mirrors_projection() -> None:
    rng = np.random.default_rng(3)
    Tm = flip_pose(torch.from_numpy(np.stack(POSES))).numpy()
    for v in range(3):
        np.testing.assert_allclose(np.linalg.det(Tm[v, :3, :3]), 1.0, atol=1e-12)
        X = rng.uniform([0, 0, 0], [4, 3, 2.8], (50, 3))
        uv, uvm = project_np(POSES[v], X), project_np(Tm[v], X @ M3)
        du = np.mod(uvm[:, 0] - (W - uv[:, 0]) + W / 2, W) - W / 2
        np.testing.assert_allclose(du, 0.0, atol=1e-9)
        np.testing.assert_allclose(uvm[:, 1], uv[:, 1], atol=1e-9)


def test_flip_sample_content_geometry_and_layout() -> None:
    sample = make_sample()
    out = flip_sample(sample)
    Tm = out["T_world_cam"].double().numpy()
    rng = np.random.default_rng(4)
    for v in range(3):
        X, i, j = world_points_at_pixel_centres(sample["T_world_cam"][v].double().numpy(), 40, rng)
        uv = project_np(Tm[v], X @ M3)
        j_new = np.floor(uv[:, 0] + 1e-6).astype(int) % W
        assert (j_new == W - 1 - j).all()
        assert torch.equal(out["image"][v][:, i, j_new], sample["image"][v][:, i, j])
        assert torch.equal(out["depth"][v][i, j_new], sample["depth"][v][i, j])
        # layout corners: the mirrored room seen by the mirrored camera, still starting at smallest u
        got = out["layout_corners"][v].double().numpy()
        np.testing.assert_allclose(got, box_layout(Tm[v], BOX @ M3[:2, :2]), atol=1e-3)
        assert np.all(np.diff(got[:, 0]) > 0)
        old = sample["layout_corners"][v].double().numpy()
        occ_old = sample["layout_occluded"][v].numpy()
        for n in range(4):  # wall order reversed: mirrored corner n is some old corner, consecutive walls kept
            k = int(np.argmin(np.abs(np.mod(W - old[:, 0], W) - got[n, 0])))
            np.testing.assert_allclose(got[n, 1:], old[k, 1:], atol=1e-5)
            assert bool(out["layout_occluded"][v][n]) == bool(occ_old[k])
            k_next = int(np.argmin(np.abs(np.mod(W - old[:, 0], W) - got[(n + 1) % 4, 0])))
            assert k_next == (k - 1) % 4
    np.testing.assert_allclose(out["T_src_ref"].numpy(), rel_np(Tm), atol=1e-5)
    torch.testing.assert_close(out["camera_height"], sample["camera_height"])
    twice = flip_sample(out)
    for key in ("image", "depth", "T_world_cam", "T_src_ref", "layout_corners", "layout_occluded"):
        torch.testing.assert_close(twice[key], sample[key], atol=1e-5, rtol=0)


def test_flip_layout_corners_function() -> None:
    c = np.array([[0.0, 5.0, 11.0], [10.0, 6.0, 10.0], [20.0, 5.5, 10.5]])
    out, occ = flip_layout_corners(c, W, np.array([True, False, False]))
    np.testing.assert_allclose(out[:, 0], [0.0, 12.0, 22.0])  # W - 0 wraps to 0
    np.testing.assert_allclose(out[:, 1], [5.0, 5.5, 6.0])
    assert occ.tolist() == [True, False, False]


# ------------------------------------------------------------------------------ photometric, Augment


def test_photometric_only_touches_image() -> None:
    sample = make_sample()
    aug = Augment(roll=False, flip=False, photometric=True)
    out = aug(sample, np.random.default_rng(0))
    assert not torch.equal(out["image"], sample["image"])
    assert 0.0 <= float(out["image"].min()) and float(out["image"].max()) <= 1.0
    for k, v in sample.items():
        if k != "image" and isinstance(v, torch.Tensor):
            assert torch.equal(out[k], v) or torch.allclose(out[k], v, equal_nan=True), k
    jit = photometric_jitter(sample["image"], np.random.default_rng(5))
    assert jit.shape == sample["image"].shape and jit.dtype == torch.float32


def test_augment_seeded() -> None:
    sample = make_sample()
    aug = Augment()
    a = aug(sample, np.random.default_rng(11))
    b = aug(sample, np.random.default_rng(11))
    c = aug(sample, np.random.default_rng(12))
    for k, v in a.items():
        if isinstance(v, torch.Tensor):
            assert torch.equal(v.nan_to_num(-1), b[k].nan_to_num(-1)), k
    assert not torch.equal(a["image"], c["image"])
    # with geometric augmentation the result is still geometrically consistent
    np.testing.assert_allclose(a["T_src_ref"].numpy(), rel_np(a["T_world_cam"].double().numpy()), atol=1e-5)
    for v in range(3):
        det = np.linalg.det(a["T_world_cam"][v, :3, :3].double().numpy())
        assert abs(det - 1) < 1e-5


def test_roll_sample_bad_shifts() -> None:
    with pytest.raises(ValueError, match="shifts"):
        roll_sample(make_sample(), [1, 2])
