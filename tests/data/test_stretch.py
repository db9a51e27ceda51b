"""Tests of layoutmvs.data.stretch (HorizonNet's pano stretch, world-consistent) and the real-photo
augmentations of layoutmvs.data.augment, against independent numpy projections of a box room."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from test_augment import BOX, CEIL_Z, FLOOR_Z, POSES, bearing_np, project_np, rel_np, yaw_T

from layoutmvs.data.augment import Augment, colour_jitter, erase_nadir, stretch_sample
from layoutmvs.data.multiview import MultiViewDataset
from layoutmvs.data.stretch import stretch_layout_corners, stretch_matrices, stretch_view_grid
from layoutmvs.formats.scene import Panorama, Room, Scene
from layoutmvs.layout.layout2d import Layout2D

HS, WS = 64, 128


def box_range(T: np.ndarray, lo: np.ndarray, hi: np.ndarray, h: int = HS) -> np.ndarray:
    """Range ``(h, 2h)`` from camera ``T`` to the inside of the axis-aligned box ``[lo, hi]`` (numpy)."""
    v, u = np.meshgrid(np.arange(h) + 0.5, np.arange(2 * h) + 0.5, indexing="ij")
    d = bearing_np(u, v, h) @ T[:3, :3].T  # world directions
    c = T[:3, 3]
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(d > 0, (hi - c) / d, (lo - c) / d)
    t = np.where(np.abs(d) < 1e-12, np.inf, t)
    return t.min(-1)


def box_corners(T: np.ndarray, lo: np.ndarray, hi: np.ndarray, h: int = HS) -> np.ndarray:
    poly = np.array([[lo[0], lo[1]], [hi[0], lo[1]], [hi[0], hi[1]], [lo[0], hi[1]]])
    ceil = project_np(T, np.c_[poly, np.full(4, hi[2])], h)
    floor = project_np(T, np.c_[poly, np.full(4, lo[2])], h)
    c = np.c_[ceil[:, 0], ceil[:, 1], floor[:, 1]]
    return c[np.argsort(c[:, 0])]


LO, HI = np.array([0.0, 0.0, FLOOR_Z]), np.array([4.0, 3.0, CEIL_Z])


def box_sample() -> dict:
    rng = np.random.default_rng(0)
    panos = []
    for k, T in enumerate(POSES):
        r = box_range(T, LO, HI).astype(np.float32)
        panos.append(
            Panorama(
                f"p{k}",
                T,
                "r0",
                image=rng.integers(0, 256, (HS, WS, 3), dtype=np.uint8),
                semantic=rng.integers(0, 7, (HS, WS), dtype=np.uint8),
                depth=r,
                layout_depth=r,
                layout=Layout2D(box_corners(T, LO, HI), HS, WS),
            )
        )
    scene = Scene("stretch", panos, [Room("r0", FLOOR_Z, CEIL_Z, BOX)])
    return MultiViewDataset([scene], num_sources=2, height=HS)[0]


@pytest.mark.parametrize("k", [(1.4, 0.8), (0.6, 1.9), (1.0, 1.0)])
def test_stretch_moves_corners_ranges_and_poses_to_the_stretched_room(k: tuple[float, float]) -> None:
    kx, ky = k
    sample = box_sample()
    out = stretch_sample(sample, kx, ky)
    S = np.array([kx, ky, 1.0])
    lo, hi = LO * S, HI * S  # the stretched room, computed independently
    T_new = out["T_world_cam"].double().numpy()
    for v, T in enumerate(POSES):
        np.testing.assert_allclose(T_new[v, :3, 3], T[:3, 3] * S, atol=1e-5)
        np.testing.assert_allclose(T_new[v, :3, :3], T[:3, :3], atol=1e-6)
        n = int(out["layout_num_corners"][v])
        got = out["layout_corners"][v, :n].double().numpy()
        want = box_corners(T_new[v], lo, hi)
        du = np.mod(got[:, 0] - want[:, 0] + WS / 2, WS) - WS / 2
        np.testing.assert_allclose(du, 0.0, atol=1e-3)
        np.testing.assert_allclose(got[:, 1:], want[:, 1:], atol=1e-3)
        # ranges: nearest sampling, so compare away from the box's edges (where a pixel may flip)
        truth = box_range(T_new[v], lo, hi)
        rel = np.abs(out["layout_depth"][v].numpy() / truth - 1.0)
        assert np.median(rel) < 0.01 and np.mean(rel < 0.05) > 0.9
    np.testing.assert_allclose(out["T_src_ref"].numpy(), rel_np(T_new), atol=1e-4)
    for key in ("camera_height", "floor_z", "ceiling_z"):
        assert torch.equal(out[key], sample[key])
    assert out["semantic"].dtype == sample["semantic"].dtype and out["image"].shape == sample["image"].shape


def test_stretch_grid_matches_an_independent_inverse_projection() -> None:
    T = torch.from_numpy(np.stack([yaw_T(0.7, (1.0, 2.0, 1.5))]))
    A = stretch_matrices(T, 1.6, 0.7)
    R = T[0, :3, :3].numpy()
    np.testing.assert_allclose(A[0].numpy(), R.T @ np.diag([1.6, 0.7, 1.0]) @ R, atol=1e-12)
    grid, factor = stretch_view_grid(A, 8, 16)
    v, u = np.meshgrid(np.arange(8) + 0.5, np.arange(16) + 0.5, indexing="ij")
    old = bearing_np(u, v, 8) @ np.linalg.inv(A[0].numpy()).T
    uv = project_np(np.eye(4), old.reshape(-1, 3), 8).reshape(8, 16, 2)  # old pixel of each new pixel
    want = np.stack([2 * uv[..., 0] / 16 - 1, 2 * uv[..., 1] / 8 - 1], -1)
    dx = np.mod(grid[0, ..., 0].numpy() - want[..., 0] + 1, 2) - 1
    np.testing.assert_allclose(dx, 0, atol=1e-5)
    np.testing.assert_allclose(grid[0, ..., 1].numpy(), want[..., 1], atol=1e-5)
    np.testing.assert_allclose(factor[0].numpy(), 1 / np.linalg.norm(old, axis=-1), rtol=1e-5)


def test_identity_stretch_keeps_the_image_and_corner_function_checks() -> None:
    sample = box_sample()
    out = stretch_sample(sample, 1.0, 1.0)
    torch.testing.assert_close(out["image"], sample["image"], atol=1e-5, rtol=0)
    assert torch.equal(out["semantic"], sample["semantic"])
    c = box_corners(POSES[0], LO, HI)
    c2, occ = stretch_layout_corners(c, np.eye(3), HS, WS, np.array([True, False, False, False]))
    np.testing.assert_allclose(c2, c, atol=1e-9)
    assert occ.tolist() == [True, False, False, False]
    with pytest.raises(ValueError, match="positive"):
        stretch_matrices(out["T_world_cam"], 0.0, 1.0)
    with pytest.raises(ValueError, match="T_world_cam"):
        stretch_matrices(torch.eye(4), 1.0, 1.0)


def test_colour_jitter_and_nadir_erasing_touch_only_what_they_say() -> None:
    rng = np.random.default_rng(3)
    img = torch.rand(3, 3, HS, WS)
    out = colour_jitter(img, rng)
    assert out.shape == img.shape and not torch.equal(out, img) and out.min() >= 0 and out.max() <= 1
    grey = torch.full((2, 3, HS, WS), 0.5)
    np.testing.assert_allclose(colour_jitter(grey, np.random.default_rng(0), gains=0.0).numpy(), 0.5, atol=1e-6)
    erased = erase_nadir(img, np.random.default_rng(4), prob=1.0, rows=(0.1, 0.1))
    changed = (erased != img).any(dim=1)  # (V, H, W)
    rows = changed.any(dim=-1)
    assert rows[:, : int(0.85 * HS)].sum() == 0  # nothing above the band
    assert rows[:, -1].all()  # the bottom row is erased in every view
    assert torch.equal(erase_nadir(img, np.random.default_rng(4), prob=0.0), img)


def test_augment_with_real_photo_options_is_seeded_and_keeps_the_geometry() -> None:
    sample = box_sample()
    aug = Augment(stretch_prob=1.0, colour=True, nadir_prob=0.5)
    a = aug(sample, np.random.default_rng(7))
    b = aug(sample, np.random.default_rng(7))
    c = aug(sample, np.random.default_rng(8))
    for key in ("image", "layout_depth", "T_world_cam", "layout_corners"):
        assert torch.equal(a[key], b[key]), key
    assert not torch.equal(a["image"], c["image"])
    # geometry stays true: the new corners are the projected corners of *some* stretched box seen from
    # the new pose, so the stretch factors are recovered from the camera positions
    S = a["T_world_cam"][0, :3, 3].double().numpy() / POSES[0][:3, 3]
    T = a["T_world_cam"].double().numpy()
    flipped = T[0, 1, 1] * POSES[0][1, 1] < 0 or abs(S[2] - 1) > 1e-4
    if not flipped:
        assert S[0] != pytest.approx(1.0) or S[1] != pytest.approx(1.0)
    # the defaults draw what they always drew
    base = Augment()(sample, np.random.default_rng(1))
    again = Augment(stretch_prob=0.0, colour=False, nadir_prob=0.0)(sample, np.random.default_rng(1))
    assert torch.equal(base["image"], again["image"])
