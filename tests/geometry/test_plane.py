"""Planes in the (n, d) convention, against hand-computed cases, and the per-op contract of every plane op."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from geometry_base import BaseTester, assert_close, tolerance

from layoutmvs.geometry import (
    plane_from_points,
    point_plane_distance,
    ray_plane_range,
    se3_exp,
    transform_plane,
    yaw_pose,
)


def test_ray_plane_range_hand_cases(dtype):
    s = 1 / math.sqrt(2)
    bearings = torch.tensor([[s, 0, -s], [0, 0, -1], [1, 0, 0], [0, 0, 1]], dtype=dtype)
    floor_n = torch.tensor([0.0, 0.0, -1.0], dtype=dtype)
    rng, ok = ray_plane_range(bearings, floor_n, torch.tensor(1.5, dtype=dtype))
    # 45 degrees down to a floor 1.5 m below: 1.5 * sqrt(2); straight down: 1.5; horizontal and up never hit.
    assert_close(rng, torch.tensor([1.5 * math.sqrt(2), 1.5, 0.0, 0.0], dtype=dtype))
    assert ok.tolist() == [True, True, False, False]


def test_ray_plane_range_gradient_is_finite_where_invalid():
    b = torch.tensor([[1.0, 0.0, 0.0]], dtype=torch.float64, requires_grad=True)
    n = torch.tensor([[0.0, 0.0, -1.0]], dtype=torch.float64)
    rng, ok = ray_plane_range(b, n, torch.tensor([1.0], dtype=torch.float64))
    rng.sum().backward()
    assert torch.isfinite(b.grad).all() and not ok.any()


def test_transform_plane_against_transformed_points(dtype):
    BaseTester.skip_low_precision(dtype, "checked against numpy to 1e-5")
    gen = torch.Generator().manual_seed(3)
    B, N = 3, 4
    n = torch.nn.functional.normalize(torch.randn(B, N, 3, generator=gen, dtype=dtype), dim=-1)
    d = torch.rand(B, N, generator=gen, dtype=dtype) * 3 + 0.5
    T = se3_exp(torch.randn(B, 6, generator=gen, dtype=dtype))
    n_b, d_b = transform_plane(n, d, T)
    # Independent check with numpy: points on each plane in A, mapped with T, must satisfy n_b . X = d_b.
    Tn = T.numpy()
    for bi in range(B):
        for j in range(N):
            nj = n[bi, j].numpy()
            tangent = np.cross(nj, [0.3, 0.5, 0.8])
            tangent2 = np.cross(nj, tangent)
            pts = nj * d[bi, j].item() + np.outer([0.0, 1.0, -2.0], tangent) + np.outer([1.0, 0.0, 0.5], tangent2)
            pts_b = pts @ Tn[bi, :3, :3].T + Tn[bi, :3, 3]
            resid = pts_b @ n_b[bi, j].numpy() - d_b[bi, j].item()
            np.testing.assert_allclose(resid, 0.0, atol=1e-5)
    torch.testing.assert_close(torch.linalg.vector_norm(n_b, dim=-1), torch.ones(B, N, dtype=dtype))


def test_transform_plane_yaw_hand_case():
    # Floor 1.5 m below camera A; camera B is 0.4 m higher (X_B = X_A - (0,0,0.4)) -> floor 1.9 m below B.
    T_b_a = yaw_pose(torch.tensor([0.7]), torch.tensor([[0.2, -1.0, -0.4]]))
    n_b, d_b = transform_plane(torch.tensor([[[0.0, 0.0, -1.0]]]), torch.tensor([[1.5]]), T_b_a)
    torch.testing.assert_close(d_b, torch.tensor([[1.9]]))
    torch.testing.assert_close(n_b, torch.tensor([[[0.0, 0.0, -1.0]]]))


def test_transform_plane_gradcheck():
    n = torch.nn.functional.normalize(torch.randn(1, 2, 3, dtype=torch.float64), dim=-1)
    d = torch.rand(1, 2, dtype=torch.float64, requires_grad=True)
    xi = torch.randn(1, 6, dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(lambda dd, x: transform_plane(n, dd, se3_exp(x)), (d, xi))


@pytest.mark.parametrize("batch", [1, 2, 3])
def test_plane_from_points(batch):
    gen = torch.Generator().manual_seed(batch)
    n = torch.nn.functional.normalize(torch.randn(batch, 3, generator=gen, dtype=torch.float64), dim=-1)
    d = torch.rand(batch, generator=gen, dtype=torch.float64) + 1.0
    # Points on the plane n . X = d plus tiny noise.
    raw = torch.randn(batch, 50, 3, generator=gen, dtype=torch.float64) * 2
    on = raw - ((raw * n[:, None]).sum(-1, keepdim=True) - d[:, None, None]) * n[:, None]
    on = on + 1e-4 * torch.randn(on.shape, generator=gen, dtype=torch.float64)
    n_fit, d_fit = plane_from_points(on)
    torch.testing.assert_close(n_fit, n, atol=1e-3, rtol=0)  # oriented: d > 0 fixes the sign
    torch.testing.assert_close(d_fit, d, atol=1e-3, rtol=0)
    assert point_plane_distance(on, n_fit[:, None], d_fit[:, None]).abs().max() < 1e-3


def test_bad_input():
    with pytest.raises(ValueError, match="normals"):
        transform_plane(torch.tensor([[[0.0, 0.0, 2.0]]]), torch.tensor([[1.0]]), torch.eye(4)[None])
    with pytest.raises(ValueError, match="T_b_a"):
        bad = torch.eye(4)[None].clone()
        bad[0, 0, 0] = 2.0
        transform_plane(torch.tensor([[[0.0, 0.0, 1.0]]]), torch.tensor([[1.0]]), bad)
    with pytest.raises(ValueError, match="distances"):
        transform_plane(torch.tensor([[[0.0, 0.0, 1.0]]]), torch.tensor([1.0]), torch.eye(4)[None])
    with pytest.raises(ValueError, match="points"):
        plane_from_points(torch.zeros(1, 2, 3))
    with pytest.raises(ValueError, match="bearings"):
        ray_plane_range(torch.zeros(3, 2), torch.zeros(3, 3), torch.ones(3))


BATCH_SIZES = [1, 2, 5]


def _unit(*shape: int, device=None, dtype=torch.float32) -> torch.Tensor:
    return torch.nn.functional.normalize(torch.randn(*shape, 3, dtype=torch.float64), dim=-1).to(device, dtype)


def _poses(batch: int, device=None, dtype=torch.float32) -> torch.Tensor:
    return yaw_pose(torch.rand(batch, dtype=torch.float64) * 6, torch.randn(batch, 3, dtype=torch.float64)).to(
        device, dtype
    )


class TestRayPlaneRange(BaseTester):
    op = staticmethod(ray_plane_range)

    def test_smoke(self, device, dtype):
        b = torch.tensor([[0.0, 0.0, -1.0], [0.0, 0.0, 1.0]], device=device, dtype=dtype)
        n = torch.tensor([0.0, 0.0, -1.0], device=device, dtype=dtype)
        rng, ok = ray_plane_range(b, n, torch.tensor(2.0, device=device, dtype=dtype))
        self.assert_close(rng, torch.tensor([2.0, 0.0], device=device, dtype=dtype))
        assert ok.tolist() == [True, False] and ok.dtype == torch.bool

    @pytest.mark.parametrize("batch_size", BATCH_SIZES)
    def test_cardinality(self, batch_size, device, dtype):
        b, n = _unit(batch_size, 7, device=device, dtype=dtype), _unit(batch_size, 1, device=device, dtype=dtype)
        rng, ok = ray_plane_range(b, n, torch.ones(batch_size, 1, device=device, dtype=dtype))
        assert rng.shape == ok.shape == (batch_size, 7) and rng.dtype == dtype
        assert (rng[~ok] == 0).all() and (rng[ok] >= 1 - 1e-2).all()  # d / cos >= d

    def test_exception(self):
        with pytest.raises(ValueError, match="bearings"):
            ray_plane_range(torch.zeros(3, 2), torch.zeros(3, 3), torch.ones(3))
        with pytest.raises(ValueError, match="normals"):
            ray_plane_range(torch.zeros(3, 3), torch.zeros(3, 4), torch.ones(3))
        with pytest.raises(TypeError, match="distances: expected a floating-point tensor"):
            ray_plane_range(torch.zeros(3, 3), torch.zeros(3, 3), torch.ones(3, dtype=torch.int64))
        with pytest.raises(TypeError, match="distances: expected a torch.Tensor"):
            ray_plane_range(torch.zeros(3, 3), torch.zeros(3, 3), 1.0)  # type: ignore[arg-type]

    def test_gradcheck(self, device):
        b = _unit(4, device=device)
        n = -b + 0.1 * torch.randn(4, 3, device=device)  # rays meet their planes (n . b > 0 after the flip)
        n = torch.nn.functional.normalize(-n, dim=-1)
        self.gradcheck(lambda *x: ray_plane_range(*x)[0], (b, n, torch.rand(4, device=device) + 1))

    def test_dynamo(self, device, dtype):
        b, n = _unit(2, 5, device=device, dtype=dtype), _unit(2, 5, device=device, dtype=dtype)
        self.check_compiled(ray_plane_range, b, n, torch.ones(2, 5, device=device, dtype=dtype))


class TestTransformPlane(BaseTester):
    op = staticmethod(transform_plane)

    def test_smoke(self, device, dtype):
        n_b, d_b = transform_plane(
            torch.tensor([[[0.0, 0.0, -1.0]]], device=device, dtype=dtype),
            torch.tensor([[1.5]], device=device, dtype=dtype),
            torch.eye(4, device=device, dtype=dtype)[None],
        )
        self.assert_close(n_b, torch.tensor([[[0.0, 0.0, -1.0]]], device=device, dtype=dtype))
        self.assert_close(d_b, torch.tensor([[1.5]], device=device, dtype=dtype))

    @pytest.mark.parametrize("batch_size", BATCH_SIZES)
    def test_cardinality(self, batch_size, device, dtype):
        n = _unit(batch_size, 6, device=device, dtype=dtype)
        n_b, d_b = transform_plane(
            n, torch.rand(batch_size, 6, device=device, dtype=dtype), _poses(batch_size, device, dtype)
        )
        assert n_b.shape == (batch_size, 6, 3) and d_b.shape == (batch_size, 6) and n_b.dtype == dtype

    def test_exception(self):
        n, d, T = torch.tensor([[[0.0, 0.0, 1.0]]]), torch.tensor([[1.0]]), torch.eye(4)[None]
        with pytest.raises(ValueError, match="normals: expected shape"):
            transform_plane(n[0], d, T)
        with pytest.raises(ValueError, match="T_b_a: expected shape"):
            transform_plane(n, d, torch.eye(4)[None].repeat(2, 1, 1))
        with pytest.raises(TypeError, match="distances: expected a floating-point tensor"):
            transform_plane(n, d.long(), T)
        with pytest.raises(TypeError, match="T_b_a: expected a floating-point tensor"):
            transform_plane(n, d, T.long())

    def test_gradcheck(self, device):
        n = _unit(1, 2, device=device, dtype=torch.float64)
        xi = torch.randn(1, 6, dtype=torch.float64, device=device)
        # the normals stay fixed: transform_plane checks that they are unit vectors
        self.gradcheck(lambda dd, x: transform_plane(n, dd, se3_exp(x)), (torch.rand(1, 2, device=device), xi))

    def test_dynamo(self, device, dtype):
        n = _unit(2, 3, device=device, dtype=dtype)
        self.check_compiled(transform_plane, n, torch.rand(2, 3, device=device, dtype=dtype), _poses(2, device, dtype))


class TestPlaneFromPoints(BaseTester):
    op = staticmethod(plane_from_points)

    @staticmethod
    def _points(batch: int, device=None, dtype=torch.float32):
        gen = torch.Generator().manual_seed(batch)
        n = torch.nn.functional.normalize(torch.randn(batch, 3, generator=gen, dtype=torch.float64), dim=-1)
        d = torch.rand(batch, generator=gen, dtype=torch.float64) + 1.0
        raw = torch.randn(batch, 20, 3, generator=gen, dtype=torch.float64) * 2
        on = raw - ((raw * n[:, None]).sum(-1, keepdim=True) - d[:, None, None]) * n[:, None]
        return on.to(device, dtype), n.to(device, dtype), d.to(device, dtype)

    def test_smoke(self, device, dtype):
        pts = torch.tensor([[[0.0, 0.0, -1.0], [1.0, 0.0, -1.0], [0.0, 1.0, -1.0], [1.0, 1.0, -1.0]]])
        n, d = plane_from_points(pts.to(device, dtype))
        self.assert_close(n, torch.tensor([[0.0, 0.0, -1.0]], device=device, dtype=dtype), low_tolerance=True)
        self.assert_close(d, torch.tensor([1.0], device=device, dtype=dtype), low_tolerance=True)

    @pytest.mark.parametrize("batch_size", BATCH_SIZES)
    def test_cardinality(self, batch_size, device, dtype):
        pts, n_true, d_true = self._points(batch_size, device, dtype)
        n, d = plane_from_points(pts)
        assert n.shape == (batch_size, 3) and d.shape == (batch_size,) and n.dtype == dtype
        assert (d >= 0).all()
        self.assert_close(n, n_true, atol=max(1e-4, tolerance(dtype)[1]), rtol=0)

    def test_exception(self):
        with pytest.raises(ValueError, match="points"):
            plane_from_points(torch.zeros(1, 2, 3))
        with pytest.raises(ValueError, match="points: expected shape"):
            plane_from_points(torch.zeros(5, 3))
        with pytest.raises(TypeError, match="points: expected a floating-point tensor"):
            plane_from_points(torch.zeros(1, 5, 3, dtype=torch.int64))

    def test_gradcheck(self, device):
        pts, _, _ = self._points(2, device, torch.float64)
        pts = pts + 1e-2 * torch.randn_like(pts)  # a noisy fit: distinct singular values
        self.gradcheck(plane_from_points, (pts[:, :6],))

    def test_dynamo(self, device, dtype):
        pts, _, _ = self._points(2, device, dtype)
        self.check_compiled(plane_from_points, pts)


class TestPointPlaneDistance(BaseTester):
    op = staticmethod(point_plane_distance)

    def test_smoke(self, device, dtype):
        pts = torch.tensor([[0.0, 0.0, -2.0], [1.0, 1.0, 0.0]], device=device, dtype=dtype)
        n = torch.tensor([0.0, 0.0, -1.0], device=device, dtype=dtype)
        dist = point_plane_distance(pts, n, torch.tensor(1.5, device=device, dtype=dtype))
        self.assert_close(dist, torch.tensor([0.5, -1.5], device=device, dtype=dtype))

    @pytest.mark.parametrize("batch_size", BATCH_SIZES)
    def test_cardinality(self, batch_size, device, dtype):
        pts = torch.randn(batch_size, 9, 3, device=device, dtype=dtype)
        dist = point_plane_distance(
            pts, _unit(batch_size, 1, device=device, dtype=dtype), torch.ones(batch_size, 1, device=device, dtype=dtype)
        )
        assert dist.shape == (batch_size, 9) and dist.dtype == dtype

    def test_exception(self):
        with pytest.raises(ValueError, match="points"):
            point_plane_distance(torch.zeros(3, 2), torch.zeros(3, 3), torch.ones(3))
        with pytest.raises(ValueError, match="normals"):
            point_plane_distance(torch.zeros(3, 3), torch.zeros(3, 2), torch.ones(3))
        with pytest.raises(TypeError, match="distances: expected a floating-point tensor"):
            point_plane_distance(torch.zeros(3, 3), torch.zeros(3, 3), torch.ones(3, dtype=torch.int64))

    def test_gradcheck(self, device):
        self.gradcheck(
            point_plane_distance,
            (torch.randn(4, 3, device=device), _unit(4, device=device), torch.rand(4, device=device)),
        )

    def test_dynamo(self, device, dtype):
        self.check_compiled(
            point_plane_distance,
            torch.randn(2, 4, 3, device=device, dtype=dtype),
            _unit(2, 4, device=device, dtype=dtype),
            torch.rand(2, 4, device=device, dtype=dtype),
        )
