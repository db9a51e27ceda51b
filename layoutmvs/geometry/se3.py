"""SE(3) helpers for panorama poses (``T_world_cam`` as in DESIGN.md).

Thin wrappers over kornia (``inverse_transformation``, ``compose_transformations``,
``transform_points``, ``liegroup.Se3``) that add the project's argument checks
and the relative-pose convention ``T_src_ref = inv(T_world_src) @ T_world_ref``.
"""

from __future__ import annotations

import torch
from kornia.geometry.liegroup import Se3
from kornia.geometry.linalg import compose_transformations, inverse_transformation, transform_points

from .checks import check_se3, check_shape

__all__ = [
    "invert_pose",
    "relative_pose",
    "transform_points",
    "yaw_pose",
    "se3_exp",
    "rotation_translation",
]


def invert_pose(T: torch.Tensor) -> torch.Tensor:
    """Inverse of rigid transforms ``(*, 4, 4)``."""
    check_se3(T, "T")
    lead = T.shape[:-2]
    return inverse_transformation(T.reshape(-1, 4, 4)).reshape(*lead, 4, 4)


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
    src_inv = inverse_transformation(T_world_src.reshape(B * K, 4, 4))
    ref = T_world_ref[:, None].expand(B, K, 4, 4).reshape(B * K, 4, 4)
    return compose_transformations(src_inv, ref).reshape(B, K, 4, 4)


def rotation_translation(T: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Split transforms ``(*, 4, 4)`` into rotations ``(*, 3, 3)`` and translations ``(*, 3)``."""
    check_shape(T, ["*", 4, 4], "T")
    return T[..., :3, :3], T[..., :3, 3]


def yaw_pose(yaw: torch.Tensor, translation: torch.Tensor) -> torch.Tensor:
    """Gravity-aligned poses: a rotation by ``yaw`` ``(*)`` about +z, then ``translation`` ``(*, 3)``.

    Returns:
        ``(*, 4, 4)`` transforms.
    """
    check_shape(translation, ["*", 3], "translation")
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
    T = Se3.exp(xi).matrix()
    # kornia's Se3 keeps its parts as parameters, so the matrix asks for a gradient even for a constant twist.
    return T if xi.requires_grad else T.detach()
