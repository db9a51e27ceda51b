"""Planes in the ``(n, d)`` convention of docs/design.md.

A plane in a frame is a unit normal ``n`` and a distance ``d > 0`` with
``n . X = d`` for its points. ``n`` points from the frame's origin (the camera)
towards the plane, so a bearing ``b`` meets it at range ``d / (n . b)`` when
``n . b > 0``. Moving a plane from frame A to frame B with ``X_B = R X_A + t``
gives ``n_B = R n_A`` and ``d_B = d_A + n_B . t``.
"""

from __future__ import annotations

import torch
from kornia.geometry.plane import fit_plane
from kornia.geometry.vector import Vector3

from .checks import check_floating, check_se3, check_shape, check_unit

__all__ = ["ray_plane_range", "transform_plane", "plane_from_points", "point_plane_distance"]


def ray_plane_range(
    bearings: torch.Tensor, normals: torch.Tensor, distances: torch.Tensor, eps: float = 1e-6
) -> tuple[torch.Tensor, torch.Tensor]:
    """Range along each bearing to its plane.

    Args:
        bearings: unit rays ``(*, 3)``.
        normals: unit plane normals ``(*, 3)`` (broadcast against ``bearings``).
        distances: plane distances ``(*)`` (broadcast).
        eps: the ray must satisfy ``n . b > eps`` to meet the plane in front of
            the camera.

    Returns:
        ``(range, valid)``: range ``(*)`` (0 where invalid, with a finite
        gradient) and the boolean mask ``(*)``.
    """
    check_shape(bearings, ["*", 3], "bearings")
    check_shape(normals, ["*", 3], "normals")
    check_floating(bearings, "bearings")
    check_floating(normals, "normals")
    check_floating(distances, "distances")
    cos = (bearings * normals).sum(-1)
    valid = cos > eps
    safe = torch.where(valid, cos, torch.ones_like(cos))
    rng = torch.where(valid, distances / safe, torch.zeros_like(safe))
    return rng, valid & (distances > 0)


def transform_plane(
    normals: torch.Tensor, distances: torch.Tensor, T_b_a: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """Express planes of frame A in frame B.

    Args:
        normals: unit normals ``(B, N, 3)`` in frame A.
        distances: distances ``(B, N)`` in frame A.
        T_b_a: transforms ``(B, 4, 4)`` with ``X_B = R X_A + t``.

    Returns:
        ``(normals_b, distances_b)``, ``(B, N, 3)`` and ``(B, N)``. The distance
        may come out negative when frame B's origin lies on the far side of the
        plane; the normal is not flipped so that the map stays linear.
    """
    check_shape(normals, ["B", "N", 3], "normals")
    check_shape(distances, [normals.shape[0], normals.shape[1]], "distances")
    check_shape(T_b_a, [normals.shape[0], 4, 4], "T_b_a")
    check_floating(distances, "distances")
    check_se3(T_b_a, "T_b_a")
    check_unit(normals, "normals")
    R, t = T_b_a[:, :3, :3], T_b_a[:, :3, 3]
    n_b = normals @ R.transpose(-1, -2)
    d_b = distances + (n_b * t[:, None, :]).sum(-1)
    return n_b, d_b


def plane_from_points(points: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Total-least-squares plane through points, oriented by the convention above.

    Uses kornia's :func:`~kornia.geometry.plane.fit_plane` and flips the normal
    so that the distance from the origin is non-negative.

    Args:
        points: ``(B, N, 3)`` with ``N >= 3`` non-collinear points per batch.

    Returns:
        ``(normals, distances)``: ``(B, 3)`` unit normals and ``(B,)`` distances.
    """
    check_shape(points, ["B", "N", 3], "points")
    check_floating(points, "points")
    if points.shape[1] < 3:
        raise ValueError(f"points: need at least 3 points per plane, got {points.shape[1]}")
    plane = fit_plane(Vector3(points))  # kornia takes a tensor too; its annotation names Vector3 only
    n = plane.normal.data
    d = -plane.offset.data  # kornia: n . x + offset = 0
    sign = torch.where(d < 0, -torch.ones_like(d), torch.ones_like(d))
    return n * sign[:, None], d * sign


def point_plane_distance(points: torch.Tensor, normals: torch.Tensor, distances: torch.Tensor) -> torch.Tensor:
    """Signed distance ``n . X - d`` ``(*)`` of points ``(*, 3)`` to planes (broadcast)."""
    check_shape(points, ["*", 3], "points")
    check_shape(normals, ["*", 3], "normals")
    check_floating(points, "points")
    check_floating(normals, "normals")
    check_floating(distances, "distances")
    return (points * normals).sum(-1) - distances
