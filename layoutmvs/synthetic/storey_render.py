"""Ray casting of a whole storey into equirectangular panoramas (torch, CPU): views see into the next rooms.

Walls are vertical and the camera gravity-aligned, so, as in :mod:`.render`, the horizontal part of every
hit depends on the column only. Per column (``W`` rays):

* a 2D cast against every face of the storey's walls: the boundary of the free space (every room's inner
  faces, each opening's gap through the wall's whole thickness, with its reveal faces), :func:`storey_geometry`;
* the rooms the ray passes through: it enters the next room where it crosses an opening's centre segment;
* each door's lintel (the wall above the door, up to the ceiling) as a box over the gap: its faces in line
  with the two rooms' wall faces and its soffit.

Then per pixel, broadcast over rows: floor and ceiling (one height each per storey), the wall where the
ray's height at the wall lies between them, a lintel face or soffit when closer. No Python loop runs over
pixels; loops run over doors and the rooms along a ray. Appearance follows :mod:`.render`: each room has its
:class:`~.render.Look` (materials, light); a pixel takes the materials and light of the room it sees.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch

from layoutmvs.layout.room_layout import (
    camera_yaw_position,
    column_directions,
    layout_raycast,
    room_element_planes,
    room_to_layout2d,
)

from .render import SURFACE_CEILING, SURFACE_FLOOR, SURFACE_WALL, Look, ViewRender, check_render_size, finish_rgb
from .storey import Storey, StoreyOpening

__all__ = ["StoreyGeometry", "StoreyCast", "storey_geometry", "cast_storey", "render_storey_view"]

#: Semantic class (docs/design.md) of the surface codes 0 ceiling, 1 floor, 2 wall.
_SEMANTIC = (1, 2, 3)


@dataclass
class StoreyGeometry:
    """What the caster needs of a storey (built once per storey by :func:`storey_geometry`).

    Attributes:
        a, e, n: ``(E, 2)`` float64 wall-face segments: start, vector to the end, unit normal into the free space.
        cross_a, cross_e: ``(K, 2)`` float64 the openings' centre segments (start, vector).
        cross_rooms: ``(K, 2)`` int64 the room indices each opening joins.
        doors: the openings with a lintel (their top below the ceiling).
        floor_z, ceiling_z, door_top: world heights (m).
    """

    a: torch.Tensor
    e: torch.Tensor
    n: torch.Tensor
    cross_a: torch.Tensor
    cross_e: torch.Tensor
    cross_rooms: torch.Tensor
    doors: list[StoreyOpening]
    floor_z: float
    ceiling_z: float
    door_top: float


def storey_geometry(storey: Storey) -> StoreyGeometry:
    """The wall faces, opening segments and lintels of ``storey``."""
    free = storey.free_space()  # oriented: exterior counter-clockwise, holes clockwise: free space on the left
    a_list, b_list = [], []
    for ring in [free.exterior, *free.interiors]:
        pts = np.asarray(ring.coords)
        a_list.append(pts[:-1])
        b_list.append(pts[1:])
    a, b = np.concatenate(a_list), np.concatenate(b_list)
    e = b - a
    keep = np.linalg.norm(e, axis=1) > 1e-9
    a, e = a[keep], e[keep]
    n = np.stack([-e[:, 1], e[:, 0]], 1) / np.linalg.norm(e, axis=1, keepdims=True)
    segs = np.array([o.segment() for o in storey.openings]).reshape(-1, 2, 2)
    rooms = [[storey.room_index(r) for r in o.rooms] for o in storey.openings]
    return StoreyGeometry(
        torch.as_tensor(a),
        torch.as_tensor(e),
        torch.as_tensor(n),
        torch.as_tensor(segs[:, 0].copy()),
        torch.as_tensor((segs[:, 1] - segs[:, 0]).copy()),
        torch.as_tensor(np.array(rooms, dtype=np.int64).reshape(-1, 2)),
        [o for o in storey.openings if o.top < storey.ceiling_z - 1e-6],
        storey.floor_z,
        storey.ceiling_z,
        storey.door_height,
    )


def _ray_segments(
    a: torch.Tensor, e: torch.Tensor, o: torch.Tensor, d: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """Distances ``t`` ``(W, E)`` along rays ``o + t d`` to segments ``a + s e`` (``inf``: missed) and ``s``."""
    w = a - o
    dx, dy = d[:, 0:1], d[:, 1:2]
    denom = dx * e[:, 1] - dy * e[:, 0]
    ok = denom.abs() > 1e-12
    safe = torch.where(ok, denom, torch.ones_like(denom))
    t = (w[:, 0] * e[:, 1] - w[:, 1] * e[:, 0]) / safe
    s = (w[:, 0] * dy - w[:, 1] * dx) / safe
    ok = ok & (t > 0) & (s >= -1e-9) & (s <= 1 + 1e-9)
    return torch.where(ok, t, torch.full_like(t, math.inf)), s


def _box_entry(
    op: StoreyOpening, o: torch.Tensor, d: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """Per-column entry/exit of the gap's footprint box: ``(t_in, t_out, normal (W, 2), hit)``."""
    u = torch.as_tensor(op.direction, dtype=d.dtype)
    v = torch.stack([-u[1], u[0]])
    R = torch.stack([u, v], 1)  # local -> world columns
    ol = (o - torch.as_tensor(op.center, dtype=d.dtype)) @ R
    dl = d @ R
    half = d.new_tensor([op.width / 2, op.thickness / 2])
    dsafe = torch.where(dl.abs() < 1e-12, torch.full_like(dl, 1e-12), dl)
    t1, t2 = (-half - ol) / dsafe, (half - ol) / dsafe
    t_in, axis = torch.minimum(t1, t2).max(dim=1)
    t_out = torch.maximum(t1, t2).min(dim=1).values
    sign = -torch.sign(torch.gather(dl, 1, axis[:, None]))[:, 0]
    normal = torch.where((axis == 0)[:, None], u[None, :], v[None, :]) * sign[:, None]
    return t_in, t_out, normal, (t_in < t_out) & (t_in > 0)


