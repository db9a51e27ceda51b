r"""The equirectangular (360°) camera.

Coordinate systems (defined once here; every op of :mod:`layoutmvs.geometry`
follows them, see docs/design.md):

* **Camera frame**: origin at the optical centre, ``+x`` towards the centre
  column of the image, ``+y`` to the left, ``+z`` up. Right-handed.
* **Pixels**: an equirectangular image of height ``H`` and width ``W = 2H``.
  Continuous coordinates ``(u, v)``: ``u`` along columns in ``[0, W)``, ``v``
  along rows in ``[0, H)``; the centre of integer pixel (row ``i``, column
  ``j``) is ``(u, v) = (j + 0.5, i + 0.5)``. Pixel coordinates are stored last
  as ``(..., 2)`` in the order ``(u, v)``.
* **Spherical angles**: longitude :math:`\theta(u) = \pi (1 - 2u/W)` and
  latitude :math:`\phi(v) = \pi (1/2 - v/H)`. ``u = W/2`` looks along ``+x``;
  moving right in the image turns right (towards ``-y``), so the panorama is
  not mirrored. ``v = 0`` looks straight up.
* **Bearing**: the unit ray
  :math:`b = (\cos\phi\cos\theta, \cos\phi\sin\theta, \sin\phi)`.
* **Range** (what this project calls depth): Euclidean distance from the
  optical centre, so a point is ``X = range * b``.
* **Normalised coordinates** for :func:`torch.nn.functional.grid_sample` with
  ``align_corners=False``: ``x = 2u/W - 1``, ``y = 2v/H - 1``.

The functions are batch-agnostic (any leading dimensions), differentiable,
dtype/device-agnostic and compile without graph breaks
(``torch.compile(..., fullgraph=True)``). Points are in the camera frame; move
world points there with :func:`~layoutmvs.geometry.se3.transform_points` and
``inv(T_world_cam)`` first.
"""

from __future__ import annotations

import math

import torch
from kornia.geometry import create_meshgrid

from .angles import column_to_longitude, latitude_to_row, longitude_to_column, row_to_latitude
from .checks import check_equirect_size, check_floating, check_shape

__all__ = [
    "pixel_to_bearing",
    "bearing_to_pixel",
    "project_points",
    "unproject_points",
    "pixel_grid",
    "bearing_grid",
    "pixel_to_normalized",
    "bearing_to_normalized",
    "normalized_to_pixel",
    "pixel_to_angles",
    "angles_to_pixel",
]


