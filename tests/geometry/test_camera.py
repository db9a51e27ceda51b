"""Equirectangular camera: conventions checked against DESIGN.md's formulas written out here, and the
per-op contract (smoke, batch sizes, gradcheck, bad input, torch.compile) of every camera function."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from geometry_base import BaseTester, assert_close

from layoutmvs.geometry import (
    angles_to_pixel,
    bearing_grid,
    bearing_to_normalized,
    bearing_to_pixel,
    normalized_to_pixel,
    pixel_grid,
    pixel_to_angles,
    pixel_to_bearing,
    pixel_to_normalized,
    project_points,
    unproject_points,
)

H, W = 32, 64
BATCH_SIZES = [1, 2, 5]


def design_bearing(u: np.ndarray, v: np.ndarray, width: int, height: int) -> np.ndarray:
    """DESIGN.md, written independently: theta = pi (1 - 2u/W), phi = pi (1/2 - v/H)."""
    theta = np.pi * (1 - 2 * u / width)
    phi = np.pi * (0.5 - v / height)
    return np.stack([np.cos(phi) * np.cos(theta), np.cos(phi) * np.sin(theta), np.sin(phi)], -1)


def random_uv(*shape: int, device: torch.device | str = "cpu", dtype: torch.dtype = torch.float32) -> torch.Tensor:
    """Pixel coordinates ``(*shape, 2)`` inside the image, one pixel clear of the poles."""
    scale = torch.tensor([W, H - 2], dtype=torch.float64)
    uv = torch.rand(*shape, 2, dtype=torch.float64) * scale + torch.tensor([0.0, 1.0], dtype=torch.float64)
    return uv.to(device=device, dtype=dtype)


def random_points(*shape: int, device: torch.device | str = "cpu", dtype: torch.dtype = torch.float32) -> torch.Tensor:
    """Points ``(*shape, 3)`` away from the origin and from the poles' axis."""
    pts = torch.randn(*shape, 3, dtype=torch.float64) * 2
    pts[..., :2] += torch.sign(pts[..., :2]) * 0.5
    return pts.to(device=device, dtype=dtype)


# conventions (DESIGN.md) ------------------------------------------------------------------------------


def test_centre_column_is_plus_x(dtype):
    b = pixel_to_bearing(torch.tensor([[W / 2, H / 2]], dtype=dtype), H, W)
    assert_close(b, torch.tensor([[1.0, 0.0, 0.0]], dtype=dtype))
    assert b.dtype == dtype


def test_top_row_looks_up_and_left_quarter_is_plus_y(dtype):
    up = pixel_to_bearing(torch.tensor([[10.0, 0.0]], dtype=dtype), H, W)
    assert_close(up[0, 2], torch.tensor(1.0, dtype=dtype))
    left = pixel_to_bearing(torch.tensor([[W / 4, H / 2]], dtype=dtype), H, W)
    atol = 1e-6 if dtype in (torch.float32, torch.float64) else 1e-2
    assert_close(left, torch.tensor([[0.0, 1.0, 0.0]], dtype=dtype), atol=atol, rtol=0)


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


def test_u_wraps_into_image():
    # theta = pi exactly behind the camera: u in [0, W).
    uv, _ = project_points(torch.tensor([[-1.0, 0.0, 0.0], [-1.0, -1e-9, 0.0], [-1.0, 1e-9, 0.0]]), H, W)
    assert ((uv[:, 0] >= 0) & (uv[:, 0] < W)).all()


def _check_size_errors(fn, *args):
    with pytest.raises(ValueError, match="2:1"):
        fn(*args, 32, 32)
    with pytest.raises(ValueError, match="size must be positive"):
        fn(*args, -3, -6)


# pixel <-> angles -------------------------------------------------------------------------------------


