"""The paper's metrics (docs/design.md, "Metrics"), as pure functions.

* depth RMSE: root mean square of (predicted - true) layout range over the
  panorama's pixels with a known true range, in metres;
* scale error: ``|predicted camera height - true camera height|`` (m);
* coherency: mean distance (m) between the world points that two views'
  own predicted layout ranges give for the pixels both views see;
* 2D IoU of floor polygons, 3D IoU of the prisms (polygon x [floor, ceiling]);
* corner error: mean distance from each true corner point to the nearest
  predicted one (longitude wraps), as a fraction of the image diagonal;
* delta1: fraction of pixels with ``max(pred / gt, gt / pred) < 1.25``.

Range maps are ``(*, H, W)`` tensors in metres, 0 meaning unknown.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from shapely.geometry import Polygon

from layoutmvs.geometry import (
    bearing_grid,
    check_se3,
    check_shape,
    pixel_to_normalized,
    project_points,
    sample_equirect,
)

__all__ = ["depth_rmse", "scale_error", "delta1", "coherency", "iou_2d", "iou_3d", "corner_error"]


def _valid(pred: torch.Tensor, gt: torch.Tensor, mask: torch.Tensor | None) -> torch.Tensor:
    if pred.shape != gt.shape:
        raise ValueError(f"pred: shape {tuple(pred.shape)} differs from gt {tuple(gt.shape)}")
    valid = (gt > 0) & torch.isfinite(gt) & torch.isfinite(pred)
    if mask is not None:
        if mask.shape != gt.shape:
            raise ValueError(f"mask: shape {tuple(mask.shape)} differs from gt {tuple(gt.shape)}")
        valid = valid & mask.bool()
    if not valid.any():
        raise ValueError("gt: no pixel with a known (positive, finite) range")
    return valid


def depth_rmse(pred: torch.Tensor, gt: torch.Tensor, mask: torch.Tensor | None = None) -> float:
    """Depth RMSE (m) of layout range maps ``(*, H, W)`` over pixels with ``gt > 0`` (and ``mask``)."""
    valid = _valid(pred, gt, mask)
    return float(torch.sqrt(((pred - gt)[valid] ** 2).mean()))


def delta1(pred: torch.Tensor, gt: torch.Tensor, mask: torch.Tensor | None = None) -> float:
    """Fraction of valid pixels with ``max(pred/gt, gt/pred) < 1.25`` (pred <= 0 counts as a miss)."""
    valid = _valid(pred, gt, mask)
    p, g = pred[valid], gt[valid]
    ratio = torch.maximum(p / g, g / p.clamp_min(1e-12))
    return float(((ratio < 1.25) & (p > 0)).double().mean())


def scale_error(pred_camera_height: float, gt_camera_height: float) -> float:
    """``|predicted - true camera height|`` (m)."""
    return abs(float(pred_camera_height) - float(gt_camera_height))


def coherency(
    range_ref: torch.Tensor,
    range_src: torch.Tensor,
    T_world_ref: torch.Tensor,
    T_world_src: torch.Tensor,
    covisible: torch.Tensor | None = None,
) -> float:
    """Coherency (m) of two views' predicted layouts.

    Each reference pixel is back-projected with the reference's predicted
    range into the world; that point is projected into the source, whose own
    predicted range there (bilinear, seam-aware) gives a second world point
    along the source's ray. The metric is the mean distance between the two.

    Args:
        range_ref, range_src: predicted layout ranges ``(H, W)`` and ``(Hs, Ws)`` (m), 0 = none.
        T_world_ref, T_world_src: ``(4, 4)`` poses.
        covisible: optional ``(H, W)`` bool mask of reference pixels the source
            sees (e.g. from ground-truth ranges); default all pixels with both
            predicted ranges positive.
    """
    check_shape(range_ref, ["H", "W"], "range_ref")
    check_shape(range_src, ["Hs", "Ws"], "range_src")
    check_se3(T_world_ref, "T_world_ref")
    check_se3(T_world_src, "T_world_src")
    dtype = torch.float64
    H, W = range_ref.shape
    Hs, Ws = range_src.shape
    b = bearing_grid(H, W, dtype=dtype)[0].permute(1, 2, 0)  # (H, W, 3)
    T_ref, T_src = T_world_ref.to(dtype), T_world_src.to(dtype)
    X_world = (b * range_ref.to(dtype)[..., None]) @ T_ref[:3, :3].T + T_ref[:3, 3]
    T_src_world = torch.linalg.inv(T_src)
    X_src = X_world @ T_src_world[:3, :3].T + T_src_world[:3, 3]
    uv, _ = project_points(X_src, Hs, Ws)
    grid = pixel_to_normalized(uv, Hs, Ws)[None]
    r_src = sample_equirect(range_src.to(dtype)[None, None], grid)[0, 0]
    r_valid = sample_equirect((range_src > 0).to(dtype)[None, None], grid, mode="nearest")[0, 0] > 0.5
    b_src = X_src / torch.linalg.vector_norm(X_src, dim=-1, keepdim=True).clamp_min(1e-12)
    Y_world = (b_src * r_src[..., None]) @ T_src[:3, :3].T + T_src[:3, 3]
    valid = (range_ref > 0) & r_valid
    if covisible is not None:
        if covisible.shape != range_ref.shape:
            raise ValueError(f"covisible: expected shape {tuple(range_ref.shape)}, got {tuple(covisible.shape)}")
        valid = valid & covisible.bool()
    if not valid.any():
        raise ValueError("covisible: no reference pixel is seen by both predictions")
    return float(torch.linalg.vector_norm(X_world - Y_world, dim=-1)[valid].mean())


def _polygon(poly: np.ndarray | list[Any], name: str) -> Polygon:
    arr = np.asarray(poly, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] != 2 or arr.shape[0] < 3:
        raise ValueError(f"{name}: expected a polygon (N >= 3, 2), got shape {arr.shape}")
    p = Polygon(arr)
    if not p.is_valid:
        raise ValueError(f"{name}: not a simple polygon")
    return p


def iou_2d(pred_polygon: np.ndarray, gt_polygon: np.ndarray) -> float:
    """Intersection over union of two floor polygons ``(N, 2)`` (world xy)."""
    a, b = _polygon(pred_polygon, "pred_polygon"), _polygon(gt_polygon, "gt_polygon")
    union = a.union(b).area
    return float(a.intersection(b).area / union) if union > 0 else 0.0


def iou_3d(
    pred_polygon: np.ndarray,
    pred_floor_z: float,
    pred_ceiling_z: float,
    gt_polygon: np.ndarray,
    gt_floor_z: float,
    gt_ceiling_z: float,
) -> float:
    """IoU of the two room prisms (floor polygon extruded from floor_z to ceiling_z)."""
    a, b = _polygon(pred_polygon, "pred_polygon"), _polygon(gt_polygon, "gt_polygon")
    ha, hb = pred_ceiling_z - pred_floor_z, gt_ceiling_z - gt_floor_z
    if ha <= 0 or hb <= 0:
        raise ValueError("ceiling_z must be above floor_z for both rooms")
    overlap = max(0.0, min(pred_ceiling_z, gt_ceiling_z) - max(pred_floor_z, gt_floor_z))
    inter = a.intersection(b).area * overlap
    union = a.area * ha + b.area * hb - inter
    return float(inter / union)


def corner_error(pred_corners: np.ndarray, gt_corners: np.ndarray, height: int, width: int) -> float:
    """Mean distance from each true corner point to the nearest predicted one, over the image diagonal.

    Args:
        pred_corners, gt_corners: ``(N, 3)`` ``(u, v_ceiling, v_floor)`` in pixels;
            each corner gives a ceiling point and a floor point.
        height, width: image size.

    Returns:
        the error as a fraction of ``sqrt(H^2 + W^2)`` (multiply by 100 for percent).
        Ceiling points are matched to predicted ceiling points, floor to floor.
    """

    def check(c: np.ndarray, name: str) -> np.ndarray:
        c = np.asarray(c, dtype=np.float64)
        if c.ndim != 2 or c.shape[1] != 3 or len(c) == 0:
            raise ValueError(f"{name}: expected (N >= 1, 3) corners, got shape {c.shape}")
        return c

    p, g = check(pred_corners, "pred_corners"), check(gt_corners, "gt_corners")
    du = np.abs(g[:, None, 0] - p[None, :, 0]) % width
    du = np.minimum(du, width - du)  # longitude wraps
    dists = [np.sqrt(du**2 + (g[:, None, k] - p[None, :, k]) ** 2).min(1) for k in (1, 2)]  # ceiling, floor
    return float(np.concatenate(dists).mean() / np.hypot(height, width))
