"""Tests of :mod:`layoutmvs.importers.levelling`: SfM camera frames, the tour's up, upright poses and the resampling
of a tilted panorama (checked against panoramas rendered from a colour field of world directions)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from layoutmvs.importers.levelling import (
    PANO_FROM_CV,
    level_tour,
    pose_from_cv,
    resample_upright,
    rotation_between,
    tour_up,
    upright_pose,
)


def random_rotation(rng: np.random.Generator) -> np.ndarray:
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q * np.sign(np.diag(r))
    return q if np.linalg.det(q) > 0 else -q


def rz(a: float) -> np.ndarray:
    return np.array([[math.cos(a), -math.sin(a), 0], [math.sin(a), math.cos(a), 0], [0, 0, 1.0]])


def rx(a: float) -> np.ndarray:
    return np.array([[1.0, 0, 0], [0, math.cos(a), -math.sin(a)], [0, math.sin(a), math.cos(a)]])


def render(R_world_cam: np.ndarray, h: int) -> np.ndarray:
    """A panorama of the colour field ``127.5 + 120 d`` of world directions ``d`` (docs/design.md's pixels)."""
    w = 2 * h
    u = np.arange(w) + 0.5
    v = np.arange(h) + 0.5
    theta = math.pi * (1 - 2 * u / w)
    phi = math.pi * (0.5 - v / h)
    b = np.stack(
        [
            np.cos(phi)[:, None] * np.cos(theta)[None],
            np.cos(phi)[:, None] * np.sin(theta)[None],
            np.sin(phi)[:, None] * np.ones_like(theta)[None],
        ],
        axis=-1,
    )
    d = b @ R_world_cam.T
    return np.clip(np.round(127.5 + 120 * d), 0, 255).astype(np.uint8)


def test_cv_frames_map_axis_by_axis() -> None:
    # COLMAP / OpenSfM: x right, y down, z forward (the centre column). Ours: x forward, y left, z up.
    np.testing.assert_array_equal(PANO_FROM_CV @ [0, 0, 1], [1, 0, 0])  # forward
    np.testing.assert_array_equal(PANO_FROM_CV @ [1, 0, 0], [0, -1, 0])  # right = -left
    np.testing.assert_array_equal(PANO_FROM_CV @ [0, -1, 0], [0, 0, 1])  # up = -down
    rng = np.random.default_rng(0)
    R_wc_cv = random_rotation(rng)  # columns: the cv camera's right, down, forward in the world
    c = rng.normal(size=3) * 5
    R_cw, t_cw = R_wc_cv.T, -R_wc_cv.T @ c
    R, centre = pose_from_cv(R_cw, t_cw)
    np.testing.assert_allclose(centre, c, atol=1e-12)
    np.testing.assert_allclose(R[:, 0], R_wc_cv[:, 2], atol=1e-12)  # our x: its forward
    np.testing.assert_allclose(R[:, 1], -R_wc_cv[:, 0], atol=1e-12)  # our y: its left
    np.testing.assert_allclose(R[:, 2], -R_wc_cv[:, 1], atol=1e-12)  # our z: its up
    assert abs(np.linalg.det(R) - 1) < 1e-12


def test_rotation_between() -> None:
    rng = np.random.default_rng(1)
    for _ in range(20):
        a, b = rng.normal(size=3), rng.normal(size=3)
        a, b = a / np.linalg.norm(a), b / np.linalg.norm(b)
        R = rotation_between(a, b)
        np.testing.assert_allclose(R @ a, b, atol=1e-12)
        np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
        # the smallest rotation: its angle is the angle between the vectors
        angle = math.acos(np.clip((np.trace(R) - 1) / 2, -1, 1))
        assert angle == pytest.approx(math.acos(np.clip(a @ b, -1, 1)), abs=1e-9)
    R = rotation_between(np.array([0, 0, -1.0]), np.array([0, 0, 1.0]))
    np.testing.assert_allclose(R @ [0, 0, -1], [0, 0, 1], atol=1e-12)
    assert abs(np.linalg.det(R) - 1) < 1e-12


def test_tour_up_is_the_mean_and_ignores_a_few_tilted_cameras() -> None:
    rng = np.random.default_rng(2)
    Q = random_rotation(rng)  # the model's world from the true one
    up_true = Q @ [0, 0, 1.0]
    upright = [Q @ rz(a) for a in rng.uniform(-math.pi, math.pi, 5)]
    tilted = [Q @ rz(0.3) @ rx(math.radians(8)), Q @ rz(2.0) @ rx(math.radians(-6))]
    up, tilts = tour_up(np.stack(upright + tilted), max_tilt_deg=20)
    np.testing.assert_allclose(up, up_true, atol=1e-9)  # more than half agree exactly: theirs
    np.testing.assert_allclose(tilts, [0, 0, 0, 0, 0, 8, 6], atol=1e-6)
    # evenly scattered ups (noise): the mean
    noisy = [Q @ rz(a) @ rx(e) for a, e in zip(rng.uniform(-3, 3, 50), rng.normal(0, 0.01, 50), strict=True)]
    up, _ = tour_up(np.stack(noisy), max_tilt_deg=20)
    assert math.degrees(math.acos(np.clip(up @ up_true, -1, 1))) < 0.2


def test_level_tour_refuses_a_tour_not_captured_levelled() -> None:
    Rs = np.stack([rz(0.0), rz(1.0), rz(2.0), rx(math.radians(35))])
    with pytest.raises(ValueError, match=r"^cam3: its up is 35\.0 degrees from the tour's up .*not captured levelled"):
        level_tour(Rs, ["cam0", "cam1", "cam2", "cam3"], max_tilt_deg=20)
    lev = level_tour(Rs, ["cam0", "cam1", "cam2", "cam3"], max_tilt_deg=40)
    assert lev.spread()["max_deg"] == pytest.approx(35, abs=1e-6)
    np.testing.assert_allclose(lev.yaws[:3], [0.0, 1.0, 2.0], atol=1e-9)


def test_upright_pose_is_a_yaw_and_the_identity_for_upright_cameras() -> None:
    psi, rel = upright_pose(rz(0.7))
    assert psi == pytest.approx(0.7)
    np.testing.assert_allclose(rel, np.eye(3), atol=1e-12)
    R = rz(-2.5) @ rx(math.radians(10)) @ rz(0.0)
    psi, rel = upright_pose(R)
    # a tilt about the camera's own x axis leaves the forward direction's yaw
    assert psi == pytest.approx(-2.5, abs=1e-9)
    np.testing.assert_allclose(R @ rel, rz(psi), atol=1e-12)  # the camera seen from its upright frame


def test_resample_upright_matches_the_upright_render() -> None:
    h = 96
    R = rz(0.4) @ rx(math.radians(7)) @ rz(-0.2) @ rx(math.radians(-3))  # a tilted camera in a levelled world
    psi, rel = upright_pose(R)
    out = resample_upright(render(R, h), rel)
    expected = render(rz(psi), h)
    err = np.abs(out.astype(int) - expected.astype(int))
    assert err.mean() < 0.6 and err.max() <= 6, (err.mean(), err.max())
    # without the resampling the tilt shows: the tilted image is far from the upright one
    assert np.abs(render(R, h).astype(int) - expected.astype(int)).mean() > 3
    with pytest.raises(ValueError, match="expected an"):
        resample_upright(np.zeros((8, 8, 3), np.uint8), rel)
