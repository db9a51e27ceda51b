"""Vectorised ray casting of synthetic rooms into equirectangular panoramas (torch, CPU).

Cameras are gravity-aligned, walls vertical and furniture vertical prisms
(boxes, cylinders), so the horizontal part of every intersection depends on
the column only: per column (``W`` rays) we find the first wall and each
object's entry/exit distances, then broadcast over rows with
``z = z_cam + r tan(phi)``. No Python loop runs over pixels; loops run over
walls' openings and objects only.

Outputs per view (:class:`ViewRender`): RGB (supersampled ``s x s`` and box
filtered), semantic classes (docs/design.md), full range, layout range (clutter
ignored), element index map, the ground-truth :class:`Layout2D` and the
element planes ``(E, 4)`` in the camera frame.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import cast

import numpy as np
import torch
import torch.nn.functional as F

from layoutmvs.formats.scene import Panorama
from layoutmvs.layout.layout2d import Layout2D
from layoutmvs.layout.room_layout import (
    camera_yaw_position,
    layout_raycast,
    room_element_planes,
    room_to_layout2d,
)

from .materials import Material
from .rooms import Box, Cylinder, SyntheticRoom

__all__ = [
    "Cast",
    "Look",
    "ViewRender",
    "cast_view",
    "render_view",
    "check_render_size",
    "finish_rgb",
    "SEMANTIC_OF_SURFACE",
    "SURFACE_CEILING",
    "SURFACE_FLOOR",
    "SURFACE_WALL",
    "SURFACE_DOOR",
    "SURFACE_WINDOW",
    "SURFACE_OBJECT",
]

# surface codes of the renderer: 0 ceiling, 1 floor, 2 wall, 3 door, 4 window, 5 + k object k
SURFACE_CEILING, SURFACE_FLOOR, SURFACE_WALL, SURFACE_DOOR, SURFACE_WINDOW, SURFACE_OBJECT = 0, 1, 2, 3, 4, 5
_CEIL, _FLOOR, _WALL, _DOOR, _WINDOW, _OBJ = 0, 1, 2, 3, 4, 5
SEMANTIC_OF_SURFACE = (1, 2, 3, 4, 5)  # surface code -> docs/design.md class; objects -> 6


@dataclass
class Look:
    """The appearance of one room.

    Attributes:
        wall, floor, ceiling, door, window: materials of the room's surfaces.
        objects: one material per piece of furniture (same order as ``room.objects``).
        light: ``(3,)`` world position of the point light (m).
        ambient, diffuse: shading weights (see :func:`~.materials.shade`).
    """

    wall: Material
    floor: Material
    ceiling: Material
    door: Material
    window: Material
    objects: list[Material] = field(default_factory=list)
    light: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, 2.5]))
    ambient: float = 0.35
    diffuse: float = 0.75

    def materials(self) -> list[Material]:
        """Materials indexed by surface code."""
        return [self.ceiling, self.floor, self.wall, self.door, self.window, *self.objects]


@dataclass
class ViewRender:
    """Everything rendered for one view (``H x W`` base resolution).

    Attributes:
        image: ``(H, W, 3)`` uint8 RGB.
        semantic: ``(H, W)`` uint8 classes (1 ceiling, 2 floor, 3 wall, 4 door, 5 window, 6 object).
        depth: ``(H, W)`` float32 range to the first surface, furniture included (m).
        layout_depth: ``(H, W)`` float32 range to the bare room (m).
        element_index: ``(H, W)`` int16 layout element (0 ceiling, 1 floor, 2 + i wall i of ``layout``).
        layout: the ground-truth 2D layout.
        element_planes: ``(E, 4)`` float64 ``(n, d)`` per element in the camera frame.
    """

    image: np.ndarray
    semantic: np.ndarray
    depth: np.ndarray
    layout_depth: np.ndarray
    element_index: np.ndarray
    layout: Layout2D
    element_planes: np.ndarray

    def panorama(self, pano_id: str, T_world_cam: np.ndarray, room: str | None) -> Panorama:
        """The view as a scene's :class:`~layoutmvs.formats.scene.Panorama` (the element maps in ``extras``)."""
        return Panorama(
            id=pano_id,
            T_world_cam=T_world_cam,
            room=room,
            image=self.image,
            semantic=self.semantic,
            depth=self.depth,
            layout_depth=self.layout_depth,
            layout=self.layout,
            extras={"element_index": self.element_index, "element_planes": self.element_planes},
        )


