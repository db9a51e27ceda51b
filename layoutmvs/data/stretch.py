r"""HorizonNet's *pano stretch*, made geometry-true for multi-view samples.

HorizonNet (Sun et al., 2019) augments a panorama by stretching the room along the camera's ``x`` and
``y`` axes: the scene point ``(x, y, z)`` moves to ``(k_x x, k_y y, z)``, and the panorama is
re-sampled so that it shows the stretched room from the same camera. Walls stay vertical planes,
straight walls stay straight, the floor and ceiling heights do not change, so a layout's corners
move to the corners of the stretched room and nothing else changes.

For a *multi-view* sample the stretch must be one of the **world**, ``X' = S X`` with
``S = diag(k_x, k_y, 1)`` in the world frame, or the views would no longer agree. A gravity-aligned
camera ``T = [R | t]`` (yaw ``R``) then sees ``X_c' = R^T (S X - S t) = A X_c`` with

.. math::  A = R^\top S R \quad (\text{the stretch along axes turned by the camera's yaw}),

and its new pose is ``T' = [R | S t]``. Per view the image is re-sampled: the new pixel with unit
bearing ``b'`` shows what the old pixel with bearing ``A^{-1} b'`` showed; a range ``r`` there
becomes ``r' = r / |A^{-1} b'|`` (``|A d| = 1 / |A^{-1} b'|`` for the unit old bearing ``d``).
Layout corners ``(u, v_ceiling, v_floor)`` are lifted at camera height 1 (any height gives the same
pixels: the stretch is linear and keeps ``z``), moved by ``A``, and projected again; the wall order
is kept (``det A > 0``) and the corners re-start at the smallest ``u``.

:func:`layoutmvs.data.augment.stretch_sample` applies it to a sample. Images are sampled
bilinearly, class and range maps with nearest neighbours (no mixing of classes or
of ranges across a depth edge). Ranges and pixels follow docs/design.md (longitude
``theta(u) = pi (1 - 2u/W)``, latitude ``phi(v) = pi (1/2 - v/H)``).
"""

from __future__ import annotations

import numpy as np
import torch

from layoutmvs.geometry import (
    bearing_grid,
    bearing_to_normalized,
    column_to_longitude,
    latitude_to_row,
    longitude_to_column,
    row_to_latitude,
)

__all__ = ["stretch_matrices", "stretch_view_grid", "stretch_layout_corners"]


def stretch_matrices(T_world_cam: torch.Tensor, kx: float, ky: float) -> torch.Tensor:
    """Per-view camera-frame stretch ``A = R^T S R`` ``(V, 3, 3)`` of the world stretch ``diag(kx, ky, 1)``.

    Args:
        T_world_cam: ``(V, 4, 4)`` gravity-aligned camera-to-world poses.
        kx, ky: positive stretch factors along the world ``x`` and ``y`` axes.

    Returns:
        ``(V, 3, 3)`` float64 matrices (``z`` row and column are those of the identity).
    """
    if T_world_cam.ndim != 3 or T_world_cam.shape[-2:] != (4, 4):
        raise ValueError(f"T_world_cam: expected shape (V, 4, 4), got {tuple(T_world_cam.shape)}")
    if not (kx > 0 and ky > 0):
        raise ValueError(f"stretch: kx and ky must be positive, got {kx}, {ky}")
    R = T_world_cam[:, :3, :3].to(torch.float64)
    S = torch.diag(torch.tensor([kx, ky, 1.0], dtype=torch.float64))
    return R.transpose(-1, -2) @ S @ R


def stretch_view_grid(A: torch.Tensor, height: int, width: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Sampling grid and range factor of stretched panoramas.

    Args:
        A: ``(V, 3, 3)`` camera-frame stretches (:func:`stretch_matrices`).
        height, width: panorama size ``H x W`` (``W = 2H``).

    Returns:
        ``(grid, factor)``: ``grid`` ``(V, H, W, 2)`` normalised coordinates in the old panorama of
        each new pixel (for :func:`~layoutmvs.geometry.sample_equirect`), and ``factor``
        ``(V, H, W)``, the new range over the old range (``1 / |A^{-1} b'|``).
    """
    if A.ndim != 3 or A.shape[-2:] != (3, 3):
        raise ValueError(f"A: expected shape (V, 3, 3), got {tuple(A.shape)}")
    b = bearing_grid(height, width, dtype=torch.float64)[0].permute(1, 2, 0)  # (H, W, 3) new bearings
    old = torch.einsum("vij,hwj->vhwi", torch.linalg.inv(A.to(torch.float64)), b)  # (V, H, W, 3)
    norm = old.norm(dim=-1)
    return bearing_to_normalized(old).float(), (1.0 / norm).float()


def _pixels_to_points(u: np.ndarray, v: np.ndarray, height: int, width: int, z: np.ndarray | float) -> np.ndarray:
    theta = column_to_longitude(u, width)
    phi = row_to_latitude(v, height)
    r = z / np.tan(phi)  # horizontal distance of the point at height z on that ray
    return np.stack([r * np.cos(theta), r * np.sin(theta)], -1)


def stretch_layout_corners(
    corners: np.ndarray, A: np.ndarray, height: int, width: int, occluded: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Corners ``(N, 3)`` ``(u, v_ceiling, v_floor)`` of a panorama stretched by ``A`` ``(3, 3)``.

    Returns:
        ``(corners, occluded)`` re-started at the smallest ``u`` (wall order kept).
    """
    c = np.asarray(corners, dtype=np.float64)
    occ = np.zeros(len(c), bool) if occluded is None else np.asarray(occluded, bool).copy()
    A2 = np.asarray(A, dtype=np.float64)[:2, :2]
    floor_xy = _pixels_to_points(c[:, 0], c[:, 2], height, width, -1.0)  # camera height 1
    r_floor = np.linalg.norm(floor_xy, axis=1)
    z_ceil = r_floor * np.tan(row_to_latitude(c[:, 1], height))  # the corner's ceiling height (same units)
    xy = floor_xy @ A2.T
    r = np.linalg.norm(xy, axis=1)
    theta = np.arctan2(xy[:, 1], xy[:, 0])
    u = np.mod(longitude_to_column(theta, width), width)
    v_floor = latitude_to_row(np.arctan2(-1.0, r), height)
    v_ceil = latitude_to_row(np.arctan2(z_ceil, r), height)
    out = np.stack([u, v_ceil, v_floor], -1)
    k = int(np.argmin(out[:, 0]))
    return np.roll(out, -k, axis=0), np.roll(occ, -k)
