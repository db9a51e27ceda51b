"""From a 2D layout (image space) to a 3D room in the camera frame, and from plane distances back to a room.

All functions assume a gravity-aligned panorama and work in the **camera
frame** (docs/design.md: camera at the origin, ``+x`` towards the image centre
column, ``+y`` left, ``+z`` up). Units are metres and radians.

Lifting (:func:`layout_to_room`): the floor corners are the reliable part of a
2D layout. A floor corner at longitude ``theta`` and latitude ``phi_f < 0``
lies at horizontal distance ``r = h / tan(-phi_f)`` from the camera (``h`` the
camera height), i.e. at ``(r cos theta, r sin theta, -h)``. Each corner's
ceiling row then gives a ceiling height above the camera ``r tan(phi_c)``;
the room's ceiling is the **median** of those per-corner values (robust to a
few bad ceiling corners; exact for a consistent layout).

Index map between layout corners and polygon vertices: layout corners go the
way ``u`` increases (clockwise seen from above, see
:class:`~layoutmvs.layout.layout2d.Layout2D`); the lifted polygon is
counter-clockwise, so **polygon vertex** ``k`` **is layout corner**
``(-k) % N`` (vertex 0 = corner 0, vertex 1 = corner ``N - 1``, ...), stored
as :attr:`LiftedRoom.corner_index`. Layout wall ``i`` (corner ``i`` to
``i + 1``) is the polygon edge from vertex ``(-i - 1) % N`` to vertex
``(-i) % N``.

Everything that needs a 3D room (element planes, layout range and element
index maps, per-column boundaries) reuses :mod:`layoutmvs.layout.room_layout`
on the lifted room seen from ``T_world_cam = eye(4)`` (the camera frame *is*
the world, floor at ``z = -h``), and maps its element order back to the given
layout's wall order (element ``2 + i`` = layout wall ``i``), also when the
layout's corner 0 is not the corner of smallest ``u``.

Metric scale: a 2D layout fixes the room up to scale. :func:`layout_ratio` and
:func:`camera_height_from_room_height` give the DuLa-Net "scale prediction"
route (a known or regressed room height fixes the camera height);
:func:`metric_layout_from_distances` is the MVS route (per-element plane
distances, which MVLayoutNet regresses, fix everything).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch
from shapely.geometry import LinearRing, Point, Polygon
from shapely.validation import explain_validity

from layoutmvs.geometry import (
    bearing_grid,
    column_to_longitude,
    element_hypothesis_map,
    element_normal_map,
    pixel_to_bearing,
    ray_plane_range,
    row_to_latitude,
)

from .layout2d import Layout2D
from .room_layout import (
    column_directions,
    layout_wall_order,
    room_element_planes,
    room_layout_range,
    room_to_layout2d,
    wall_hits,
)

__all__ = [
    "LiftedRoom",
    "layout_to_room",
    "layout_ratio",
    "camera_height_from_room_height",
    "layout_element_planes",
    "layout_maps",
    "corners_to_boundaries",
    "layout_with_boundaries",
    "visible_floor_polygon",
    "wall_intersections",
    "metric_layout_from_distances",
    "range_from_planes",
]

ArrayLike = np.ndarray | torch.Tensor

_EYE = np.eye(4)


@dataclass
class LiftedRoom:
    """A room in the camera frame of one panorama (camera at the origin, ``+z`` up; metres).

    Attributes:
        polygon_xy: ``(N, 2)`` float64 floor polygon, counter-clockwise seen from above.
        floor_z: floor height, ``-camera_height`` (< 0).
        ceiling_z: ceiling height above the camera (> 0).
        corner_ceiling_z: ``(N,)`` float64 per-corner ceiling heights in **layout corner order**
            (what each corner's ceiling row says; ``ceiling_z`` combines them).
        corner_index: ``(N,)`` int64, polygon vertex ``k`` is layout corner ``corner_index[k] = (-k) % N``.
    """

    polygon_xy: np.ndarray
    floor_z: float
    ceiling_z: float
    corner_ceiling_z: np.ndarray
    corner_index: np.ndarray

    @property
    def camera_height(self) -> float:
        """Camera height above the floor (m)."""
        return -self.floor_z

    @property
    def room_height(self) -> float:
        """Floor-to-ceiling height (m)."""
        return self.ceiling_z - self.floor_z

    @property
    def corners_xy(self) -> np.ndarray:
        """``(N, 2)`` floor corners in layout corner order (clockwise)."""
        out = np.empty_like(self.polygon_xy)
        out[self.corner_index] = self.polygon_xy
        return out


def _as_f64(x: ArrayLike) -> torch.Tensor:
    if isinstance(x, torch.Tensor):
        return x.detach().cpu().to(torch.float64)
    return torch.as_tensor(np.asarray(x, dtype=np.float64))


def _vertex_to_corner(n: int) -> np.ndarray:
    return (-np.arange(n)) % n


def _check_simple(poly: np.ndarray, what: str) -> None:
    shape = Polygon(poly)
    if not shape.is_valid:
        raise ValueError(f"{what}: the lifted floor polygon is not simple ({explain_validity(shape)})")
    if shape.area <= 0 or not LinearRing(poly).is_ccw:
        raise ValueError(
            f"{what}: the lifted floor polygon is not counter-clockwise (layout corners must go the way u increases)"
        )
    if not shape.contains(Point(0.0, 0.0)):
        raise ValueError(f"{what}: the camera is not inside the lifted floor polygon")


def _floor_corners(layout: Layout2D, camera_height: float, eps: float = 1e-9) -> tuple[np.ndarray, np.ndarray]:
    """Floor corners ``(N, 2)`` (camera frame, layout order) and their horizontal distances ``(N,)``."""
    if not (math.isfinite(camera_height) and camera_height > 0):
        raise ValueError(f"camera_height must be a positive finite number, got {camera_height}")
    u, v_f = layout.corners[:, 0], layout.corners[:, 2]
    H, W = layout.height, layout.width
    theta = column_to_longitude(u, W)
    phi_f = row_to_latitude(v_f, H)
    bad = np.flatnonzero(phi_f >= -eps)
    if bad.size:
        raise ValueError(
            f"layout: floor corner(s) {bad.tolist()} are not below the horizon "
            f"(v_floor must exceed height / 2 = {H / 2}); got v_floor = {v_f[bad].tolist()}"
        )
    r = camera_height / np.tan(-phi_f)
    return np.stack([r * np.cos(theta), r * np.sin(theta)], axis=1), r


def layout_to_room(layout: Layout2D, camera_height: float = 1.0) -> LiftedRoom:
    """Lift a 2D layout to a 3D room in the camera frame.

    Args:
        layout: the 2D layout (corners ``(N, 3)`` in pixels of ``layout.height x layout.width``).
        camera_height: camera height above the floor ``h`` (m); the room scales with it.

    Returns:
        :class:`LiftedRoom`: polygon ``(N, 2)`` (CCW, vertex ``k`` = layout corner ``(-k) % N``),
        ``floor_z = -h``, ``ceiling_z`` = median of the per-corner ``r tan(phi_ceil)``.
        Occluded corners are kept (their position is the true one).

    Raises:
        ValueError: a floor corner on or above the horizon, a ceiling not above the camera, or a
        lifted polygon that is not simple / not counter-clockwise / not around the camera.
    """
    xy, r = _floor_corners(layout, float(camera_height))
    phi_c = row_to_latitude(layout.corners[:, 1], layout.height)
    corner_cz = r * np.tan(phi_c)
    ceiling_z = float(np.median(corner_cz))
    if not ceiling_z > 0:
        raise ValueError(
            f"layout: the ceiling corners put the ceiling at z = {ceiling_z:.4g} (median), not above the camera"
        )
    idx = _vertex_to_corner(layout.num_corners)
    poly = xy[idx]
    _check_simple(poly, "layout")
    return LiftedRoom(poly, -float(camera_height), ceiling_z, corner_cz, idx)


def layout_ratio(layout: Layout2D) -> float:
    """Ceiling distance over camera height, ``(ceiling_z - z_cam) / (z_cam - floor_z)`` (unitless).

    From lifting with ``camera_height = 1`` (the ratio is scale-free).
    """
    return layout_to_room(layout, 1.0).ceiling_z


def camera_height_from_room_height(layout: Layout2D, room_height: float) -> float:
    """Camera height (m) from a known (or regressed) floor-to-ceiling height (m).

    The DuLa-Net "scale prediction" route: the 2D layout gives the ratio ``k`` of
    ceiling distance to camera height, and ``room_height = h (1 + k)``, so
    ``h = room_height / (1 + k)``.
    """
    if not (math.isfinite(room_height) and room_height > 0):
        raise ValueError(f"room_height must be a positive finite number, got {room_height}")
    return float(room_height) / (1.0 + layout_ratio(layout))


def _layout_order_perm(room: LiftedRoom) -> np.ndarray:
    """``perm`` ``(N,)``: layout wall ``i`` is room_layout's wall element ``2 + perm[i]`` of the lifted room.

    room_layout's layout wall ``j`` runs from polygon vertex ``order[j]`` to ``order[j] - 1``; ours runs from
    vertex ``p(i) = (-i) % N`` (layout corner ``i``), so ``perm[i]`` is the ``j`` with ``order[j] = p(i)``.
    """
    order = layout_wall_order(room.polygon_xy, _EYE)
    return np.argsort(order)[np.argsort(room.corner_index)]


def _room_args(room: LiftedRoom) -> tuple[np.ndarray, float, float, np.ndarray]:
    return room.polygon_xy, room.floor_z, room.ceiling_z, _EYE


def layout_element_planes(layout: Layout2D, camera_height: float = 1.0) -> np.ndarray:
    """Planes of the layout's elements in the camera frame.

    Returns:
        ``(E, 4)`` float64 ``(n_x, n_y, n_z, d)``, ``E = 2 + N``: element 0 the ceiling (``n = +z``),
        element 1 the floor (``n = -z``, ``d = camera_height``), element ``2 + i`` layout wall ``i``
        (through corners ``i`` and ``(i + 1) % N``); ``n`` points from the camera to the plane, ``d >= 0`` (m).
    """
    room = layout_to_room(layout, camera_height)
    planes = room_element_planes(*_room_args(room))
    perm = _layout_order_perm(room)
    return np.concatenate([planes[:2], planes[2 + perm]], axis=0)


def layout_maps(
    layout: Layout2D,
    camera_height: float = 1.0,
    dtype: torch.dtype = torch.float32,
    rows: tuple[int, int] | None = None,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Layout range and element index maps at the layout's image size (``rows=(r0, r1)``: those rows only).

    Returns:
        ``(range, element_index)``: ``(H, W)`` range (m, ``dtype``) to the lifted bare room and
        ``(H, W)`` int64 element indices (0 ceiling, 1 floor, ``2 + i`` layout wall ``i``).
    """
    room = layout_to_room(layout, camera_height)
    rng, elem = room_layout_range(*_room_args(room), layout.height, layout.width, dtype=torch.float64, rows=rows)
    perm = torch.as_tensor(_layout_order_perm(room))
    inv = torch.empty_like(perm)
    inv[perm] = torch.arange(len(perm))  # room wall j -> layout wall inv[j]
    walls = elem >= 2
    elem = torch.where(walls, 2 + inv[(elem - 2).clamp_min(0)], elem)
    return rng.to(dtype), elem


def corners_to_boundaries(layout: Layout2D) -> tuple[np.ndarray, np.ndarray]:
    """Per-column ceiling-wall and floor-wall boundary rows that follow the 3D wall lines.

    The layout is lifted (:func:`layout_to_room`, scale-free) and the first wall of each column
    centre ``u = j + 0.5`` gives the rows where its ceiling and floor lines pass (so occluding walls
    win, and between corners the boundary is the projected straight 3D line, not a straight image line).
    The ceiling uses the room's single (median) ceiling height, so for an inconsistent layout the
    ceiling boundary need not pass exactly through every corner's ``v_ceiling``.

    Returns:
        ``(v_ceiling, v_floor)``, each ``(W,)`` float64 rows (pixels).
    """
    room = layout_to_room(layout, 1.0)
    lay = room_to_layout2d(*_room_args(room), layout.height, layout.width)
    assert lay.ceiling_boundary is not None and lay.floor_boundary is not None  # room_to_layout2d fills them
    return lay.ceiling_boundary, lay.floor_boundary


def layout_with_boundaries(layout: Layout2D) -> Layout2D:
    """A copy of ``layout`` (same corners and occlusion flags) with the per-column boundaries filled in."""
    vc, vf = corners_to_boundaries(layout)
    assert layout.occluded is not None  # Layout2D.__post_init__ sets it
    return Layout2D(
        layout.corners.copy(),
        layout.height,
        layout.width,
        layout.occluded.copy(),
        ceiling_boundary=vc,
        floor_boundary=vf,
    )


def visible_floor_polygon(layout: Layout2D, camera_height: float = 1.0) -> np.ndarray:
    """The part of the floor the camera sees of the lifted room: ``(W, 2)`` camera-frame xy (m).

    Vertex ``j`` is where the ray of column centre ``j`` first meets a wall (the floor boundary lifted
    column by column), so walls hidden behind others are cut off, as in ZInD's ``layout_visible``.
    A single panorama's 2D layout can only recover this region; compare predictions with it as well
    as with the whole room.
    """
    room = layout_to_room(layout, camera_height)
    dirs = column_directions(layout.width, 0.0)  # the camera frame: yaw 0
    r, _, _ = wall_hits(room.polygon_xy, np.zeros(2), dirs)
    return (dirs * r[:, None]).numpy()


def wall_intersections(wall_normals: torch.Tensor, wall_distances: torch.Tensor, eps: float = 1e-6) -> torch.Tensor:
    """Floor corners from consecutive wall planes (differentiable, batched).

    Corner ``i`` is where wall ``i - 1`` and wall ``i`` meet (so walls ``i`` and ``i + 1`` meet at
    corner ``i + 1``), solved in the horizontal plane from ``n_xy . x = d``. Where consecutive walls
    are near-parallel (``|n_a x n_b| < eps`` in xy) the corner is the mean of the two walls' foot
    points ``n d`` instead.

    Args:
        wall_normals: ``(*, N, 3)`` or ``(*, N, 2)`` wall normals (only xy is used).
        wall_distances: ``(*, N)`` wall distances (m).
        eps: parallelism threshold on the xy cross product.

    Returns:
        ``(*, N, 2)`` corners in layout order (camera frame xy, m).
    """
    if wall_normals.ndim < 2 or wall_normals.shape[-1] not in (2, 3):
        raise ValueError(f"wall_normals: expected shape (*, N, 2|3), got {tuple(wall_normals.shape)}")
    if wall_distances.shape != wall_normals.shape[:-1]:
        raise ValueError(
            f"wall_distances: expected shape {tuple(wall_normals.shape[:-1])}, got {tuple(wall_distances.shape)}"
        )
    b = wall_normals[..., :2]
    db = wall_distances
    a, da = torch.roll(b, 1, dims=-2), torch.roll(db, 1, dims=-1)  # wall i - 1
    det = a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]
    ok = det.abs() > eps
    safe = torch.where(ok, det, torch.ones_like(det))
    x = (da * b[..., 1] - db * a[..., 1]) / safe
    y = (a[..., 0] * db - b[..., 0] * da) / safe
    solved = torch.stack([x, y], dim=-1)
    fallback = 0.5 * (a * da[..., None] + b * db[..., None])
    return torch.where(ok[..., None], solved, fallback)


