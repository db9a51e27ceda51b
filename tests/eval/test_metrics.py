"""Metrics on hand-computed cases."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from layoutmvs.geometry import yaw_pose
from layoutmvs.metrics import coherency, corner_error, delta1, depth_rmse, iou_2d, iou_3d, scale_error

BOX = np.array([[0.0, 0.0], [4.0, 0.0], [4.0, 3.0], [0.0, 3.0]])


def test_depth_rmse_and_delta1_hand_case():
    gt = torch.full((4, 8), 2.0)
    pred = gt + 0.1
    pred[0, 0] = 2.0 + 0.1 * math.sqrt(32)  # one pixel off by sqrt(0.32) m; the other 30 known ones by 0.1 m
    gt[1, 1] = 0.0  # unknown: ignored
    expected = math.sqrt((30 * 0.01 + 0.32) / 31)
    assert depth_rmse(pred, gt) == pytest.approx(expected, rel=1e-6)
    assert delta1(pred, gt) == pytest.approx(30 / 31)  # 2.0 + 0.566 is off by > 25 %
    assert delta1(gt * 1.3 + (gt == 0), gt) == 0.0


def test_box_seen_at_the_wrong_camera_height():
    # A 4 x 3 x 2.8 m box seen from (2, 1.5) at 1.5 m; a monocular method that assumes 1.6 m scales the
    # whole layout about the camera by 1.6 / 1.5.
    s = 1.6 / 1.5
    c = np.array([2.0, 1.5])
    pred = (BOX - c) * s + c
    assert scale_error(1.6, 1.5) == pytest.approx(0.1)
    area_pred = 12.0 * s * s
    assert iou_2d(pred, BOX) == pytest.approx(12.0 / area_pred)
    floor_pred, ceil_pred = 1.5 - 1.6, 1.5 + 1.3 * s
    vol_gt = 12.0 * 2.8
    vol_pred = area_pred * (ceil_pred - floor_pred)
    assert iou_3d(pred, floor_pred, ceil_pred, BOX, 0.0, 2.8) == pytest.approx(vol_gt / vol_pred)
    assert iou_3d(BOX, 0.0, 2.8, BOX + 10, 0.0, 2.8) == 0.0


def test_coherency_hand_cases():
    H, W = 16, 32
    r = torch.full((H, W), 2.0, dtype=torch.float64)
    T = yaw_pose(torch.tensor(0.3, dtype=torch.float64), torch.tensor([1.0, 2.0, 1.5], dtype=torch.float64))
    # Same camera, ranges 0.1 m apart along the same rays: every pair is 0.1 m apart.
    assert coherency(r, r + 0.1, T, T) == pytest.approx(0.1, abs=1e-9)
    # Two views of one sphere of radius 2 around the reference: the source (0.5 m away) sees the same points
    # when its range is the distance to the sphere along its rays; bilinear sampling of that smooth map
    # leaves a small error only.
    T_src = yaw_pose(torch.tensor(1.0, dtype=torch.float64), torch.tensor([1.5, 2.0, 1.5], dtype=torch.float64))
    from layoutmvs.geometry import bearing_grid

    b = bearing_grid(H, W, dtype=torch.float64)[0].permute(1, 2, 0) @ T_src[:3, :3].T  # world rays of the source
    o = T_src[:3, 3] - T[:3, 3]
    bo = (b * o).sum(-1)
    r_src = -bo + torch.sqrt(bo**2 - (o @ o) + 4.0)  # ray/sphere intersection
    assert coherency(r, r_src, T, T_src) < 0.02
    assert coherency(r, r_src + 0.2, T, T_src) > 0.15
    with pytest.raises(ValueError, match="covisible"):
        coherency(r, r, T, T, covisible=torch.zeros(H, W, dtype=torch.bool))


def test_corner_error_wraps_longitude():
    gt = np.array([[1.0, 10.0, 50.0], [40.0, 12.0, 48.0]])
    pred = np.array([[63.0, 10.0, 50.0], [40.0, 15.0, 52.0]])  # first corner 2 px away across the seam
    H, W = 32, 64
    expected = (2.0 + 2.0 + 3.0 + 4.0) / 4 / math.hypot(H, W)
    assert corner_error(pred, gt, H, W) == pytest.approx(expected)


def test_bad_input():
    with pytest.raises(ValueError, match="pred"):
        depth_rmse(torch.zeros(2, 4), torch.ones(2, 3))
    with pytest.raises(ValueError, match="gt: no pixel"):
        depth_rmse(torch.zeros(2, 4), torch.zeros(2, 4))
    with pytest.raises(ValueError, match="gt_polygon"):
        iou_2d(BOX, np.array([[0, 0], [1, 1], [1, 0], [0, 1]]))
    with pytest.raises(ValueError, match="pred_corners"):
        corner_error(np.zeros((0, 3)), np.zeros((2, 3)), 32, 64)
