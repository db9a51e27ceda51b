"""Planes in the (n, d) convention, against hand-computed cases."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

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
    torch.testing.assert_close(rng, torch.tensor([1.5 * math.sqrt(2), 1.5, 0.0, 0.0], dtype=dtype))
    assert ok.tolist() == [True, True, False, False]


def test_ray_plane_range_gradient_is_finite_where_invalid():
    b = torch.tensor([[1.0, 0.0, 0.0]], dtype=torch.float64, requires_grad=True)
    n = torch.tensor([[0.0, 0.0, -1.0]], dtype=torch.float64)
    rng, ok = ray_plane_range(b, n, torch.tensor([1.0], dtype=torch.float64))
    rng.sum().backward()
    assert torch.isfinite(b.grad).all() and not ok.any()


def test_transform_plane_against_transformed_points(dtype):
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