def metric_layout_from_distances(normals: ArrayLike, distances: ArrayLike, eps: float = 1e-6) -> LiftedRoom:
    """The metric room of per-element planes (what the MVS module regresses), in the camera frame.

    Args:
        normals: ``(E, 3)`` element normals, ``E = 2 + N``: element 0 the ceiling (``+z``), 1 the
            floor (``-z``), ``2 + i`` layout wall ``i`` (horizontal, pointing from the camera to the wall).
        distances: ``(E,)`` plane distances (m): ceiling height above the camera ``d0``, camera height
            ``d1``, wall distances.
        eps: see :func:`wall_intersections` (near-parallel consecutive walls use foot-point means).

    Returns:
        :class:`LiftedRoom` with ``floor_z = -d1``, ``ceiling_z = d0``, ``corner_ceiling_z = d0``
        everywhere and the polygon from :func:`wall_intersections` (vertex ``k`` = layout corner
        ``(-k) % N``). Not differentiable (numpy); use :func:`wall_intersections` for gradients.
    """
    n, d = _as_f64(normals), _as_f64(distances)
    if n.ndim != 2 or n.shape[1] != 3 or n.shape[0] < 5:
        raise ValueError(f"normals: expected shape (E >= 5, 3) (ceiling, floor, >= 3 walls), got {tuple(n.shape)}")
    if d.shape != (n.shape[0],):
        raise ValueError(f"distances: expected shape ({n.shape[0]},), got {tuple(d.shape)}")
    if not (torch.isfinite(n).all() and torch.isfinite(d).all()):
        raise ValueError("normals/distances: contain NaN or Inf")
    if not (
        torch.allclose(n[0], n.new_tensor([0, 0, 1]), atol=1e-3)
        and torch.allclose(n[1], n.new_tensor([0, 0, -1]), atol=1e-3)
    ):
        raise ValueError("normals: element 0 must be the ceiling (+z) and element 1 the floor (-z)")
    if not (d[0] > 0 and d[1] > 0):
        raise ValueError(f"distances: ceiling and floor distances must be positive, got {float(d[0])}, {float(d[1])}")
    wn = n[2:, :2]
    norm = torch.linalg.vector_norm(wn, dim=-1)
    if (n[2:, 2].abs() > 1e-3).any() or (norm < 0.5).any():
        raise ValueError("normals: wall normals (elements 2..) must be horizontal")
    corners = wall_intersections(wn / norm[:, None], d[2:], eps).numpy()
    num = corners.shape[0]
    idx = _vertex_to_corner(num)
    poly = corners[idx]
    _check_simple(poly, "metric_layout_from_distances")
    cz = float(d[0])
    return LiftedRoom(poly, -float(d[1]), cz, np.full(num, cz), idx)