def _box_columns(
    obj: Box, o: torch.Tensor, d: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """Per-column entry/exit of a box footprint: ``(r_in, r_out, normal (W, 2), along (W,), hit (W,))``."""
    c, s = math.cos(obj.yaw), math.sin(obj.yaw)
    R = d.new_tensor([[c, -s], [s, c]])  # local -> world
    ol = (o - d.new_tensor(obj.center)) @ R  # (2,) local origin
    dl = d @ R  # (W, 2)
    half = d.new_tensor(obj.half)
    tiny = 1e-12
    dsafe = torch.where(dl.abs() < tiny, torch.full_like(dl, tiny), dl)
    t1 = (-half - ol) / dsafe
    t2 = (half - ol) / dsafe
    tmin, tmax = torch.minimum(t1, t2), torch.maximum(t1, t2)
    t_in, axis = tmin.max(dim=1)
    t_out = tmax.min(dim=1).values
    hit = (t_in < t_out) & (t_in > 0)
    # outward local normal of the entry face: -sign(d) along the entry axis
    sign = -torch.sign(torch.gather(dl, 1, axis[:, None]))[:, 0]
    nl = torch.zeros_like(dl)
    nl.scatter_(1, axis[:, None], sign[:, None])
    normal = nl @ R.T
    pl = ol + t_in[:, None] * dl
    other = torch.gather(pl, 1, (1 - axis)[:, None])[:, 0] + torch.gather(half, 0, 1 - axis)
    along = other + axis.to(d.dtype) * 10.0 + (sign > 0).to(d.dtype) * 5.0  # distinct offsets per face
    return t_in, t_out, normal, along, hit


def _cylinder_columns(
    obj: Cylinder, o: torch.Tensor, d: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """Per-column entry/exit of a cylinder footprint (same outputs as :func:`_box_columns`)."""
    w = o - d.new_tensor(obj.center)
    b = d @ w  # (W,)
    cc = float(w @ w) - obj.radius**2
    disc = b * b - cc
    hit = disc > 0
    sq = torch.sqrt(disc.clamp_min(0))
    t_in, t_out = -b - sq, -b + sq
    hit = hit & (t_in > 0)
    p = w + t_in[:, None] * d
    normal = p / obj.radius
    along = torch.atan2(normal[:, 1], normal[:, 0]) * obj.radius
    return t_in, t_out, normal, along, hit


@dataclass
class Cast:
    """Per-pixel results of :func:`cast_view`; appearance maps are channel-separate ``(H, W)`` tensors.

    Attributes:
        surface: ``(H, W)`` int64 surface code (``SURFACE_*``; object ``k`` is ``SURFACE_OBJECT + k``).
        depth: ``(H, W)`` range to the first surface (m); ``layout_range``: to the bare room.
        element: ``(H, W)`` layout element index.
        phi: ``(H,)`` row latitudes; ``col_dir``: ``(W, 2)`` world horizontal column directions.
        col_wall, col_along: ``(W,)`` polygon wall each column meets and the distance along it (m).
        st, normal, points: surface coordinates (2 x), world normals (3 x), world points (3 x), each
            ``(H, W)``; only when cast with ``appearance``.
    """

    surface: torch.Tensor
    depth: torch.Tensor
    layout_range: torch.Tensor
    element: torch.Tensor
    phi: torch.Tensor
    col_dir: torch.Tensor
    col_wall: torch.Tensor
    col_along: torch.Tensor
    st: list[torch.Tensor] | None = None
    normal: list[torch.Tensor] | None = None
    points: list[torch.Tensor] | None = None


def _col_spans(mask: torch.Tensor) -> list[slice]:
    """Contiguous column ranges ``[lo, hi)`` covering the true entries of ``mask`` ``(W,)`` (1 or 2 spans)."""
    idx = torch.nonzero(mask, as_tuple=True)[0]
    if idx.numel() == 0:
        return []
    lo, hi = int(idx[0]), int(idx[-1]) + 1
    gaps = torch.nonzero(idx[1:] - idx[:-1] > 1, as_tuple=True)[0]
    if gaps.numel() == 0:
        return [slice(lo, hi)]
    # the object crosses the seam (or is split): take the widest gap as the part it does not cover
    g = int(gaps[torch.argmax(idx[gaps + 1] - idx[gaps])])
    return [slice(lo, int(idx[g]) + 1), slice(int(idx[g + 1]), hi)]


def cast_view(room: SyntheticRoom, T_world_cam: np.ndarray, height: int, width: int, appearance: bool) -> Cast:
    """Cast all pixel-centre rays of a ``height x width`` view; surface coords/normals when ``appearance``.

    float32 throughout; no Python loop over pixels (loops over openings and objects only).
    """
    dt = torch.float32
    _yaw, cam = camera_yaw_position(T_world_cam)
    rays = layout_raycast(room.polygon, room.floor_z, room.ceiling_z, T_world_cam, height, width, dtype=dt)
    zc = float(cam[2])
    H, W = height, width
    tan_p = torch.tan(rays.phi)[:, None]  # (H, 1)
    cos_p = torch.cos(rays.phi)[:, None]
    element = rays.element
    is_wall = element >= 2
    up = rays.phi[:, None] >= 0  # (H, 1)
    surface = torch.where(is_wall, _WALL, torch.where(up, _CEIL, _FLOOR))
    col_r, col_wall, col_along = rays.col_r, rays.col_wall, rays.col_along
    z_wall = zc + col_r[None, :] * tan_p  # (H, W)
    for op in room.openings:
        col = (col_wall == op.wall) & (col_along >= op.s0) & (col_along <= op.s1)
        for sl in _col_spans(col):
            zz = z_wall[:, sl]
            m = is_wall[:, sl] & col[None, sl] & (zz >= op.z0) & (zz <= op.z1)
            surface[:, sl].masked_fill_(m, _DOOR if op.kind == "door" else _WINDOW)
    # horizontal distance of the current hit (floor/ceiling: where the ray meets their plane)
    fc_r = torch.where(
        up, (room.ceiling_z - zc) / tan_p.clamp_min(1e-12), (zc - room.floor_z) / (-tan_p).clamp_min(1e-12)
    )  # (H, 1)
    r_h = torch.where(is_wall, col_r[None, :], fc_r)
    o = torch.tensor(cam[:2], dtype=dt)
    dirs = rays.col_dir  # (W, 2)
    if appearance:
        perim = np.concatenate([[0.0], np.cumsum(room.wall_lengths())])[:-1]
        s_wall = torch.tensor(perim, dtype=dt)[col_wall] + col_along  # (W,)
        wall_n = torch.tensor(_inward_normals(room.polygon), dtype=dt)[col_wall]  # (W, 2)
        nx = torch.where(is_wall, wall_n[None, :, 0], 0.0)
        ny = torch.where(is_wall, wall_n[None, :, 1], 0.0)
        nz = torch.where(is_wall, 0.0, torch.where(up, -1.0, 1.0))
        s0 = torch.where(is_wall, s_wall[None, :], 0.0)
        s1 = torch.where(is_wall, z_wall, 0.0)
    obj_hit = torch.zeros(H, W, dtype=torch.bool)
    for k, obj in enumerate(room.objects):
        cols = _box_columns(obj, o, dirs) if isinstance(obj, Box) else _cylinder_columns(obj, o, dirs)
        t_in, t_out, n_obj, along, hit = cols
        hit = hit & (t_in < col_r)
        for sl in _col_spans(hit):
            ti = torch.where(hit[sl], t_in[sl], math.inf)[None, :]
            to = t_out[sl][None, :]
            z_in = zc + ti * tan_p  # (H, C)
            side = (z_in >= obj.z0) & (z_in <= obj.z1)
            r_top = (obj.z1 - zc) / torch.where(tan_p < 0, tan_p, -1.0)
            top = (z_in > obj.z1) & (tan_p < 0) & (r_top <= to)
            r_bot = (obj.z0 - zc) / torch.where(tan_p > 0, tan_p, 1.0)
            bot = (z_in < obj.z0) & (tan_p > 0) & (r_bot <= to)
            r_obj = torch.where(side, ti, torch.where(top, r_top, r_bot))
            cur = r_h[:, sl]
            closer = (side | top | bot) & (r_obj < cur) & hit[sl][None, :]
            if not bool(closer.any()):
                continue
            cur.copy_(torch.where(closer, r_obj, cur))
            surface[:, sl].masked_fill_(closer, _OBJ + k)
            obj_hit[:, sl] |= closer
            if appearance:
                nx[:, sl].copy_(torch.where(closer, torch.where(side, n_obj[sl, 0][None, :], 0.0), nx[:, sl]))
                ny[:, sl].copy_(torch.where(closer, torch.where(side, n_obj[sl, 1][None, :], 0.0), ny[:, sl]))
                nz[:, sl].copy_(torch.where(closer, torch.where(side, 0.0, torch.where(top, 1.0, -1.0)), nz[:, sl]))
                px = o[0] + r_obj * dirs[sl, 0][None, :]
                py = o[1] + r_obj * dirs[sl, 1][None, :]
                s0[:, sl].copy_(torch.where(closer, torch.where(side, along[sl][None, :], px), s0[:, sl]))
                s1[:, sl].copy_(torch.where(closer, torch.where(side, z_in, py), s1[:, sl]))
    depth = torch.where(obj_hit, r_h / cos_p, rays.range)
    out = Cast(surface, depth, rays.range, element, rays.phi, dirs, col_wall, col_along)
    if appearance:
        px = o[0] + r_h * dirs[None, :, 0]
        py = o[1] + r_h * dirs[None, :, 1]
        fc = ~(is_wall | obj_hit)
        # floor/ceiling: exact heights (no r * tan round-off near the poles), texture at world x, y
        pz = torch.where(fc, torch.where(up, room.ceiling_z, room.floor_z), zc + r_h * tan_p)
        s0 = torch.where(fc, px, s0)
        s1 = torch.where(fc, py, s1)
        out.st, out.normal, out.points = [s0, s1], [nx, ny, nz], [px, py, pz]
    return out


def _inward_normals(polygon: np.ndarray) -> np.ndarray:
    e = np.roll(polygon, -1, 0) - polygon
    n = np.stack([-e[:, 1], e[:, 0]], 1)
    return cast(np.ndarray, n / np.linalg.norm(n, axis=1, keepdims=True))


def _colour(cast: Cast, look: Look, num_surfaces: int) -> torch.Tensor:
    """Linear RGB ``(H, W, 3)``: albedo (one batched lookup per material) times shading."""
    assert cast.st is not None and cast.normal is not None and cast.points is not None  # cast with appearance
    H, W = cast.surface.shape
    flat_surface = cast.surface.reshape(-1)
    lx, ly, lz = (float(v) for v in look.light)
    dx, dy, dz = lx - cast.points[0], ly - cast.points[1], lz - cast.points[2]
    dist2 = dx * dx + dy * dy + dz * dz
    cos = (dx * cast.normal[0] + dy * cast.normal[1] + dz * cast.normal[2]) * torch.rsqrt(dist2.clamp_min(1e-12))
    shading = (look.ambient + look.diffuse * cos.clamp_min(0.0) / (1.0 + 0.05 * dist2)).reshape(-1)
    s0, s1 = cast.st[0].reshape(-1), cast.st[1].reshape(-1)
    rgb = torch.empty(H * W, 3, dtype=torch.float32)
    mats = look.materials()
    counts = torch.bincount(flat_surface, minlength=num_surfaces).tolist()
    for code, count in enumerate(counts):
        if count == 0:
            continue
        mat = mats[code]
        if count == H * W:
            idx = None
        else:
            idx = torch.nonzero(flat_surface == code, as_tuple=True)[0]
        st = torch.stack([s0, s1], -1) if idx is None else torch.stack([s0[idx], s1[idx]], -1)
        albedo = mat.lookup(st)
        if not mat.emissive:
            albedo = albedo * (shading if idx is None else shading[idx])[:, None]
        if idx is None:
            rgb = albedo
        else:
            rgb.index_copy_(0, idx, albedo)
    return rgb.reshape(H, W, 3)


def check_render_size(height: int, supersample: int) -> None:
    """``ValueError`` unless ``height`` is a positive even number and ``supersample`` at least 1."""
    if height < 2 or height % 2:
        raise ValueError(f"height: must be a positive even number, got {height}")
    if supersample < 1:
        raise ValueError(f"supersample: must be >= 1, got {supersample}")


def finish_rgb(
    rgb: torch.Tensor, supersample: int, exposure: float, white_balance: tuple[float, float, float]
) -> np.ndarray:
    """Linear RGB ``(s H, s W, 3)`` to the 8-bit image ``(H, W, 3)``: the view's exposure and white balance,
    the ``s x s`` box filter, clipping and rounding."""
    rgb = rgb * (torch.tensor(white_balance, dtype=torch.float32) * float(exposure))
    if supersample > 1:
        rgb = F.avg_pool2d(rgb.permute(2, 0, 1)[None], supersample)[0].permute(1, 2, 0)
    return (rgb.clamp(0, 1) * 255.0 + 0.5).to(torch.uint8).numpy()


def render_view(
    room: SyntheticRoom,
    look: Look,
    T_world_cam: np.ndarray,
    height: int,
    supersample: int = 2,
    exposure: float = 1.0,
    white_balance: tuple[float, float, float] = (1.0, 1.0, 1.0),
) -> ViewRender:
    """Render one gravity-aligned view of ``room``.

    Args:
        room: the room (polygon, heights, openings, furniture).
        look: materials and light.
        T_world_cam: ``(4, 4)`` camera-to-world pose (yaw + translation, camera inside the room).
        height: output height ``H`` (width ``2H``).
        supersample: RGB is rendered at ``s H x s W`` and box-filtered; other maps are at pixel centres.
        exposure: per-view gain on linear RGB.
        white_balance: per-view per-channel gains ``(3,)``.
    """
    check_render_size(height, supersample)
    if len(look.objects) != len(room.objects):
        raise ValueError(f"look.objects: expected {len(room.objects)} materials, got {len(look.objects)}")
    T = np.asarray(T_world_cam, dtype=np.float64)
    width = 2 * height
    num_surfaces = _OBJ + len(room.objects)
    s = int(supersample)
    base = cast_view(room, T, height, width, appearance=(s == 1))
    fine = base if s == 1 else cast_view(room, T, s * height, s * width, appearance=True)
    image = finish_rgb(_colour(fine, look, num_surfaces), s, exposure, white_balance)
    lut = torch.tensor([*SEMANTIC_OF_SURFACE] + [6] * len(room.objects), dtype=torch.uint8)
    semantic = lut[base.surface].numpy()
    layout = room_to_layout2d(room.polygon, room.floor_z, room.ceiling_z, T, height, width)
    planes = room_element_planes(room.polygon, room.floor_z, room.ceiling_z, T)
    return ViewRender(
        image=image,
        semantic=semantic,
        depth=base.depth.numpy().astype(np.float32),
        layout_depth=base.layout_range.numpy().astype(np.float32),
        element_index=base.element.to(torch.int16).numpy(),
        layout=layout,
        element_planes=planes,
    )
