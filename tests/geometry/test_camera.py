"""Equirectangular camera: conventions checked against DESIGN.md's formulas written out here."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from layoutmvs.geometry import (
    EquirectangularCamera,
    bearing_grid,
    bearing_to_normalized,
    bearing_to_pixel,
    normalized_to_pixel,
    pixel_grid,
    pixel_to_bearing,
    pixel_to_normalized,
    project_points,
    unproject_points,
)

H, W = 32, 64


def design_bearing(u: np.ndarray, v: np.ndarray, width: int, height: int) -> np.ndarray:
    """DESIGN.md, written independently: theta = pi (1 - 2u/W), phi = pi (1/2 - v/H)."""
    theta = np.pi * (1 - 2 * u / width)
    phi = np.pi * (0.5 - v / height)
    return np.stack([np.cos(phi) * np.cos(theta), np.cos(phi) * np.sin(theta), np.sin(phi)], -1)


def test_centre_column_is_plus_x(dtype):
    b = pixel_to_bearing(torch.tensor([[W / 2, H / 2]], dtype=dtype), H, W)
    torch.testing.assert_close(b, torch.tensor([[1.0, 0.0, 0.0]], dtype=dtype))
    assert b.dtype == dtype


def test_top_row_looks_up_and_left_quarter_is_plus_y(dtype):
    up = pixel_to_bearing(torch.tensor([[10.0, 0.0]], dtype=dtype), H, W)
    torch.testing.assert_close(up[0, 2], torch.tensor(1.0, dtype=dtype))
    left = pixel_to_bearing(torch.tensor([[W / 4, H / 2]], dtype=dtype), H, W)
    torch.testing.assert_close(left, torch.tensor([[0.0, 1.0, 0.0]], dtype=dtype), atol=1e-6, rtol=0)


def test_no_mirror_image():
    # A point forward (+x) and to the right (-y) lands right of the centre column.
    uv, r = project_points(torch.tensor([[3.0, -1.0, 0.2]]), H, W)
    assert uv[0, 0] > W / 2
    # ... and one forward-left lands left of it.
    uv, _ = project_points(torch.tensor([[3.0, 1.0, 0.2]]), H, W)
    assert uv[0, 0] < W / 2
    # Above the horizon -> upper half.
    assert uv[0, 1] < H / 2
    torch.testing.assert_close(r, torch.tensor([math.sqrt(9 + 1 + 0.04)]))


@pytest.mark.parametrize("batch", [1, 2, 3])
def test_bearing_matches_design_formula(batch, dtype):
    uv = torch.rand(batch, 17, 2, dtype=dtype) * torch.tensor([W, H], dtype=dtype)
    b = pixel_to_bearing(uv, H, W)
    assert b.shape == (batch, 17, 3)
    ref = design_bearing(uv[..., 0].numpy(), uv[..., 1].numpy(), W, H)
    np.testing.assert_allclose(b.numpy(), ref, atol=1e-6)
    torch.testing.assert_close(torch.linalg.vector_norm(b, dim=-1), torch.ones(batch, 17, dtype=dtype))


def test_pixel_bearing_round_trip(dtype):
    uv = torch.rand(1000, 2, dtype=dtype) * torch.tensor([W, H - 2], dtype=dtype) + torch.tensor([0, 1], dtype=dtype)
    back = bearing_to_pixel(pixel_to_bearing(uv, H, W), H, W)
    torch.testing.assert_close(back, uv, atol=1e-6 if dtype == torch.float64 else 2e-4, rtol=0)


def test_points_round_trip(dtype):
    pts = torch.randn(3, 50, 3, dtype=dtype) * 3
    uv, r = project_points(pts, H, W)
    back = unproject_points(uv, r, H, W)
    torch.testing.assert_close(back, pts, atol=1e-6 if dtype == torch.float64 else 1e-4, rtol=0)
    cam = EquirectangularCamera(H)
    uv2, r2 = cam.project(pts)
    torch.testing.assert_close(cam.unproject(uv2, r2), back)
    torch.testing.assert_close(cam.unproject(uv2), back / r2[..., None])


def test_u_wraps_into_image():
    # theta = pi exactly behind the camera: u in [0, W).
    uv, _ = project_points(torch.tensor([[-1.0, 0.0, 0.0], [-1.0, -1e-9, 0.0], [-1.0, 1e-9, 0.0]]), H, W)
    assert ((uv[:, 0] >= 0) & (uv[:, 0] < W)).all()


def test_grids():
    g = pixel_grid(H, W, dtype=torch.float64)
    assert g.shape == (1, H, W, 2)
    assert g[0, 0, 0].tolist() == [0.5, 0.5] and g[0, 2, 5].tolist() == [5.5, 2.5]
    b = bearing_grid(H, W, dtype=torch.float64)
    assert b.shape == (1, 3, H, W)
    jj, ii = np.meshgrid(np.arange(W) + 0.5, np.arange(H) + 0.5)
    np.testing.assert_allclose(b[0].permute(1, 2, 0).numpy(), design_bearing(jj, ii, W, H), atol=1e-12)


def test_normalized_coordinates(dtype):
    uv = torch.tensor([[0.0, 0.0], [W, H], [W / 2, H / 2]], dtype=dtype)
    n = pixel_to_normalized(uv, H, W)
    torch.testing.assert_close(n, torch.tensor([[-1.0, -1.0], [1.0, 1.0], [0.0, 0.0]], dtype=dtype))
    torch.testing.assert_close(normalized_to_pixel(n, H, W), uv)
    # Resolution-free coordinates of a direction agree with pixel -> normalised at any 2:1 size.
    d = torch.randn(20, 3, dtype=dtype)
    for h in (8, 32, 100):
        torch.testing.assert_close(
            bearing_to_normalized(d),
            pixel_to_normalized(bearing_to_pixel(d, h, 2 * h), h, 2 * h),
            atol=1e-5,
            rtol=0,
        )


def test_gradcheck_projection():
    pts = torch.randn(6, 3, dtype=torch.float64) + torch.tensor([2.0, 0.5, 0.0], dtype=torch.float64)
    pts.requires_grad_(True)
    assert torch.autograd.gradcheck(lambda p: project_points(p, H, W)[0], (pts,))
    uv = torch.rand(5, 2, dtype=torch.float64) * torch.tensor([W, H - 2], dtype=torch.float64) + 1
    uv.requires_grad_(True)
    assert torch.autograd.gradcheck(lambda x: pixel_to_bearing(x, H, W), (uv,))


def test_bad_input():
    with pytest.raises(ValueError, match="2:1"):
        pixel_to_bearing(torch.zeros(1, 2), 32, 32)
    with pytest.raises(ValueError, match="uv"):
        pixel_to_bearing(torch.zeros(4, 3), H, W)
    with pytest.raises(ValueError, match="bearings"):
        bearing_to_pixel(torch.zeros(4, 2), H, W)
    with pytest.raises(ValueError, match="points"):
        project_points(torch.zeros(4), H, W)
    with pytest.raises(ValueError, match="ranges"):
        unproject_points(torch.zeros(4, 2), torch.zeros(3), H, W)
    with pytest.raises(TypeError, match="uv"):
        pixel_to_bearing(np.zeros((1, 2)), H, W)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="size must be positive"):
        EquirectangularCamera(-3)
