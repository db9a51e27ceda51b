"""SE(3) helpers, and the per-op contract of each."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from geometry_base import BaseTester

from layoutmvs.geometry import check_se3, invert_pose, relative_pose, se3_exp, transform_points, yaw_pose

BATCH_SIZES = [1, 2, 5]


def _poses(*shape: int, device=None, dtype=torch.float32) -> torch.Tensor:
    """Random rigid transforms ``(*shape, 4, 4)`` (built in float64, then cast)."""
    n = math.prod(shape)
    return se3_exp(torch.randn(n, 6, dtype=torch.float64)).reshape(*shape, 4, 4).to(device, dtype)


@pytest.mark.parametrize("batch", [1, 2, 3])
def test_relative_pose_matches_numpy(batch, dtype):
    BaseTester.skip_low_precision(dtype, "checked against numpy to 1e-5")
    gen = torch.Generator().manual_seed(batch)
    src = se3_exp(torch.randn(batch * 2, 6, generator=gen, dtype=dtype)).reshape(batch, 2, 4, 4)
    ref = se3_exp(torch.randn(batch, 6, generator=gen, dtype=dtype))
    rel = relative_pose(src, ref)
    assert rel.shape == (batch, 2, 4, 4) and rel.dtype == dtype
    for b in range(batch):
        for k in range(2):
            expected = np.linalg.inv(src[b, k].numpy()) @ ref[b].numpy()
            np.testing.assert_allclose(rel[b, k].numpy(), expected, atol=1e-5)


def test_yaw_pose_hand_case():
    T = yaw_pose(torch.tensor(math.pi / 2), torch.tensor([1.0, 2.0, 1.5]))
    # Camera +x axis turns to world +y; the centre is the translation.
    torch.testing.assert_close(T[:3, 0], torch.tensor([0.0, 1.0, 0.0]), atol=1e-7, rtol=0)
    torch.testing.assert_close(T @ torch.tensor([1.0, 0.0, 0.0, 1.0]), torch.tensor([1.0, 3.0, 1.5, 1.0]))
    check_se3(T, "T")


def test_invert_pose():
    T = se3_exp(torch.randn(4, 6, dtype=torch.float64))
    torch.testing.assert_close(invert_pose(T) @ T, torch.eye(4, dtype=torch.float64).expand(4, 4, 4))


def test_relative_pose_names_bad_pose():
    scaled = torch.eye(4)
    scaled[0, 0] = 1.1
    with pytest.raises(ValueError, match="T_world_src"):
        relative_pose(scaled[None, None], torch.eye(4)[None])


class TestInvertPose(BaseTester):
    op = staticmethod(invert_pose)

    def test_smoke(self, device, dtype):
        T = yaw_pose(torch.tensor(0.0), torch.tensor([1.0, 2.0, 3.0])).to(device, dtype)
        expected = yaw_pose(torch.tensor(0.0), torch.tensor([-1.0, -2.0, -3.0])).to(device, dtype)
        self.assert_close(invert_pose(T), expected)

    @pytest.mark.parametrize("batch_size", BATCH_SIZES)
    def test_cardinality(self, batch_size, device, dtype):
        T = _poses(batch_size, 2, device=device, dtype=dtype)
        inv = invert_pose(T)
        assert inv.shape == (batch_size, 2, 4, 4) and inv.dtype == dtype
        eye = torch.eye(4, device=device, dtype=dtype).expand_as(T)
        self.assert_close(inv @ T, eye, low_tolerance=True)

    def test_exception(self):
        with pytest.raises(ValueError, match="T: expected shape"):
            invert_pose(torch.eye(3))
        with pytest.raises(ValueError, match="T: not an SE\\(3\\) pose"):
            invert_pose(2 * torch.eye(4))
        with pytest.raises(TypeError, match="T: expected a floating-point tensor"):
            invert_pose(torch.eye(4, dtype=torch.int64))

    def test_gradcheck(self, device):
        self.gradcheck(lambda x: invert_pose(se3_exp(x)), (torch.randn(2, 6, device=device),))

    def test_dynamo(self, device, dtype):
        self.check_compiled(invert_pose, _poses(3, device=device, dtype=dtype))


class TestRelativePose(BaseTester):
    op = staticmethod(relative_pose)

    def test_smoke(self, device, dtype):
        T = _poses(1, device=device, dtype=dtype)
        rel = relative_pose(T[:, None], T)
        self.assert_close(rel, torch.eye(4, device=device, dtype=dtype)[None, None], low_tolerance=True)

    @pytest.mark.parametrize("batch_size", BATCH_SIZES)
    def test_cardinality(self, batch_size, device, dtype):
        rel = relative_pose(
            _poses(batch_size, 3, device=device, dtype=dtype), _poses(batch_size, device=device, dtype=dtype)
        )
        assert rel.shape == (batch_size, 3, 4, 4) and rel.dtype == dtype

    def test_exception(self):
        with pytest.raises(ValueError, match="T_world_src: expected shape"):
            relative_pose(torch.eye(4)[None], torch.eye(4)[None])
        with pytest.raises(ValueError, match="T_world_ref: expected shape"):
            relative_pose(torch.eye(4)[None, None], torch.eye(4)[None].repeat(2, 1, 1))
        with pytest.raises(ValueError, match="T_world_ref: not an SE"):
            relative_pose(torch.eye(4)[None, None], 2 * torch.eye(4)[None])
        with pytest.raises(TypeError, match="T_world_src: expected a floating-point tensor"):
            relative_pose(torch.eye(4, dtype=torch.int64)[None, None], torch.eye(4)[None])

    def test_gradcheck(self, device):
        xi = torch.randn(1, 6, device=device)
        self.gradcheck(
            lambda a, b: relative_pose(se3_exp(a)[:, None], se3_exp(b)), (xi, torch.randn(1, 6, device=device))
        )

    def test_dynamo(self, device, dtype):
        self.check_compiled(
            relative_pose, _poses(2, 3, device=device, dtype=dtype), _poses(2, device=device, dtype=dtype)
        )


class TestSe3Exp(BaseTester):
    op = staticmethod(se3_exp)

    def test_smoke(self, device, dtype):
        xi = torch.tensor([[1.0, 2.0, 3.0, 0.0, 0.0, 0.0]], device=device, dtype=dtype)  # a pure translation
        expected = torch.eye(4, device=device, dtype=dtype)[None].clone()
        expected[0, :3, 3] = xi[0, :3]
        self.assert_close(se3_exp(xi), expected)
        assert not se3_exp(xi).requires_grad  # a constant twist gives a constant pose

    @pytest.mark.parametrize("batch_size", BATCH_SIZES)
    def test_cardinality(self, batch_size, device, dtype):
        T = se3_exp(torch.randn(batch_size, 6, device=device, dtype=dtype))
        assert T.shape == (batch_size, 4, 4) and T.dtype == dtype
        check_se3(T, "T")

    def test_exception(self):
        with pytest.raises(ValueError, match="xi: expected shape"):
            se3_exp(torch.zeros(6))
        with pytest.raises(TypeError, match="xi: expected a floating-point tensor"):
            se3_exp(torch.zeros(1, 6, dtype=torch.int64))

    def test_gradcheck(self, device):
        self.gradcheck(se3_exp, (torch.randn(3, 6, device=device),))

    def test_dynamo(self, device, dtype):
        self.check_compiled(se3_exp, torch.randn(2, 6, device=device, dtype=dtype))


class TestTransformPoints(BaseTester):
    op = staticmethod(transform_points)

    def test_smoke(self, device, dtype):
        T = yaw_pose(torch.tensor(math.pi / 2), torch.tensor([1.0, 0.0, 0.0])).to(device, dtype)
        pts = torch.tensor([[1.0, 0.0, 2.0]], device=device, dtype=dtype)
        self.assert_close(transform_points(T, pts), torch.tensor([[1.0, 1.0, 2.0]], device=device, dtype=dtype))

    @pytest.mark.parametrize("batch_size", BATCH_SIZES)
    def test_cardinality(self, batch_size, device, dtype):
        T = _poses(batch_size, device=device, dtype=dtype)
        pts = torch.randn(batch_size, 7, 3, device=device, dtype=dtype)
        out = transform_points(T, pts)
        assert out.shape == (batch_size, 7, 3) and out.dtype == dtype
        expected = pts @ T[:, :3, :3].transpose(-1, -2) + T[:, None, :3, 3]
        self.assert_close(out, expected, low_tolerance=True)
        # one transform applies to points of any leading shape
        assert transform_points(T[0], pts[:, :2]).shape == (batch_size, 2, 3)

    def test_exception(self):
        with pytest.raises(ValueError, match="trans_01: expected shape"):
            transform_points(torch.eye(3)[None], torch.zeros(1, 2, 3))
        with pytest.raises(ValueError, match="points_1: expected shape"):
            transform_points(torch.eye(4)[None], torch.zeros(1, 2, 2))
        with pytest.raises(ValueError, match="points_1: expected a leading batch of 2"):
            transform_points(torch.eye(4)[None].repeat(2, 1, 1), torch.zeros(3, 5, 3))
        with pytest.raises(TypeError, match="points_1: expected a floating-point tensor"):
            transform_points(torch.eye(4)[None], torch.zeros(1, 2, 3, dtype=torch.int64))

    def test_gradcheck(self, device):
        self.gradcheck(transform_points, (_poses(2, device=device), torch.randn(2, 4, 3, device=device)))

    def test_dynamo(self, device, dtype):
        self.check_compiled(
            transform_points, _poses(2, device=device, dtype=dtype), torch.randn(2, 5, 3, device=device, dtype=dtype)
        )


class TestYawPose(BaseTester):
    op = staticmethod(yaw_pose)

    def test_smoke(self, device, dtype):
        T = yaw_pose(
            torch.tensor(0.0, device=device, dtype=dtype), torch.tensor([1.0, 2.0, 3.0], device=device, dtype=dtype)
        )
        expected = torch.eye(4, device=device, dtype=dtype).clone()
        expected[:3, 3] = torch.tensor([1.0, 2.0, 3.0])
        self.assert_close(T, expected)

    @pytest.mark.parametrize("batch_size", BATCH_SIZES)
    def test_cardinality(self, batch_size, device, dtype):
        T = yaw_pose(
            torch.rand(batch_size, 3, device=device, dtype=dtype),
            torch.rand(batch_size, 3, 3, device=device, dtype=dtype),
        )
        assert T.shape == (batch_size, 3, 4, 4) and T.dtype == dtype
        check_se3(T, "T")

    def test_exception(self):
        with pytest.raises(ValueError, match="yaw: expected shape"):
            yaw_pose(torch.zeros(2), torch.zeros(3, 3))
        with pytest.raises(ValueError, match="translation: expected shape"):
            yaw_pose(torch.zeros(2), torch.zeros(2, 2))
        with pytest.raises(TypeError, match="yaw: expected a floating-point tensor"):
            yaw_pose(torch.zeros(2, dtype=torch.int64), torch.zeros(2, 3))

    def test_gradcheck(self, device):
        self.gradcheck(yaw_pose, (torch.rand(3, device=device), torch.rand(3, 3, device=device)))

    def test_dynamo(self, device, dtype):
        self.check_compiled(
            yaw_pose, torch.rand(2, device=device, dtype=dtype), torch.rand(2, 3, device=device, dtype=dtype)
        )