@dataclass
class StoreyCast:
    """Per-pixel results of :func:`cast_storey` (``(H, W)`` each; appearance lists only with ``appearance``).

    Attributes:
        surface: int64 0 ceiling, 1 floor, 2 wall (lintels included).
        room: int64 index of the room whose surface the pixel sees.
        depth: float32 range to it (m).
        st, normal, points: surface coordinates (2 x), world normals (3 x), world points (3 x).
    """

    surface: torch.Tensor
    room: torch.Tensor
    depth: torch.Tensor
    st: list[torch.Tensor] | None = None
    normal: list[torch.Tensor] | None = None
    points: list[torch.Tensor] | None = None


def cast_storey(
    geom: StoreyGeometry, room_index: int, T_world_cam: np.ndarray, height: int, appearance: bool
) -> StoreyCast:
    """Cast every pixel-centre ray of a ``height x 2 height`` view from a camera in room ``room_index``."""
    W, H = 2 * height, height
    yaw, cam = camera_yaw_position(T_world_cam)
    zc, fz, cz = float(cam[2]), geom.floor_z, geom.ceiling_z
    if not fz < zc < cz:
        raise ValueError(f"camera height z={zc:.3f} is not between floor {fz} and ceiling {cz}")
    o = torch.as_tensor(cam[:2], dtype=torch.float64)
    dirs64 = column_directions(W, yaw, torch.float64)
    t_edge, _ = _ray_segments(geom.a, geom.e, o, dirs64)
    r64, edge = t_edge.min(dim=1)
    if not bool(torch.isfinite(r64).all()):
        raise ValueError("camera is not inside the storey (some columns see no wall)")
    # rooms along each column: the ray enters the next room where it crosses an opening's centre segment
    t_cross, _ = _ray_segments(geom.cross_a, geom.cross_e, o, dirs64)
    t_cross = torch.where(t_cross < r64[:, None], t_cross, math.inf)
    t_cross, order = torch.sort(t_cross, dim=1)
    k = int(torch.isfinite(t_cross).sum(dim=1).max()) if t_cross.numel() else 0
    t_cross, order = t_cross[:, :k], order[:, :k]
    runs = [torch.full((W,), room_index, dtype=torch.int64)]
    for j in range(k):
        pair = geom.cross_rooms[order[:, j]]  # (W, 2)
        cur = runs[-1]
        nxt = torch.where(cur == pair[:, 0], pair[:, 1], pair[:, 0])
        runs.append(torch.where(torch.isfinite(t_cross[:, j]), nxt, cur))
    runs_t = torch.stack(runs, 1)  # (W, k + 1)
    dt = torch.float32
    v = torch.arange(H, dtype=torch.float64) + 0.5
    phi = (math.pi * (0.5 - v / H)).to(dt)
    tan_p, sin_p, cos_p = torch.tan(phi)[:, None], torch.sin(phi)[:, None], torch.cos(phi)[:, None]
    up = phi[:, None] >= 0
    r = r64.to(dt)
    z_wall = zc + r[None, :] * tan_p
    is_wall = (z_wall >= fz) & (z_wall <= cz)
    fc_r = torch.where(up, (cz - zc) / tan_p.clamp_min(1e-12), (zc - fz) / (-tan_p).clamp_min(1e-12))
    fc_range = torch.where(up, (cz - zc) / sin_p.clamp_min(1e-12), (zc - fz) / (-sin_p).clamp_min(1e-12))
    r_h = torch.where(is_wall, r[None, :], fc_r)
    depth = torch.where(is_wall, r[None, :] / cos_p, fc_range)
    surface = torch.where(is_wall, SURFACE_WALL, torch.where(up, SURFACE_CEILING, SURFACE_FLOOR))
    dirs = dirs64.to(dt)
    if appearance:
        n_col = geom.n.to(dt)[edge]  # (W, 2)
        px_col = float(cam[0]) + r * dirs[:, 0]
        py_col = float(cam[1]) + r * dirs[:, 1]
        s_col = -px_col * n_col[:, 1] + py_col * n_col[:, 0]  # along the face: tangent (-n_y, n_x)
        nx = torch.where(is_wall, n_col[None, :, 0], 0.0)
        ny = torch.where(is_wall, n_col[None, :, 1], 0.0)
        nz = torch.where(is_wall, 0.0, torch.where(up, -1.0, 1.0))
        s0 = torch.where(is_wall, s_col[None, :], 0.0)
        s1 = torch.where(is_wall, z_wall, 0.0)
    soffit = torch.zeros(H, W, dtype=torch.bool)
    for op in geom.doors:
        t_in, t_out, n_box, hit = _box_entry(op, o, dirs64)
        cols = torch.nonzero(hit & (t_in < r64), as_tuple=True)[0]
        if cols.numel() == 0:
            continue
        ti, to = t_in[cols].to(dt)[None, :], t_out[cols].to(dt)[None, :]
        z_in = zc + ti * tan_p
        side = (z_in >= op.top) & (z_in <= cz)
        r_bot = (op.top - zc) / torch.where(tan_p > 0, tan_p, 1.0)
        bot = (z_in < op.top) & (tan_p > 0) & (r_bot <= to)
        r_l = torch.where(side, ti, r_bot)
        cur = r_h[:, cols]
        closer = (side | bot) & (r_l < cur)
        if not bool(closer.any()):
            continue
        r_h[:, cols] = torch.where(closer, r_l, cur)
        depth[:, cols] = torch.where(closer, r_l / cos_p, depth[:, cols])
        surface[:, cols] = torch.where(closer, SURFACE_WALL, surface[:, cols])
        soffit[:, cols] |= closer & ~side
        if appearance:
            nb = n_box[cols].to(dt)
            nx[:, cols] = torch.where(closer, torch.where(side, nb[None, :, 0], 0.0), nx[:, cols])
            ny[:, cols] = torch.where(closer, torch.where(side, nb[None, :, 1], 0.0), ny[:, cols])
            nz[:, cols] = torch.where(closer, torch.where(side, 0.0, -1.0), nz[:, cols])
            px = float(cam[0]) + r_l * dirs[cols, 0][None, :]
            py = float(cam[1]) + r_l * dirs[cols, 1][None, :]
            s_side = -px * nb[None, :, 1] + py * nb[None, :, 0]
            s0[:, cols] = torch.where(closer, torch.where(side, s_side, px), s0[:, cols])
            s1[:, cols] = torch.where(closer, torch.where(side, z_in, py), s1[:, cols])
    if k:
        count = (t_cross.to(dt)[None, :, :] < r_h[:, :, None]).sum(dim=2)  # (H, W) crossings before the hit
        room = torch.gather(runs_t[None].expand(H, W, k + 1), 2, count[..., None])[..., 0]
    else:
        room = torch.full((H, W), room_index, dtype=torch.int64)
    out = StoreyCast(surface, room, depth)
    if appearance:
        px = float(cam[0]) + r_h * dirs[None, :, 0]
        py = float(cam[1]) + r_h * dirs[None, :, 1]
        fc = surface != SURFACE_WALL
        pz = torch.where(fc, torch.where(up, cz, fz), zc + r_h * tan_p)
        pz = torch.where(soffit, geom.door_top, pz)  # a soffit lies at the doors' top
        out.st = [torch.where(fc, px, s0), torch.where(fc, py, s1)]
        out.normal, out.points = [nx, ny, nz], [px, py, pz]
    return out


