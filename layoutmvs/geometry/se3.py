"""SE(3) helpers for panorama poses (``T_world_cam`` as in docs/design.md).

Thin wrappers over kornia (``inverse_transformation``, ``compose_transformations``,
``transform_points``, ``liegroup.Se3``) that add the project's argument checks
and the relative-pose convention ``T_src_ref = inv(T_world_src) @ T_world_ref``.
A pose ``T_a_b`` maps points of frame B into frame A: ``X_a = R X_b + t``.
"""

from __future__ import annotations

import torch
from kornia.geometry import linalg as _kornia_linalg
from kornia.geometry.liegroup import Se3

from .checks import check_floating, check_se3, check_shape

__all__ = [
    "invert_pose",
    "relative_pose",
    "transform_points",
    "yaw_pose",
    "se3_exp",
]


def invert_pose(T: torch.Tensor) -> torch.Tensor:
    """Inverse of rigid transforms ``(*, 4, 4)``."""
    check_se3(T, "T")
    lead = T.shape[:-2]
    return _kornia_linalg.inverse_transformation(T.reshape(-1, 4, 4)).reshape(*lead, 4, 4)


def relative_pose(T_world_src: torch.Tensor, T_world_ref: torch.Tensor) -> torch.Tensor:
    """Pose of the reference camera in each source camera frame.

    Args:
        T_world_src: source poses ``(B, K, 4, 4)``.
        T_world_ref: reference poses ``(B, 4, 4)``.

    Returns:
        ``T_src_ref = inv(T_world_src) @ T_world_ref``, ``(B, K, 4, 4)``: maps
        reference-frame points into each source frame.
    """
    check_se3(T_world_src, "T_world_src")
    check_se3(T_world_ref, "T_world_ref")
    check_shape(T_world_src, ["B", "K", 4, 4], "T_world_src")
    check_shape(T_world_ref, [T_world_src.shape[0], 4, 4], "T_world_ref")
    B, K = T_world_src.shape[:2]
    src_inv = _kornia_linalg.inverse_transformation(T_world_src.reshape(B * K, 4, 4))
    ref = T_world_ref[:, None].expand(B, K, 4, 4).reshape(B * K, 4, 4)
    return _kornia_linalg.compose_transformations(src_inv, ref).reshape(B, K, 4, 4)


def transform_points(trans_01: torch.Tensor, points_1: torch.Tensor) -> torch.Tensor:
    """Move 3D points by rigid transforms: ``X_0 = R X_1 + t``.

    kornia's :func:`~kornia.geometry.linalg.transform_points` restricted to
    poses and 3D points, with the project's argument checks.

    Args:
        trans_01: transforms ``(4, 4)`` or ``(B, 4, 4)`` (``T_0_1``, mapping
            frame-1 points into frame 0).
        points_1: points ``(N, 3)`` or ``(B, N, 3)`` in frame 1 (a single
            transform applies to points of any leading shape).

    Returns:
        the points in frame 0, shaped like ``points_1``.
    """
    check_shape(trans_01, ["*", 4, 4], "trans_01")
    check_shape(points_1, ["*", "N", 3], "points_1")
    check_floating(trans_01, "trans_01")
    check_floating(points_1, "points_1")
    if trans_01.dim() > 2 and trans_01.shape[0] not in (1, points_1.shape[0] if points_1.dim() > 2 else 1):
        raise ValueError(
            f"points_1: expected a leading batch of {trans_01.shape[0]} (that of trans_01), got {tuple(points_1.shape)}"
        )
    return _kornia_linalg.transform_points(trans_01, points_1)


def yaw_pose(yaw: torch.Tensor, translation: torch.Tensor) -> torch.Tensor:
    """Gravity-aligned poses: a rotation by ``yaw`` ``(*)`` about +z, then ``translation`` ``(*, 3)``.

    Returns:
        ``(*, 4, 4)`` transforms.
    """
    check_shape(translation, ["*", 3], "translation")
    check_floating(translation, "translation")
    check_floating(yaw, "yaw")
    if yaw.shape != translation.shape[:-1]:
        raise ValueError(f"yaw: expected shape {tuple(translation.shape[:-1])}, got {tuple(yaw.shape)}")
    c, s = torch.cos(yaw), torch.sin(yaw)
    zero, one = torch.zeros_like(yaw), torch.ones_like(yaw)
    rows = [
        torch.stack([c, -s, zero, translation[..., 0]], -1),
        torch.stack([s, c, zero, translation[..., 1]], -1),
        torch.stack([zero, zero, one, translation[..., 2]], -1),
        torch.stack([zero, zero, zero, one], -1),
    ]
    return torch.stack(rows, dim=-2)


def se3_exp(xi: torch.Tensor) -> torch.Tensor:
    """Exponential map of twists ``(B, 6)`` (translation first, as kornia's ``Se3``) -> ``(B, 4, 4)``.

    Differentiable; useful to optimise or gradcheck with respect to a pose.
    """
    check_shape(xi, ["B", 6], "xi")
    check_floating(xi, "xi")
    T = Se3.exp(xi).matrix()
    # kornia's Se3 keeps its parts as parameters, so the matrix asks for a gradient even for a constant twist.
    return T if xi.requires_grad else T.detach()