class TestPixelToAngles(BaseTester):
    op = staticmethod(pixel_to_angles)

    def test_smoke(self, device, dtype):
        theta, phi = pixel_to_angles(torch.tensor([[W / 2, H / 2], [0.0, 0.0]], device=device, dtype=dtype), H, W)
        self.assert_close(theta, torch.tensor([0.0, math.pi], device=device, dtype=dtype))
        self.assert_close(phi, torch.tensor([0.0, math.pi / 2], device=device, dtype=dtype))

    @pytest.mark.parametrize("batch_size", BATCH_SIZES)
    def test_cardinality(self, batch_size, device, dtype):
        theta, phi = pixel_to_angles(random_uv(batch_size, 4, 7, device=device, dtype=dtype), H, W)
        assert theta.shape == phi.shape == (batch_size, 4, 7) and theta.dtype == dtype

    def test_exception(self):
        with pytest.raises(ValueError, match="uv: expected shape"):
            pixel_to_angles(torch.zeros(4, 3), H, W)
        with pytest.raises(TypeError, match="uv: expected a floating-point tensor"):
            pixel_to_angles(torch.zeros(4, 2, dtype=torch.int64), H, W)
        with pytest.raises(TypeError, match="uv: expected a torch.Tensor"):
            pixel_to_angles([[1.0, 2.0]], H, W)  # type: ignore[arg-type]
        _check_size_errors(pixel_to_angles, torch.zeros(1, 2))

    def test_gradcheck(self, device):
        self.gradcheck(lambda uv: pixel_to_angles(uv, H, W), (random_uv(2, 3, device=device),))

    def test_dynamo(self, device, dtype):
        self.check_compiled(pixel_to_angles, random_uv(2, 5, device=device, dtype=dtype), H, W)


class TestAnglesToPixel(BaseTester):
    op = staticmethod(angles_to_pixel)

    def test_smoke(self, device, dtype):
        theta = torch.tensor([0.0, math.pi / 2], device=device, dtype=dtype)
        phi = torch.tensor([0.0, -math.pi / 4], device=device, dtype=dtype)
        uv = angles_to_pixel(theta, phi, H, W)
        self.assert_close(uv, torch.tensor([[W / 2, H / 2], [W / 4, 3 * H / 4]], device=device, dtype=dtype))

    def test_inverse_of_pixel_to_angles(self, device, dtype):
        self.skip_low_precision(dtype, "the round trip loses more than the half-precision tolerance at u ~ W")
        uv = random_uv(100, device=device, dtype=dtype)
        self.assert_close(angles_to_pixel(*pixel_to_angles(uv, H, W), H, W), uv, low_tolerance=True)

    @pytest.mark.parametrize("batch_size", BATCH_SIZES)
    def test_cardinality(self, batch_size, device, dtype):
        theta = torch.rand(batch_size, 6, device=device, dtype=dtype) * 6 - 3
        uv = angles_to_pixel(theta, torch.rand_like(theta) - 0.5, H, W)
        assert uv.shape == (batch_size, 6, 2) and uv.dtype == dtype
        assert ((uv[..., 0] >= 0) & (uv[..., 0] < W)).all()  # u wraps into [0, W)

    def test_exception(self):
        with pytest.raises(ValueError, match="phi: expected the shape of theta"):
            angles_to_pixel(torch.zeros(3), torch.zeros(4), H, W)
        with pytest.raises(TypeError, match="theta: expected a floating-point tensor"):
            angles_to_pixel(torch.zeros(3, dtype=torch.int64), torch.zeros(3), H, W)
        with pytest.raises(TypeError, match="phi"):
            angles_to_pixel(torch.zeros(3), 0.5, H, W)  # type: ignore[arg-type]
        _check_size_errors(angles_to_pixel, torch.zeros(1), torch.zeros(1))

    def test_gradcheck(self, device):
        theta = torch.tensor([0.3, -1.2, 2.0], device=device)  # away from the seam (u wraps there)
        self.gradcheck(lambda t, p: angles_to_pixel(t, p, H, W), (theta, torch.tensor([0.1, -0.7, 1.1])))

    def test_dynamo(self, device, dtype):
        theta = torch.rand(2, 5, device=device, dtype=dtype)
        self.check_compiled(angles_to_pixel, theta, theta * 0.5, H, W)


# pixel <-> bearing ------------------------------------------------------------------------------------


