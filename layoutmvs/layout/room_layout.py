"""From a 3D room (floor polygon + floor/ceiling heights) to what one panorama sees of it.

Pure, vectorised functions (torch; numpy inputs are accepted) shared by the
synthetic renderer and the layout module:

* :func:`wall_hits` -- first wall hit of horizontal rays (2D ray / segment tests);
* :func:`layout_wall_order` -- the view's wall order (docs/design.md / :class:`Layout2D`):
  corners go the way ``u`` increases (clockwise seen from above, i.e. the
  reverse of the counter-clockwise floor polygon), starting at the corner of
  smallest ``u``;
* :func:`room_to_layout2d` -- the ground-truth :class:`~layoutmvs.layout.layout2d.Layout2D`;
* :func:`room_element_planes` -- per-element planes ``(E, 4)`` in the camera frame;
* :func:`layout_raycast` / :func:`room_layout_range` -- the layout range map
  (clutter ignored) and the element index map.

The camera must be gravity-aligned (``T_world_cam`` a yaw about +z plus a
translation): walls are vertical, so the wall a pixel sees depends on its
column only, and every map is a per-column 2D problem broadcast over rows.
Units are metres; frames and pixels follow docs/design.md.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch

from layoutmvs.geometry import (
    angles_to_pixel,
    check_equirect_size,
    invert_pose,
    longitude_to_column,
    pixel_to_angles,
    project_points,
)

from .layout2d import Layout2D

__all__ = [
    "LayoutRays",
    "camera_yaw_position",
    "wall_hits",
    "column_directions",
    "layout_wall_order",
    "room_to_layout2d",
    "room_element_planes",
    "layout_raycast",
    "room_layout_range",
]

ArrayLike = np.ndarray | torch.Tensor


def _as_tensor(x: ArrayLike, dtype: torch.dtype = torch.float64) -> torch.Tensor:
    if isinstance(x, torch.Tensor):
        return x.to(dtype)
    return torch.as_tensor(np.ascontiguousarray(x), dtype=dtype)


def _check_polygon(polygon_xy: ArrayLike, floor_z: float, ceiling_z: float) -> torch.Tensor:
    poly = _as_tensor(polygon_xy)
    if poly.ndim != 2 or poly.shape[1] != 2 or poly.shape[0] < 3:
        raise ValueError(f"polygon_xy: expected shape (N >= 3, 2), got {tuple(poly.shape)}")
    if not torch.isfinite(poly).all():
        raise ValueError("polygon_xy: contains NaN or Inf")
    if not ceiling_z > floor_z:
        raise ValueError(f"ceiling_z ({ceiling_z}) must be above floor_z ({floor_z})")
    x, y = poly[:, 0], poly[:, 1]
    area2 = (x * torch.roll(y, -1) - torch.roll(x, -1) * y).sum()
    if area2 <= 0:
        raise ValueError("polygon_xy: must be counter-clockwise seen from above (positive area)")
    return poly


def camera_yaw_position(T_world_cam: ArrayLike, atol: float = 1e-6) -> tuple[float, np.ndarray]:
    """Yaw (rad) and centre ``(3,)`` of a gravity-aligned pose ``(4, 4)``; ``ValueError`` otherwise."""
    T = np.asarray(
        T_world_cam.detach().cpu() if isinstance(T_world_cam, torch.Tensor) else T_world_cam, dtype=np.float64
    )
    if T.shape != (4, 4):
        raise ValueError(f"T_world_cam: expected shape (4, 4), got {T.shape}")
    R = T[:3, :3]
    if not (np.allclose(R[:, 2], [0, 0, 1], atol=atol) and np.allclose(R[2, :], [0, 0, 1], atol=atol)):
        raise ValueError("T_world_cam: the camera must be gravity-aligned (a rotation about +z only)")
    return math.atan2(R[1, 0], R[0, 0]), T[:3, 3].copy()


#: Relative tolerance on where along a wall a ray hits it (a ray through a vertex hits an adjacent wall).
_S_TOL = 1e-9


def wall_hits(
    polygon_xy: ArrayLike, origin_xy: ArrayLike, directions_xy: torch.Tensor, eps: float = 1e-9
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """First wall hit of horizontal rays from one origin.

    Wall ``k`` is the polygon edge from vertex ``k`` to vertex ``(k + 1) % N``.

    Args:
        polygon_xy: ``(N, 2)`` floor polygon (m).
        origin_xy: ``(2,)`` ray origin (m).
        directions_xy: ``(M, 2)`` unit horizontal directions.
        eps: rays parallel to a wall (``|cross| < eps``) miss it.

    Returns:
        ``(r, wall, along)``, each ``(M,)``: horizontal distance to the first
        hit (``inf`` where none), the wall index (``-1`` where none), and the
        distance of the hit from the wall's start vertex along the wall (m).
    """
    dt = directions_xy.dtype
    poly = _as_tensor(polygon_xy, dt)
    o = _as_tensor(origin_xy, dt).reshape(2)
    a = poly
    e = torch.roll(poly, -1, 0) - poly  # (N, 2)
    w = a - o  # (N, 2)
    dx, dy = directions_xy[:, 0:1], directions_xy[:, 1:2]  # (M, 1)
    denom = dx * e[:, 1] - dy * e[:, 0]  # cross(D, E)  (M, N)
    ok = denom.abs() > eps
    safe = torch.where(ok, denom, torch.ones_like(denom))
    t = (w[:, 0] * e[:, 1] - w[:, 1] * e[:, 0]) / safe  # cross(w, E) / cross(D, E)
    s = (w[:, 0] * dy - w[:, 1] * dx) / safe  # cross(w, D) / cross(D, E)
    # A ray through a vertex must hit one of its two walls: rounding can put ``s`` just outside [0, 1]
    # on both (a column centre exactly on a corner's u; issue 22's lost view), so allow a sliver.
    ok = ok & (t > 0) & (s >= -_S_TOL) & (s <= 1 + _S_TOL)
    t = torch.where(ok, t, torch.full_like(t, math.inf))
    r, wall = t.min(dim=1)
    length = torch.linalg.vector_norm(e, dim=1)
    along = torch.gather(s, 1, wall[:, None])[:, 0] * length[wall]
    hit = torch.isfinite(r)
    wall = torch.where(hit, wall, torch.full_like(wall, -1))
    return r, wall, torch.where(hit, along, torch.zeros_like(along))


def column_directions(width: int, yaw: float, dtype: torch.dtype = torch.float64) -> torch.Tensor:
    """World horizontal directions ``(W, 2)`` of the column centres ``u = j + 0.5`` of a camera at ``yaw``."""
    u = torch.arange(width, dtype=dtype) + 0.5
    uv = torch.stack([u, torch.full_like(u, width / 4)], dim=-1)
    theta, _ = pixel_to_angles(uv, width // 2, width)
    return torch.stack([torch.cos(theta + yaw), torch.sin(theta + yaw)], dim=-1)


def _row_angles(height: int, dtype: torch.dtype) -> torch.Tensor:
    v = torch.arange(height, dtype=dtype) + 0.5
    uv = torch.stack([torch.full_like(v, float(height)), v], dim=-1)
    _, phi = pixel_to_angles(uv, height, 2 * height)
    return phi


def layout_wall_order(polygon_xy: ArrayLike, T_world_cam: ArrayLike) -> np.ndarray:
    """The view's corner order: ``(N,)`` polygon vertex index of each layout corner.

    Layout corner ``i`` is polygon vertex ``order[i] = (k0 - i) % N``, where
    ``k0`` is the vertex of smallest ``u``; layout wall ``i`` (corner ``i`` to
    ``i + 1``) is polygon wall ``(order[i] - 1) % N``.
    """
    poly = _as_tensor(polygon_xy).numpy()
    yaw, c = camera_yaw_position(T_world_cam)
    n = len(poly)
    rel = poly - c[:2]
    theta = np.arctan2(rel[:, 1], rel[:, 0]) - yaw  # camera longitude
    u = np.mod(longitude_to_column(theta, 1), 1.0)  # as a fraction of the width
    k0 = int(np.argmin(u))
    return (k0 - np.arange(n)) % n


def room_to_layout2d(
    polygon_xy: ArrayLike, floor_z: float, ceiling_z: float, T_world_cam: ArrayLike, height: int, width: int
) -> Layout2D:
    """The ground-truth 2D layout of a room seen from a gravity-aligned camera.

    Args:
        polygon_xy: ``(N, 2)`` counter-clockwise floor polygon, world xy (m).
        floor_z, ceiling_z: world heights of floor and ceiling (m).
        T_world_cam: ``(4, 4)`` camera-to-world pose (yaw + translation).
        height, width: panorama size (``width = 2 * height``).

    Returns:
        :class:`Layout2D` with corners ``(N, 3)`` ``(u, v_ceiling, v_floor)``
        in wall order (see :func:`layout_wall_order`), ``occluded`` ``(N,)``
        (another wall hides the corner's vertical edge from the camera) and
        per-column boundaries ``(W,)``: the rows where the ceiling-wall and
        floor-wall lines of the first wall hit in each column's azimuth pass.
    """
    check_equirect_size(height, width)
    poly = _check_polygon(polygon_xy, floor_z, ceiling_z)
    yaw, c = camera_yaw_position(T_world_cam)
    order = layout_wall_order(poly, T_world_cam)
    n = poly.shape[0]
    pts = torch.cat(
        [
            torch.cat([poly, torch.full((n, 1), ceiling_z, dtype=poly.dtype)], 1),
            torch.cat([poly, torch.full((n, 1), floor_z, dtype=poly.dtype)], 1),
        ],
        0,
    )
    Tcw = invert_pose(_as_tensor(T_world_cam))
    pc = pts @ Tcw[:3, :3].T + Tcw[:3, 3]
    uv, _ = project_points(pc, height, width)
    corners = torch.stack([uv[:n, 0], uv[:n, 1], uv[n:, 1]], dim=-1)[torch.as_tensor(order)]
    # occlusion: the first wall hit towards the corner comes before it
    rel = poly - torch.as_tensor(c[:2])
    dist = torch.linalg.vector_norm(rel, dim=1)
    r, _, _ = wall_hits(poly, c[:2], rel / dist[:, None])
    occluded = (r < dist * (1.0 - 1e-6) - 1e-9).numpy()[order]
    # per-column boundaries
    r_col, wall_col, _ = wall_hits(poly, c[:2], column_directions(width, yaw))
    if (wall_col < 0).any():
        raise ValueError("camera is not inside the room polygon (some columns see no wall)")
    lon = torch.zeros_like(r_col)  # only the rows are wanted
    v_ceil = angles_to_pixel(lon, torch.atan2(ceiling_z - torch.tensor(c[2]), r_col), height, width)[:, 1]
    v_floor = angles_to_pixel(lon, torch.atan2(floor_z - torch.tensor(c[2]), r_col), height, width)[:, 1]
    return Layout2D(
        corners.numpy(),
        height,
        width,
        occluded=occluded,
        ceiling_boundary=v_ceil.numpy(),
        floor_boundary=v_floor.numpy(),
    )


def room_element_planes(polygon_xy: ArrayLike, floor_z: float, ceiling_z: float, T_world_cam: ArrayLike) -> np.ndarray:
    """Planes of the view's layout elements in the camera frame.

    Returns:
        ``(E, 4)`` float64 rows ``(n_x, n_y, n_z, d)``, ``E = N + 2``: element 0
        the ceiling (``n = +z``, ``d`` = ceiling height above the camera),
        element 1 the floor (``n = -z``, ``d`` = camera height above the
        floor), elements ``2 + i`` the walls in layout order. ``n`` points
        from the camera to the plane so ``d > 0`` (a wall whose plane passes
        through the camera gets its outward normal and ``d = 0``).
    """
    poly = _check_polygon(polygon_xy, floor_z, ceiling_z).numpy()
    yaw, c = camera_yaw_position(T_world_cam)
    if not floor_z < c[2] < ceiling_z:
        raise ValueError(f"camera height z={c[2]:.3f} is not between floor {floor_z} and ceiling {ceiling_z}")
    order = layout_wall_order(poly, T_world_cam)
    n = len(poly)
    wall = (order - 1) % n
    a, b = poly[wall], poly[(wall + 1) % n]
    e = b - a
    n_out = np.stack([e[:, 1], -e[:, 0]], 1) / np.linalg.norm(e, axis=1, keepdims=True)  # CCW: outward
    d = ((a - c[:2]) * n_out).sum(1)
    flip = d < 0
    n_out[flip] *= -1
    d = np.abs(d)
    cy, sy = math.cos(yaw), math.sin(yaw)
    n_cam = np.stack([cy * n_out[:, 0] + sy * n_out[:, 1], -sy * n_out[:, 0] + cy * n_out[:, 1]], 1)
    planes = np.zeros((n + 2, 4))
    planes[0] = [0, 0, 1, ceiling_z - c[2]]
    planes[1] = [0, 0, -1, c[2] - floor_z]
    planes[2:, :2] = n_cam
    planes[2:, 3] = d
    return planes


@dataclass
class LayoutRays:
    """What every pixel of one view sees of the bare room (clutter ignored).

    Attributes:
        range: ``(H, W)`` range to the room's walls/floor/ceiling (m).
        element: ``(H, W)`` int64 element index (0 ceiling, 1 floor, ``2 + i`` layout wall ``i``).
        col_r: ``(W,)`` horizontal distance to the first wall in each column (m).
        col_wall: ``(W,)`` int64 polygon wall index of that wall.
        col_along: ``(W,)`` distance of the hit along that wall from its start vertex (m).
        phi: ``(H,)`` row latitudes (rad).
        col_dir: ``(W, 2)`` world horizontal directions of the columns.
        order: ``(N,)`` layout corner order (see :func:`layout_wall_order`).
    """

    range: torch.Tensor
    element: torch.Tensor
    col_r: torch.Tensor
    col_wall: torch.Tensor
    col_along: torch.Tensor
    phi: torch.Tensor
    col_dir: torch.Tensor
    order: np.ndarray


def layout_raycast(
    polygon_xy: ArrayLike,
    floor_z: float,
    ceiling_z: float,
    T_world_cam: ArrayLike,
    height: int,
    width: int,
    dtype: torch.dtype = torch.float64,
    rows: tuple[int, int] | None = None,
) -> LayoutRays:
    """Cast every pixel-centre ray of a ``height x width`` panorama against the bare room.

    ``rows=(r0, r1)`` casts only the rows ``r0 <= v < r1`` (a strip, for bounded memory on large
    panoramas): the per-pixel outputs are then ``(r1 - r0, W)``.

    A column's ray meets the first wall of its azimuth at horizontal distance
    ``r`` and height ``z = z_cam + r tan(phi)``; when that lies between floor
    and ceiling the pixel sees the wall (range ``r / cos(phi)``), otherwise
    the floor (``phi < 0``, range ``(z_cam - floor_z) / -sin(phi)``) or the
    ceiling. The camera must stand inside the room.
    """
    check_equirect_size(height, width)
    poly = _check_polygon(polygon_xy, floor_z, ceiling_z)
    yaw, c = camera_yaw_position(T_world_cam)
    if not floor_z < c[2] < ceiling_z:
        raise ValueError(f"camera height z={c[2]:.3f} is not between floor {floor_z} and ceiling {ceiling_z}")
    n = poly.shape[0]
    order = layout_wall_order(poly, T_world_cam)
    dirs = column_directions(width, yaw, dtype)
    r, wall, along = wall_hits(poly, c[:2], dirs)
    if (wall < 0).any():
        raise ValueError("camera is not inside the room polygon (some columns see no wall)")
    phi = _row_angles(height, dtype)
    if rows is not None:
        r0, r1 = int(rows[0]), int(rows[1])
        if not 0 <= r0 < r1 <= height:
            raise ValueError(f"rows: expected 0 <= r0 < r1 <= {height}, got {rows}")
        phi = phi[r0:r1]
    nrows = int(phi.shape[0])
    sin_p, cos_p, tan_p = torch.sin(phi)[:, None], torch.cos(phi)[:, None], torch.tan(phi)[:, None]
    zc = float(c[2])
    z = zc + r[None, :] * tan_p  # (H, W)
    is_wall = (z >= floor_z) & (z <= ceiling_z)
    up = (phi >= 0)[:, None].expand(nrows, width)
    fc_range = torch.where(up, (ceiling_z - zc) / sin_p.clamp_min(1e-12), (zc - floor_z) / (-sin_p).clamp_min(1e-12))
    rng = torch.where(is_wall, r[None, :] / cos_p, fc_range)
    # polygon wall k runs from vertex k to k+1; layout wall i runs from order[i] to order[i]-1, i.e. polygon
    # wall order[i]-1; so layout wall of polygon wall k is the i with order[i] = k + 1.
    poly_to_layout = torch.as_tensor(np.argsort(order)[(np.arange(n) + 1) % n])
    elem_wall = (2 + poly_to_layout[wall])[None, :].expand(nrows, width)
    element = torch.where(is_wall, elem_wall, torch.where(up, 0, 1))
    return LayoutRays(rng, element, r, wall, along, phi, dirs, order)


def room_layout_range(
    polygon_xy: ArrayLike,
    floor_z: float,
    ceiling_z: float,
    T_world_cam: ArrayLike,
    height: int,
    width: int,
    dtype: torch.dtype = torch.float64,
    rows: tuple[int, int] | None = None,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Layout range ``(H, W)`` (m) and element index map ``(H, W)`` int64 of a bare room.

    See :func:`layout_raycast` (this returns its ``range`` and ``element``; ``rows``: a strip of rows).
    """
    rays = layout_raycast(polygon_xy, floor_z, ceiling_z, T_world_cam, height, width, dtype, rows)
    return rays.range, rays.element