def range_from_planes(
    planes: ArrayLike, element_index: ArrayLike, eps: float = 1e-6, rows: tuple[int, int, int] | None = None
) -> torch.Tensor:
    """Layout range through per-element planes (differentiable in ``planes``).

    Each pixel centre's bearing meets its element's plane at ``d / (n . b)``
    (:func:`~layoutmvs.geometry.element_normal_map` + :func:`~layoutmvs.geometry.ray_plane_range`).

    Args:
        planes: ``(E, 4)`` or ``(B, E, 4)`` rows ``(n, d)`` in the camera frame (unit ``n``, m).
        element_index: ``(H, W)`` or ``(B, H, W)`` integers in ``[-1, E)``, ``W = 2H``.
        eps: a ray must satisfy ``n . b > eps``.
        rows: ``(r0, r1, H)``: ``element_index`` holds the rows ``r0 <= v < r1`` of an ``H``-row
            panorama (a strip; default: the whole image, ``W = 2H``).

    Returns:
        range ``(H, W)`` or ``(B, H, W)`` (m), 0 where the index is -1 or the ray misses the plane;
        dtype/device of ``planes`` when a tensor (float64 for numpy input).
    """
    p = planes if isinstance(planes, torch.Tensor) else torch.as_tensor(np.asarray(planes, dtype=np.float64))
    idx = element_index if isinstance(element_index, torch.Tensor) else torch.as_tensor(np.asarray(element_index))
    batched = p.ndim == 3
    if p.ndim not in (2, 3) or p.shape[-1] != 4:
        raise ValueError(f"planes: expected shape (E, 4) or (B, E, 4), got {tuple(p.shape)}")
    if idx.ndim != p.ndim:
        raise ValueError(f"element_index: expected {p.ndim} dims to match planes, got shape {tuple(idx.shape)}")
    if not batched:
        p, idx = p[None], idx[None]
    idx = idx.to(p.device)
    B, H, W = idx.shape
    normals, mask = element_normal_map(p[..., :3], idx)  # (B, 3, H, W)
    dist = element_hypothesis_map(p[..., 3:], idx)[:, 0]  # (B, H, W)
    if rows is None:
        bearings = bearing_grid(H, W, device=p.device, dtype=p.dtype).expand(B, 3, H, W)
    else:
        r0, r1, full = (int(x) for x in rows)
        if r1 - r0 != H or not 0 <= r0 < r1 <= full or W != 2 * full:
            raise ValueError(f"rows: {rows} does not fit element_index of shape {tuple(idx.shape)}")
        v = torch.arange(r0, r1, device=p.device, dtype=p.dtype) + 0.5
        u = torch.arange(W, device=p.device, dtype=p.dtype) + 0.5
        uv = torch.stack(torch.meshgrid(u, v, indexing="xy"), dim=-1)  # (H, W, 2) as (u, v)
        bearings = pixel_to_bearing(uv, full, W).permute(2, 0, 1)[None].expand(B, 3, H, W)
    rng, valid = ray_plane_range(bearings.permute(0, 2, 3, 1), normals.permute(0, 2, 3, 1), dist, eps)
    out = torch.where(valid & mask, rng, torch.zeros_like(rng))
    return out if batched else out[0]