class TestPixelToBearing(BaseTester):
    op = staticmethod(pixel_to_bearing)

    def test_smoke(self, device, dtype):
        b = pixel_to_bearing(torch.tensor([[W / 2, H / 2]], device=device, dtype=dtype), H, W)
        self.assert_close(b, torch.tensor([[1.0, 0.0, 0.0]], device=device, dtype=dtype))

    @pytest.mark.parametrize("batch", [1, 2, 3])
    def test_bearing_matches_design_formula(self, batch, dtype):
        self.skip_low_precision(dtype, "checked against float64 numpy to 1e-6")
        uv = torch.rand(batch, 17, 2, dtype=dtype) * torch.tensor([W, H], dtype=dtype)
        b = pixel_to_bearing(uv, H, W)
        assert b.shape == (batch, 17, 3)
        ref = design_bearing(uv[..., 0].numpy(), uv[..., 1].numpy(), W, H)
        np.testing.assert_allclose(b.numpy(), ref, atol=1e-6)
        torch.testing.assert_close(torch.linalg.vector_norm(b, dim=-1), torch.ones(batch, 17, dtype=dtype))

    @pytest.mark.parametrize("batch_size", BATCH_SIZES)
    def test_cardinality(self, batch_size, device, dtype):
        b = pixel_to_bearing(random_uv(batch_size, 3, 4, device=device, dtype=dtype), H, W)
        assert b.shape == (batch_size, 3, 4, 3) and b.dtype == dtype and b.device.type == torch.device(device).type
        self.assert_close(torch.linalg.vector_norm(b, dim=-1), torch.ones(b.shape[:-1], device=device, dtype=dtype))

    def test_exception(self):
        with pytest.raises(ValueError, match="uv"):
            pixel_to_bearing(torch.zeros(4, 3), H, W)
        with pytest.raises(TypeError, match="uv"):
            pixel_to_bearing(np.zeros((1, 2)), H, W)  # type: ignore[arg-type]
        with pytest.raises(TypeError, match="uv: expected a floating-point tensor"):
            pixel_to_bearing(torch.zeros(1, 2, dtype=torch.int32), H, W)
        _check_size_errors(pixel_to_bearing, torch.zeros(1, 2))

    def test_gradcheck(self, device):
        uv = torch.rand(5, 2, dtype=torch.float64, device=device) * torch.tensor([W, H - 2], device=device) + 1
        self.gradcheck(lambda x: pixel_to_bearing(x, H, W), (uv,))

    def test_dynamo(self, device, dtype):
        self.check_compiled(pixel_to_bearing, random_uv(2, 5, device=device, dtype=dtype), H, W)


class TestBearingToPixel(BaseTester):
    op = staticmethod(bearing_to_pixel)

    def test_smoke(self, device, dtype):
        uv = bearing_to_pixel(torch.tensor([[1.0, 0.0, 0.0], [0.0, 2.0, 0.0]], device=device, dtype=dtype), H, W)
        self.assert_close(uv, torch.tensor([[W / 2, H / 2], [W / 4, H / 2]], device=device, dtype=dtype))

    def test_pixel_bearing_round_trip(self, dtype):
        self.skip_low_precision(dtype, "round trip to 2e-4 px")
        uv = torch.rand(1000, 2, dtype=dtype) * torch.tensor([W, H - 2], dtype=dtype)
        uv = uv + torch.tensor([0, 1], dtype=dtype)
        back = bearing_to_pixel(pixel_to_bearing(uv, H, W), H, W)
        torch.testing.assert_close(back, uv, atol=1e-6 if dtype == torch.float64 else 2e-4, rtol=0)

    def test_poles_are_finite(self):
        up = torch.tensor([[0.0, 0.0, 1.0], [0.0, 0.0, -2.0]], dtype=torch.float64, requires_grad=True)
        uv = bearing_to_pixel(up, H, W)
        assert_close(uv[:, 1], torch.tensor([0.0, float(H)], dtype=torch.float64))
        uv.sum().backward()
        assert torch.isfinite(up.grad).all()

    @pytest.mark.parametrize("batch_size", BATCH_SIZES)
    def test_cardinality(self, batch_size, device, dtype):
        uv = bearing_to_pixel(random_points(batch_size, 6, device=device, dtype=dtype), H, W)
        assert uv.shape == (batch_size, 6, 2) and uv.dtype == dtype

    def test_exception(self):
        with pytest.raises(ValueError, match="bearings"):
            bearing_to_pixel(torch.zeros(4, 2), H, W)
        with pytest.raises(TypeError, match="bearings: expected a floating-point tensor"):
            bearing_to_pixel(torch.zeros(4, 3, dtype=torch.int64), H, W)
        _check_size_errors(bearing_to_pixel, torch.zeros(1, 3))

    def test_gradcheck(self, device):
        self.gradcheck(lambda b: bearing_to_pixel(b, H, W), (random_points(4, device=device),))

    def test_dynamo(self, device, dtype):
        self.check_compiled(bearing_to_pixel, random_points(2, 5, device=device, dtype=dtype), H, W)