def pixel_to_angles(uv: torch.Tensor, height: int, width: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Longitude and latitude of continuous pixel coordinates.

    Args:
        uv: pixel coordinates ``(*, 2)`` as ``(u, v)``.
        height: image height ``H``.
        width: image width ``W`` (must be ``2H``).

    Returns:
        ``(theta, phi)``, each ``(*)``, in radians.
    """
    check_shape(uv, ["*", 2], "uv")
    check_floating(uv, "uv")
    check_equirect_size(height, width)
    return column_to_longitude(uv[..., 0], width), row_to_latitude(uv[..., 1], height)


def angles_to_pixel(theta: torch.Tensor, phi: torch.Tensor, height: int, width: int) -> torch.Tensor:
    """Pixel coordinates ``(*, 2)`` of longitude/latitude ``(*)`` (inverse of :func:`pixel_to_angles`).

    ``u`` is wrapped into ``[0, W)``.
    """
    check_floating(theta, "theta")
    check_floating(phi, "phi")
    if phi.shape != theta.shape:
        raise ValueError(f"phi: expected the shape of theta {tuple(theta.shape)}, got {tuple(phi.shape)}")
    check_equirect_size(height, width)
    u = torch.remainder(longitude_to_column(theta, width), width)
    return torch.stack([u, latitude_to_row(phi, height)], dim=-1)


def pixel_to_bearing(uv: torch.Tensor, height: int, width: int) -> torch.Tensor:
    """Unit bearings of pixel coordinates.

    Args:
        uv: pixel coordinates ``(*, 2)``.
        height: image height ``H``.
        width: image width ``W = 2H``.

    Returns:
        bearings ``(*, 3)`` in the camera frame, unit length.

    Example:
        >>> pixel_to_bearing(torch.tensor([[128.0, 64.0]]), 128, 256)  # image centre -> +x
        tensor([[1., 0., 0.]])
    """
    theta, phi = pixel_to_angles(uv, height, width)
    cos_phi = torch.cos(phi)
    return torch.stack([cos_phi * torch.cos(theta), cos_phi * torch.sin(theta), torch.sin(phi)], dim=-1)


def bearing_to_pixel(bearings: torch.Tensor, height: int, width: int, eps: float = 1e-12) -> torch.Tensor:
    """Pixel coordinates of directions (need not be unit length).

    Args:
        bearings: directions ``(*, 3)`` in the camera frame; a zero vector has
            no pixel and maps to an arbitrary finite one.
        height: image height ``H``.
        width: image width ``W = 2H``.
        eps: guards the horizontal norm so the gradient stays finite at the poles.

    Returns:
        pixel coordinates ``(*, 2)``, ``u`` in ``[0, W)``, ``v`` in ``[0, H]``.
    """
    check_shape(bearings, ["*", 3], "bearings")
    check_floating(bearings, "bearings")
    x, y, z = bearings.unbind(-1)
    theta = torch.atan2(y, x)
    horizontal = torch.sqrt(x * x + y * y + eps * eps)
    phi = torch.atan2(z, horizontal)
    return angles_to_pixel(theta, phi, height, width)


def project_points(
    points: torch.Tensor, height: int, width: int, eps: float = 1e-12
) -> tuple[torch.Tensor, torch.Tensor]:
    """Project camera-frame points to pixels and ranges.

    Args:
        points: 3D points ``(*, 3)`` in the camera frame.
        height: image height ``H``.
        width: image width ``W = 2H``.
        eps: see :func:`bearing_to_pixel`.

    Returns:
        ``(uv, range)``: pixel coordinates ``(*, 2)`` and Euclidean range ``(*)``.
    """
    check_shape(points, ["*", 3], "points")
    check_floating(points, "points")
    uv = bearing_to_pixel(points, height, width, eps)
    rng = torch.linalg.vector_norm(points, dim=-1)
    return uv, rng


def unproject_points(uv: torch.Tensor, ranges: torch.Tensor, height: int, width: int) -> torch.Tensor:
    """Points ``(*, 3)`` at ``ranges`` ``(*)`` along the bearings of pixels ``uv`` ``(*, 2)``."""
    check_shape(uv, ["*", 2], "uv")
    check_floating(ranges, "ranges")
    if ranges.shape != uv.shape[:-1]:
        raise ValueError(f"ranges: expected shape {tuple(uv.shape[:-1])}, got {tuple(ranges.shape)}")
    return pixel_to_bearing(uv, height, width) * ranges[..., None]


def pixel_grid(
    height: int, width: int, device: torch.device | None = None, dtype: torch.dtype | None = None
) -> torch.Tensor:
    """Continuous coordinates of every pixel centre, ``(1, H, W, 2)`` as ``(u, v)``."""
    check_equirect_size(height, width)
    grid = create_meshgrid(height, width, normalized_coordinates=False, device=device, dtype=dtype)
    return grid + 0.5


def bearing_grid(
    height: int, width: int, device: torch.device | None = None, dtype: torch.dtype | None = None
) -> torch.Tensor:
    """Unit bearings of every pixel centre, channel-first ``(1, 3, H, W)``."""
    uv = pixel_grid(height, width, device=device, dtype=dtype or torch.get_default_dtype())
    return pixel_to_bearing(uv, height, width).permute(0, 3, 1, 2)


def pixel_to_normalized(uv: torch.Tensor, height: int, width: int) -> torch.Tensor:
    """Pixel coordinates ``(*, 2)`` -> grid_sample coordinates ``(*, 2)`` (``align_corners=False``)."""
    check_shape(uv, ["*", 2], "uv")
    check_floating(uv, "uv")
    scale = uv.new_tensor([2.0 / width, 2.0 / height])
    return uv * scale - 1.0


def normalized_to_pixel(grid: torch.Tensor, height: int, width: int) -> torch.Tensor:
    """grid_sample coordinates ``(*, 2)`` -> pixel coordinates ``(*, 2)`` (inverse of the above)."""
    check_shape(grid, ["*", 2], "grid")
    check_floating(grid, "grid")
    scale = grid.new_tensor([0.5 * width, 0.5 * height])
    return (grid + 1.0) * scale


def bearing_to_normalized(bearings: torch.Tensor, eps: float = 1e-12) -> torch.Tensor:
    """grid_sample coordinates ``(*, 2)`` of directions ``(*, 3)``, independent of the image size.

    For an equirectangular image ``x = 2u/W - 1 = -theta / pi`` and
    ``y = 2v/H - 1 = -2 phi / pi``, so one grid samples a panorama or any of
    its feature maps (any 2:1 size). ``eps`` guards the poles as in
    :func:`bearing_to_pixel`.
    """
    check_shape(bearings, ["*", 3], "bearings")
    check_floating(bearings, "bearings")
    x, y, z = bearings.unbind(-1)
    theta = torch.atan2(y, x)
    phi = torch.atan2(z, torch.sqrt(x * x + y * y + eps * eps))
    return torch.stack([theta * (-1.0 / math.pi), phi * (-2.0 / math.pi)], dim=-1)
