"""SE(3) helpers and the pose check."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from layoutmvs.geometry import check_se3, invert_pose, relative_pose, se3_exp, yaw_pose


@pytest.mark.parametrize("batch", [1, 2, 3])
def test_relative_pose_matches_numpy(batch, dtype):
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


def test_check_se3_rejects_and_names_argument():
    good = torch.eye(4)
    check_se3(good, "pose")
    scaled = good.clone()
    scaled[0, 0] = 1.1
    with pytest.raises(ValueError, match="pose: not an SE\\(3\\) pose: rotation block is not orthonormal"):
        check_se3(scaled, "pose")
    mirror = torch.diag(torch.tensor([1.0, -1.0, 1.0, 1.0]))
    with pytest.raises(ValueError, match="pose: .*determinant"):
        check_se3(mirror, "pose")
    last = good.clone()
    last[3, 0] = 0.5
    with pytest.raises(ValueError, match="pose: .*last row"):
        check_se3(last, "pose")
    with pytest.raises(ValueError, match="pose: expected shape"):
        check_se3(torch.eye(3), "pose")
    nan = good.clone()
    nan[0, 3] = float("nan")
    with pytest.raises(ValueError, match="pose: pose contains NaN"):
        check_se3(nan, "pose")
    with pytest.raises(TypeError, match="pose"):
        check_se3(torch.eye(4, dtype=torch.int64), "pose")
    with pytest.raises(ValueError, match="T_world_src"):
        relative_pose(scaled[None, None], good[None])