# points <-> pixels and ranges -------------------------------------------------------------------------


class TestProjectPoints(BaseTester):
    op = staticmethod(project_points)

    def test_smoke(self, device, dtype):
        uv, r = project_points(torch.tensor([[2.0, 0.0, 0.0]], device=device, dtype=dtype), H, W)
        self.assert_close(uv, torch.tensor([[W / 2, H / 2]], device=device, dtype=dtype))
        self.assert_close(r, torch.tensor([2.0], device=device, dtype=dtype))

    def test_points_round_trip(self, dtype):
        self.skip_low_precision(dtype, "round trip to 1e-4 m")
        pts = torch.randn(3, 50, 3, dtype=dtype) * 3
        uv, r = project_points(pts, H, W)
        back = unproject_points(uv, r, H, W)
        torch.testing.assert_close(back, pts, atol=1e-6 if dtype == torch.float64 else 1e-4, rtol=0)
        # The bearings alone (unit range) are the points divided by their range.
        torch.testing.assert_close(pixel_to_bearing(uv, H, W), back / r[..., None])

    @pytest.mark.parametrize("batch_size", BATCH_SIZES)
    def test_cardinality(self, batch_size, device, dtype):
        uv, r = project_points(random_points(batch_size, 2, 5, device=device, dtype=dtype), H, W)
        assert uv.shape == (batch_size, 2, 5, 2) and r.shape == (batch_size, 2, 5)
        assert uv.dtype == r.dtype == dtype

    def test_exception(self):
        with pytest.raises(ValueError, match="points"):
            project_points(torch.zeros(4), H, W)
        with pytest.raises(TypeError, match="points: expected a floating-point tensor"):
            project_points(torch.zeros(4, 3, dtype=torch.int64), H, W)
        _check_size_errors(project_points, torch.ones(1, 3))

    def test_gradcheck(self, device):
        pts = torch.randn(6, 3, dtype=torch.float64) + torch.tensor([2.0, 0.5, 0.0], dtype=torch.float64)
        pts.requires_grad_(True)
        assert torch.autograd.gradcheck(lambda p: project_points(p, H, W)[0], (pts,))
        self.gradcheck(lambda p: project_points(p, H, W), (random_points(2, 3, device=device),))

    def test_dynamo(self, device, dtype):
        self.check_compiled(project_points, random_points(2, 5, device=device, dtype=dtype), H, W)


class TestUnprojectPoints(BaseTester):
    op = staticmethod(unproject_points)

    def test_smoke(self, device, dtype):
        uv = torch.tensor([[W / 2, H / 2], [W / 4, H / 2]], device=device, dtype=dtype)
        pts = unproject_points(uv, torch.tensor([2.0, 3.0], device=device, dtype=dtype), H, W)
        self.assert_close(pts, torch.tensor([[2.0, 0.0, 0.0], [0.0, 3.0, 0.0]], device=device, dtype=dtype))

    @pytest.mark.parametrize("batch_size", BATCH_SIZES)
    def test_cardinality(self, batch_size, device, dtype):
        uv = random_uv(batch_size, 7, device=device, dtype=dtype)
        pts = unproject_points(uv, torch.rand(batch_size, 7, device=device, dtype=dtype) + 1, H, W)
        assert pts.shape == (batch_size, 7, 3) and pts.dtype == dtype

    def test_exception(self):
        with pytest.raises(ValueError, match="ranges"):
            unproject_points(torch.zeros(4, 2), torch.zeros(3), H, W)
        with pytest.raises(ValueError, match="uv"):
            unproject_points(torch.zeros(4, 3), torch.zeros(4), H, W)
        with pytest.raises(TypeError, match="ranges: expected a floating-point tensor"):
            unproject_points(torch.zeros(4, 2), torch.zeros(4, dtype=torch.int64), H, W)
        with pytest.raises(TypeError, match="uv: expected a floating-point tensor"):
            unproject_points(torch.zeros(4, 2, dtype=torch.int64), torch.zeros(4), H, W)
        _check_size_errors(unproject_points, torch.zeros(1, 2), torch.zeros(1))

    def test_gradcheck(self, device):
        uv = random_uv(2, 3, device=device)
        self.gradcheck(lambda x, r: unproject_points(x, r, H, W), (uv, torch.rand(2, 3, device=device) + 0.5))

    def test_dynamo(self, device, dtype):
        uv = random_uv(2, 5, device=device, dtype=dtype)
        self.check_compiled(unproject_points, uv, torch.rand(2, 5, device=device, dtype=dtype), H, W)