def _colour(cast: StoreyCast, looks: list[Look]) -> torch.Tensor:
    """Linear RGB ``(H, W, 3)``: per room and surface one batched material lookup, times the room's shading."""
    H, W = cast.surface.shape
    assert cast.points is not None and cast.normal is not None and cast.st is not None
    room = cast.room.reshape(-1)
    lights = torch.tensor(np.array([lk.light for lk in looks]), dtype=torch.float32)[room]  # (M, 3)
    ambient = torch.tensor([lk.ambient for lk in looks], dtype=torch.float32)[room]
    diffuse = torch.tensor([lk.diffuse for lk in looks], dtype=torch.float32)[room]
    p = [c.reshape(-1) for c in cast.points]
    nrm = [c.reshape(-1) for c in cast.normal]
    dx, dy, dz = lights[:, 0] - p[0], lights[:, 1] - p[1], lights[:, 2] - p[2]
    dist2 = dx * dx + dy * dy + dz * dz
    cos = (dx * nrm[0] + dy * nrm[1] + dz * nrm[2]) * torch.rsqrt(dist2.clamp_min(1e-12))
    shading = ambient + diffuse * cos.clamp_min(0.0) / (1.0 + 0.05 * dist2)
    st = torch.stack([cast.st[0].reshape(-1), cast.st[1].reshape(-1)], -1)
    code = room * 3 + cast.surface.reshape(-1)
    rgb = torch.empty(H * W, 3, dtype=torch.float32)
    for c in torch.unique(code).tolist():
        idx = torch.nonzero(code == c, as_tuple=True)[0]
        look = looks[c // 3]
        mat = (look.ceiling, look.floor, look.wall)[c % 3]
        albedo = mat.lookup(st[idx])
        if not mat.emissive:
            albedo = albedo * shading[idx][:, None]
        rgb.index_copy_(0, idx, albedo)
    return rgb.reshape(H, W, 3)


def render_storey_view(
    storey: Storey,
    geom: StoreyGeometry,
    looks: list[Look],
    room_id: str,
    T_world_cam: np.ndarray,
    height: int,
    supersample: int = 2,
    exposure: float = 1.0,
    white_balance: tuple[float, float, float] = (1.0, 1.0, 1.0),
) -> ViewRender:
    """Render one gravity-aligned view from room ``room_id`` of ``storey`` (one :class:`Look` per room).

    ``depth`` and ``semantic`` are what the ray hits, in any room; ``layout``, ``layout_depth``,
    ``element_index`` and ``element_planes`` are the view's own room's (closed across its openings).
    """
    check_render_size(height, supersample)
    if len(looks) != len(storey.rooms):
        raise ValueError(f"looks: expected {len(storey.rooms)} (one per room), got {len(looks)}")
    T = np.asarray(T_world_cam, dtype=np.float64)
    k = storey.room_index(room_id)
    room = storey.rooms[k]
    s = int(supersample)
    base = cast_storey(geom, k, T, height, appearance=(s == 1))
    fine = base if s == 1 else cast_storey(geom, k, T, s * height, appearance=True)
    image = finish_rgb(_colour(fine, looks), s, exposure, white_balance)
    semantic = torch.tensor(_SEMANTIC, dtype=torch.uint8)[base.surface].numpy()
    width = 2 * height
    rays = layout_raycast(room.polygon, storey.floor_z, storey.ceiling_z, T, height, width, dtype=torch.float32)
    return ViewRender(
        image=image,
        semantic=semantic,
        depth=base.depth.numpy().astype(np.float32),
        layout_depth=rays.range.numpy().astype(np.float32),
        element_index=rays.element.to(torch.int16).numpy(),
        layout=room_to_layout2d(room.polygon, storey.floor_z, storey.ceiling_z, T, height, width),
        element_planes=room_element_planes(room.polygon, storey.floor_z, storey.ceiling_z, T),
    )