# grids ------------------------------------------------------------------------------------------------


class TestPixelGrid(BaseTester):
    no_gradient = "pixel_grid has no tensor input: nothing to differentiate"

    op = staticmethod(pixel_grid)

    def test_smoke(self, device, dtype):
        g = pixel_grid(H, W, device=device, dtype=dtype)
        assert g.shape == (1, H, W, 2) and g.dtype == dtype
        assert g[0, 0, 0].tolist() == [0.5, 0.5] and g[0, 2, 5].tolist() == [5.5, 2.5]

    def test_grids(self):
        g = pixel_grid(H, W, dtype=torch.float64)
        assert g.shape == (1, H, W, 2)
        assert g[0, 0, 0].tolist() == [0.5, 0.5] and g[0, 2, 5].tolist() == [5.5, 2.5]
        b = bearing_grid(H, W, dtype=torch.float64)
        assert b.shape == (1, 3, H, W)
        jj, ii = np.meshgrid(np.arange(W) + 0.5, np.arange(H) + 0.5)
        np.testing.assert_allclose(b[0].permute(1, 2, 0).numpy(), design_bearing(jj, ii, W, H), atol=1e-12)

    @pytest.mark.parametrize("height", [1, 4, 9])
    def test_cardinality(self, height, device, dtype):  # no batch: one grid per image size
        g = pixel_grid(height, 2 * height, device=device, dtype=dtype)
        assert g.shape == (1, height, 2 * height, 2)

    def test_exception(self):
        _check_size_errors(pixel_grid)

    def test_dynamo(self, device, dtype):
        self.check_compiled(lambda: pixel_grid(H, W, device=device, dtype=dtype))


class TestBearingGrid(BaseTester):
    no_gradient = "bearing_grid has no tensor input: nothing to differentiate"

    op = staticmethod(bearing_grid)

    def test_smoke(self, device, dtype):
        b = bearing_grid(H, W, device=device, dtype=dtype)
        assert b.shape == (1, 3, H, W) and b.dtype == dtype
        uv = pixel_grid(H, W, device=device, dtype=dtype)
        self.assert_close(b, pixel_to_bearing(uv, H, W).permute(0, 3, 1, 2))

    def test_default_dtype(self):
        assert bearing_grid(4, 8).dtype == torch.get_default_dtype()

    @pytest.mark.parametrize("height", [1, 4, 9])
    def test_cardinality(self, height, device, dtype):  # no batch: one grid per image size
        assert bearing_grid(height, 2 * height, device=device, dtype=dtype).shape == (1, 3, height, 2 * height)

    def test_exception(self):
        _check_size_errors(bearing_grid)

    def test_dynamo(self, device, dtype):
        self.check_compiled(lambda: bearing_grid(H, W, device=device, dtype=dtype))


# grid_sample coordinates ------------------------------------------------------------------------------


def test_normalized_coordinates(dtype):
    uv = torch.tensor([[0.0, 0.0], [W, H], [W / 2, H / 2]], dtype=dtype)
    n = pixel_to_normalized(uv, H, W)
    assert_close(n, torch.tensor([[-1.0, -1.0], [1.0, 1.0], [0.0, 0.0]], dtype=dtype))
    assert_close(normalized_to_pixel(n, H, W), uv)
    # Resolution-free coordinates of a direction agree with pixel -> normalised at any 2:1 size.
    d = torch.randn(20, 3, dtype=dtype)
    for h in (8, 32, 100):
        assert_close(
            bearing_to_normalized(d),
            pixel_to_normalized(bearing_to_pixel(d, h, 2 * h), h, 2 * h),
            atol=1e-5 if dtype in (torch.float32, torch.float64) else 2e-2,
            rtol=0,
        )


class TestPixelToNormalized(BaseTester):
    op = staticmethod(pixel_to_normalized)

    def test_smoke(self, device, dtype):
        uv = torch.tensor([[0.0, 0.0], [W / 2, H / 2]], device=device, dtype=dtype)
        self.assert_close(
            pixel_to_normalized(uv, H, W), torch.tensor([[-1.0, -1.0], [0.0, 0.0]], device=device).to(dtype)
        )

    @pytest.mark.parametrize("batch_size", BATCH_SIZES)
    def test_cardinality(self, batch_size, device, dtype):
        n = pixel_to_normalized(random_uv(batch_size, 2, 3, device=device, dtype=dtype), H, W)
        assert n.shape == (batch_size, 2, 3, 2) and n.dtype == dtype

    def test_exception(self):
        with pytest.raises(ValueError, match="uv"):
            pixel_to_normalized(torch.zeros(3), H, W)
        with pytest.raises(TypeError, match="uv: expected a floating-point tensor"):
            pixel_to_normalized(torch.zeros(3, 2, dtype=torch.int64), H, W)

    def test_gradcheck(self, device):
        self.gradcheck(lambda uv: pixel_to_normalized(uv, H, W), (random_uv(3, device=device),))

    def test_dynamo(self, device, dtype):
        self.check_compiled(pixel_to_normalized, random_uv(2, 5, device=device, dtype=dtype), H, W)


class TestNormalizedToPixel(BaseTester):
    op = staticmethod(normalized_to_pixel)

    def test_smoke(self, device, dtype):
        grid = torch.tensor([[-1.0, -1.0], [0.0, 0.0], [1.0, 1.0]], device=device, dtype=dtype)
        expected = torch.tensor([[0.0, 0.0], [W / 2, H / 2], [W, H]], device=device, dtype=dtype)
        self.assert_close(normalized_to_pixel(grid, H, W), expected)

    @pytest.mark.parametrize("batch_size", BATCH_SIZES)
    def test_cardinality(self, batch_size, device, dtype):
        uv = normalized_to_pixel(torch.rand(batch_size, 4, 2, device=device, dtype=dtype) * 2 - 1, H, W)
        assert uv.shape == (batch_size, 4, 2) and uv.dtype == dtype

    def test_exception(self):
        with pytest.raises(ValueError, match="grid"):
            normalized_to_pixel(torch.zeros(3, 3), H, W)
        with pytest.raises(TypeError, match="grid: expected a floating-point tensor"):
            normalized_to_pixel(torch.zeros(3, 2, dtype=torch.int64), H, W)

    def test_gradcheck(self, device):
        self.gradcheck(lambda g: normalized_to_pixel(g, H, W), (torch.rand(3, 2, device=device) * 2 - 1,))

    def test_dynamo(self, device, dtype):
        self.check_compiled(normalized_to_pixel, torch.rand(2, 5, 2, device=device, dtype=dtype), H, W)


class TestBearingToNormalized(BaseTester):
    op = staticmethod(bearing_to_normalized)

    def test_smoke(self, device, dtype):
        g = bearing_to_normalized(torch.tensor([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0]], device=device, dtype=dtype))
        self.assert_close(g, torch.tensor([[0.0, 0.0], [0.0, -1.0]], device=device, dtype=dtype))

    @pytest.mark.parametrize("batch_size", BATCH_SIZES)
    def test_cardinality(self, batch_size, device, dtype):
        g = bearing_to_normalized(random_points(batch_size, 3, 2, device=device, dtype=dtype))
        assert g.shape == (batch_size, 3, 2, 2) and g.dtype == dtype
        assert (g.abs() <= 1).all()

    def test_exception(self):
        with pytest.raises(ValueError, match="bearings"):
            bearing_to_normalized(torch.zeros(3, 2))
        with pytest.raises(TypeError, match="bearings: expected a floating-point tensor"):
            bearing_to_normalized(torch.zeros(3, 3, dtype=torch.int64))

    def test_gradcheck(self, device):
        self.gradcheck(bearing_to_normalized, (random_points(2, 3, device=device),))

    def test_dynamo(self, device, dtype):
        self.check_compiled(bearing_to_normalized, random_points(2, 5, device=device, dtype=dtype))
