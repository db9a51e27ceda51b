"""The photo-real renderer of the ``real`` preset: real materials and light, open doors, the capture.

:func:`render_real_view` casts the same rays as :func:`~.render.render_view` (so semantic classes,
layout range, element index, 2D layout and element planes are the bare room's, exactly) and adds:

* light from :mod:`.lighting` (ceiling lamps and windows with falloff and soft shadows, ambient
  occlusion at edges, corners and under furniture): baked per room, identical from every view;
* painted walls with low-frequency shading, wood / tile / carpet floors, baseboards, crown moulding
  and casings (appearance bands: the walls stay planes), window frames around over-exposed exteriors,
  emissive ceiling lamps, built-ins and door leaves (:mod:`.fixtures`);
* open doors: the ray goes on through the doorway, meets the jamb or a box-shaped room, corridor or
  closet behind the wall; the full range follows it (semantic class 4, the layout runs across);
* the capture (:mod:`.capture`): the tripod at the nadir (class 6, its range in ``depth``), then
  exposure, white balance, vignetting, the stitching seam, blur, noise, tone curve and JPEG.

Scene appearance is a function of the surface point only; everything per view is in
:class:`~.capture.CameraEffects`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, cast

import numpy as np
import torch

from layoutmvs.geometry import column_to_longitude
from layoutmvs.layout.room_layout import camera_yaw_position, room_element_planes, room_to_layout2d

from .capture import CameraEffects, apply_camera, tripod_hits
from .fixtures import Fixtures, OpenDoor, add_lamps, random_real_room
from .lighting import LightMaps, bake_light_maps, object_light
from .materials import (
    Material,
    exterior_material,
    flat_material,
    paint_material,
    panel_material,
    procedural_texture,
    real_floor_material,
)
from .render import (
    SEMANTIC_OF_SURFACE,
    SURFACE_CEILING,
    SURFACE_DOOR,
    SURFACE_FLOOR,
    SURFACE_OBJECT,
    SURFACE_WALL,
    SURFACE_WINDOW,
    Cast,
    Look,
    ViewRender,
    cast_view,
)
from .rooms import SyntheticRoom, random_cameras

__all__ = ["RealLook", "random_real_look", "random_real_scene", "render_real_view"]


@dataclass
class RealLook:
    """The appearance of one real room.

    Attributes:
        look: the room's materials (windows: the exterior, emissive; objects: one per ``room.objects``).
        fixtures: trims, open doors, lights, which objects are built-ins / door leaves / lamps.
        light: the baked light maps.
        beyond: per open door, the (wall, floor, ceiling) materials of the space behind it.
        window_gain, lamp_gain: radiance of the exteriors and the lamps (over-exposed at key 0.18).
        exposure: the room's reference exposure (the neutral camera's).
        brightness: the room's typical irradiance (sets the light of the spaces behind open doors).
    """

    look: Look
    fixtures: Fixtures
    light: LightMaps
    beyond: list[tuple[Material, Material, Material]] = field(default_factory=list)
    window_gain: float = 4.0
    lamp_gain: float = 6.0
    exposure: float = 1.0
    brightness: float = 1.0


def random_real_look(
    rng: np.random.Generator, room: SyntheticRoom, fixtures: Fixtures, smooth: bool = False
) -> RealLook:
    """Materials for ``room`` and its baked light (``smooth``: low-frequency procedural textures only)."""

    def sm() -> Material:
        return procedural_texture(rng, "noise", smooth=True)

    wall = sm() if smooth else (paint_material(rng) if rng.random() < 0.85 else procedural_texture(rng))
    floor = sm() if smooth else real_floor_material(rng)
    ceiling = sm() if smooth else paint_material(rng, np.full(3, rng.uniform(0.85, 0.93)), 0.03)
    door = sm() if smooth else (panel_material(rng) if rng.random() < 0.5 else procedural_texture(rng, "wood"))
    width = float(rng.uniform(3.0, 8.0))
    window = sm() if smooth else exterior_material(rng, width)
    window.emissive = True
    objects: list[Material] = []
    lamps, builtins = set(fixtures.lamps), set(fixtures.builtins)
    for k in range(len(room.objects)):
        if k in lamps:
            objects.append(flat_material(np.array([1.0, 0.95, 0.85]), emissive=True))
        elif smooth:
            objects.append(sm())
        elif k in builtins:
            objects.append(panel_material(rng))
        else:
            kind = rng.choice(["wood", "noise", "paint", "stripes"], p=[0.35, 0.35, 0.2, 0.1])
            objects.append(paint_material(rng) if kind == "paint" else procedural_texture(rng, str(kind)))
    beyond = []
    for od in fixtures.open_doors:
        if smooth:
            beyond.append((sm(), sm(), sm()))
            continue
        bw = procedural_texture(rng, "stripes") if od.kind == "closet" else paint_material(rng)
        bf = floor if rng.random() < 0.5 else real_floor_material(rng)
        beyond.append((bw, bf, ceiling))
    light = bake_light_maps(room, fixtures)
    typical = float(torch.quantile(light.wall.texture.mean(1).reshape(-1), 0.5))
    return RealLook(
        Look(wall, floor, ceiling, door, window, objects),
        fixtures,
        light,
        beyond,
        window_gain=float(rng.uniform(4.0, 15.0)) * typical,
        lamp_gain=float(rng.uniform(4.0, 12.0)) * typical,
        exposure=0.18 / max(0.6 * typical, 1e-6),
        brightness=typical,
    )


def random_real_scene(
    rng: np.random.Generator,
    shape: str,
    views: int,
    furniture: tuple[int, int] = (2, 6),
    per_view_height: bool = False,
    smooth: bool = False,
) -> tuple[SyntheticRoom, RealLook, list[np.ndarray]] | None:
    """A real room, its look and ``views`` camera centres; ``None`` when the cameras do not fit.

    Free furniture is removed (last first) until the cameras fit; built-ins and door leaves stay.
    """
    room, fixtures = random_real_room(rng, shape, furniture)
    while True:
        cams = random_cameras(rng, room.polygon, room.objects, views, per_view_height=per_view_height)
        if cams is not None or len(room.objects) <= fixtures.num_fixed:
            break
        room.objects.pop()
    if cams is None:
        return None
    add_lamps(rng, room, fixtures)
    return room, random_real_look(rng, room, fixtures, smooth), cams


# --------------------------------------------------------------------------- open doors


def _exit(pos: torch.Tensor, vel: torch.Tensor, lo: float, hi: float) -> torch.Tensor:
    """Ray parameter where ``pos + t vel`` leaves ``[lo, hi]`` (inf when it does not move)."""
    inf = torch.full_like(pos, math.inf)
    return torch.where(vel > 1e-9, (hi - pos) / vel, torch.where(vel < -1e-9, (lo - pos) / vel, inf))


def _through_door(
    p: torch.Tensor, b: torch.Tensor, room: SyntheticRoom, od: OpenDoor
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """Follow rays ``b`` ``(M, 3)`` from wall points ``p`` ``(M, 3)`` through open door ``od``.

    Returns ``(t, face, hit, normal, local)``: extra range ``(M,)``, face code ``(M,)`` (0 jamb side,
    1 lintel, 2 threshold, 3 side wall, 4 ceiling, 5 floor, 6 back wall, the last four behind the
    wall), world hit points and normals ``(M, 3)``, and wall-local ``(s, q, z)`` ``(M, 3)``.
    """
    op = room.openings[od.opening]
    poly = room.polygon
    a = p.new_tensor(poly[op.wall])
    d = p.new_tensor(poly[(op.wall + 1) % len(poly)]) - a
    d = d / torch.linalg.vector_norm(d)
    m = torch.stack([d[1], -d[0]])  # outward normal: behind the wall
    rel = p[:, :2] - a
    s, q, z = rel @ d, rel @ m, p[:, 2]
    ds, dq, dz = b[:, :2] @ d, (b[:, :2] @ m).clamp_min(1e-6), b[:, 2]
    fz = room.floor_z
    t_j = torch.stack([_exit(s, ds, op.s0, op.s1), _exit(z, dz, fz, op.z1), (od.thickness - q) / dq], 1)
    t1, f1 = t_j.min(1)
    s2, z2, q2 = s + t1 * ds, z + t1 * dz, q + t1 * dq
    t_b = torch.stack(
        [
            _exit(s2, ds, od.left, od.right),
            _exit(z2, dz, fz, fz + od.height),
            (od.thickness + od.depth - q2) / dq,
        ],
        1,
    )
    t2, f2 = t_b.min(1)
    through = f1 == 2
    t = torch.where(through, t1 + t2, t1)
    # faces: jamb side 0 / lintel 1 / threshold 2; behind: side 3, ceiling 4, floor 5, back 6
    f_j = torch.where(f1 == 0, 0, torch.where(dz > 0, 1, 2))
    f_b = torch.where(f2 == 0, 3, torch.where(f2 == 1, torch.where(dz > 0, 4, 5), 6))
    face = torch.where(through, f_b, f_j)
    hit = p + t[:, None] * b
    zero = torch.zeros_like(s)
    sgn = -torch.sign(ds)  # a side face met going +d faces -d
    side_n = torch.stack([sgn * d[0], sgn * d[1], zero], 1)
    up = torch.stack([zero, zero, torch.where(dz > 0, -1.0, 1.0)], 1)
    back = torch.stack([-m[0] + zero, -m[1] + zero, zero], 1)
    is_side = (face == 0) | (face == 3)
    is_hor = (face == 1) | (face == 2) | (face == 4) | (face == 5)
    normal = torch.where(is_side[:, None], side_n, torch.where(is_hor[:, None], up, back))
    local = torch.stack([s + t * ds, q + t * dq, z + t * dz], 1)
    return t, face, hit, normal, local


def _door_pixels(cast: Cast, room: SyntheticRoom, od: OpenDoor) -> torch.Tensor:
    """Flat indices of the pixels of ``cast`` that see open door ``od``."""
    op = room.openings[od.opening]
    col = (cast.col_wall == op.wall) & (cast.col_along >= op.s0) & (cast.col_along <= op.s1)
    if not bool(col.any()):
        return torch.zeros(0, dtype=torch.long)
    m = (cast.surface == SURFACE_DOOR) & col[None, :]
    return torch.nonzero(m.reshape(-1), as_tuple=True)[0]


def _bearings(cast: Cast, idx: torch.Tensor) -> torch.Tensor:
    """World bearings ``(M, 3)`` of flat pixel indices ``idx``."""
    W = cast.col_dir.shape[0]
    r, c = idx // W, idx % W
    ph = cast.phi[r]
    cd = cast.col_dir[c]
    return torch.stack([torch.cos(ph) * cd[:, 0], torch.cos(ph) * cd[:, 1], torch.sin(ph)], 1)


def _beyond_colour(
    look: RealLook,
    room: SyntheticRoom,
    k: int,
    face: torch.Tensor,
    hit: torch.Tensor,
    normal: torch.Tensor,
    local: torch.Tensor,
) -> torch.Tensor:
    """Linear radiance ``(M, 3)`` of what open door ``k`` shows."""
    od = look.fixtures.open_doors[k]
    wall_m, floor_m, ceil_m = look.beyond[k]
    s, q, z = local[:, 0], local[:, 1], local[:, 2]
    st = torch.where(
        (face == 3)[:, None] | (face == 0)[:, None],
        torch.stack([q, z], 1),
        torch.where((face == 6)[:, None], torch.stack([s, z], 1), hit[:, :2]),
    )
    rgb = torch.empty(hit.shape[0], 3)
    groups = ((0, 1, 2), (3, 6), (4,), (5,))
    for codes, mat in zip(groups, (None, wall_m, ceil_m, floor_m), strict=True):
        sel = torch.zeros_like(face, dtype=torch.bool)
        for c in codes:
            sel |= face == c
        idx = torch.nonzero(sel, as_tuple=True)[0]
        if idx.numel() == 0:
            continue
        if mat is None:  # the jamb: trim colour under the room's light
            e = object_light(hit[idx], normal[idx], look.fixtures, room.floor_z)
            rgb[idx] = hit.new_tensor(look.fixtures.trim.color)[None, :] * e
        else:
            rgb[idx] = mat.lookup(st[idx])
    behind = face >= 3
    fz = room.floor_z
    dists = [s - od.left, od.right - s, q - od.thickness, od.thickness + od.depth - q, z - fz, fz + od.height - z]
    own = [face == 3, face == 3, torch.zeros_like(behind), face == 6, face == 5, face == 4]
    occ = torch.ones_like(s)
    for dist, mine in zip(dists, own, strict=True):
        occ = occ * torch.where(mine, 1.0, 1.0 - 0.45 * torch.exp(-dist.clamp_min(0) / 0.25))
    fall = torch.exp(-(q - od.thickness).clamp_min(0) / max(2.0 * od.depth, 1.0))
    shade = look.brightness * od.brightness * (0.75 + 0.25 * normal[:, 2].abs()) * occ * fall
    rgb[behind] = rgb[behind] * shade[behind, None]
    return rgb


# --------------------------------------------------------------------------- colour


def _wall_trims(
    albedo: torch.Tensor, st: torch.Tensor, cols: torch.Tensor, cast: Cast, room: SyntheticRoom, fixtures: Fixtures
) -> None:
    """Paint baseboards, crown moulding and casings into wall ``albedo`` ``(M, 3)`` in place.

    ``st`` ``(M, 2)``: the pixels' wall coordinates; ``cols`` ``(M,)``: their columns in ``cast``.
    """
    trim = fixtures.trim
    color = albedo.new_tensor(trim.color)
    z = st[:, 1] - room.floor_z
    h = room.ceiling_z - room.floor_z
    if trim.baseboard > 0:
        m = z < trim.baseboard
        albedo[m] = color * torch.where(z[m] > trim.baseboard - 0.012, 0.78, 1.0)[:, None]
    if trim.moulding > 0:
        m = z > h - trim.moulding
        prof = 0.8 + 0.2 * torch.cos(math.pi * (h - z[m]) / trim.moulding) ** 2
        albedo[m] = color * prof[:, None]
    cw = trim.casing
    # casings: first the columns that may see one (a wall's columns share its along-wall coordinate)
    near = [
        (op, (cast.col_wall == op.wall) & (cast.col_along > op.s0 - cw) & (cast.col_along < op.s1 + cw))
        for op in room.openings
    ]
    near = [(op, c) for op, c in near if bool(c.any())]
    if not near:
        return
    any_col = torch.stack([c for _, c in near]).any(0)
    sub = torch.nonzero(any_col[cols], as_tuple=True)[0]
    if sub.numel() == 0:
        return
    zs, cs = z[sub], cols[sub]
    along = cast.col_along[cs]
    paint = torch.zeros_like(zs, dtype=torch.bool)
    edge = torch.zeros_like(paint)
    for op, col in near:
        m = col[cs] & (zs < op.z1 + cw) & (zs > op.z0 - cw)
        paint |= m
        edge |= m & ((along < op.s0 - cw + 0.01) | (along > op.s1 + cw - 0.01) | (zs > op.z1 + cw - 0.01))
    k = sub[paint]
    albedo[k] = color * torch.where(edge[paint], 0.75, 1.0)[:, None]


def _window_colour(
    albedo: torch.Tensor, e_wall: torch.Tensor, st: torch.Tensor, room: SyntheticRoom, look: RealLook, perim: np.ndarray
) -> torch.Tensor:
    """Radiance ``(M, 3)`` of window pixels: frames and mullions (lit trim) around the exterior."""
    fw = 0.05
    s, z = st[:, 0], st[:, 1]
    frame = torch.zeros_like(s, dtype=torch.bool)
    for op in room.openings:
        if op.kind != "window":
            continue
        rel = s - float(perim[op.wall])
        on = (rel >= op.s0 - 1e-4) & (rel <= op.s1 + 1e-4)
        f = (rel < op.s0 + fw) | (rel > op.s1 - fw) | (z < op.z0 + fw) | (z > op.z1 - fw)
        if op.s1 - op.s0 > 1.0:
            f |= (rel - 0.5 * (op.s0 + op.s1)).abs() < fw / 2
        frame |= on & f
    trim = albedo.new_tensor(look.fixtures.trim.color)[None, :] * e_wall
    return torch.where(frame[:, None], trim, albedo * look.window_gain)


def _radiance(cast: Cast, room: SyntheticRoom, look: RealLook) -> torch.Tensor:
    """Linear scene radiance ``(M, 3)`` (flat over pixels) of the room's own surfaces."""
    assert cast.st is not None and cast.normal is not None and cast.points is not None  # cast with appearance
    surf = cast.surface.reshape(-1)
    s0, s1 = cast.st[0].reshape(-1), cast.st[1].reshape(-1)
    mats = look.look.materials()
    lamps = set(look.fixtures.lamps)
    lengths = room.wall_lengths()
    perim = np.concatenate([[0.0], np.cumsum(lengths)])
    rgb = torch.empty(surf.shape[0], 3)
    counts = torch.bincount(surf, minlength=SURFACE_OBJECT + len(room.objects)).tolist()
    # one stable sort groups the pixels by surface (cheaper than a scan per surface)
    groups = torch.sort(surf.to(torch.int16), stable=True).indices.split(counts)  # type: ignore[no-untyped-call]  # torch leaves Tensor.split unannotated
    lit: list[torch.Tensor] = []  # pixels of lit furniture
    for code, count in enumerate(counts):
        if count == 0:
            continue
        idx = None if count == surf.shape[0] else groups[code]
        st = torch.stack([s0, s1], 1) if idx is None else torch.stack([s0[idx], s1[idx]], 1)
        albedo = mats[code].lookup(st)
        if code == SURFACE_CEILING:
            col = albedo * look.light.ceiling.lookup(st)
        elif code == SURFACE_FLOOR:
            col = albedo * look.light.floor.lookup(st)
        elif code == SURFACE_WALL:
            albedo = albedo.contiguous()
            cols = (torch.arange(surf.shape[0]) if idx is None else idx) % cast.col_dir.shape[0]
            _wall_trims(albedo, st, cols, cast, room, look.fixtures)
            col = albedo * look.light.wall.lookup(st)
        elif code == SURFACE_DOOR:
            col = albedo * look.light.wall.lookup(st)
        elif code == SURFACE_WINDOW:
            col = _window_colour(albedo, look.light.wall.lookup(st), st, room, look, perim)
        elif code - SURFACE_OBJECT in lamps:
            col = albedo * look.lamp_gain
        else:
            col = albedo
            lit.append(torch.arange(surf.shape[0]) if idx is None else idx)
        if idx is None:
            rgb = col.contiguous()
        else:
            rgb.index_copy_(0, idx, col)
    if lit:  # furniture: per-pixel light, all pieces at once
        idx = torch.cat(lit)
        pts = torch.stack([c.reshape(-1)[idx] for c in cast.points], 1)
        nrm = torch.stack([c.reshape(-1)[idx] for c in cast.normal], 1)
        rgb.index_copy_(0, idx, rgb[idx] * object_light(pts, nrm, look.fixtures, room.floor_z))
    return rgb


def render_real_view(
    room: SyntheticRoom,
    look: RealLook,
    T_world_cam: np.ndarray,
    height: int,
    supersample: int = 2,
    effects: CameraEffects | None = None,
) -> tuple[ViewRender, dict[str, Any]]:
    """Render one view of a real room (same outputs and ground truth as :func:`~.render.render_view`).

    Args:
        effects: the view's camera and tripod; ``None``: a neutral camera (the room's exposure, gamma
            2.2) and no tripod.

    Returns:
        The render and ``{"exposure": ...}`` (the exposure the camera applied).
    """
    if height < 2 or height % 2:
        raise ValueError(f"height: must be a positive even number, got {height}")
    if supersample < 1:
        raise ValueError(f"supersample: must be >= 1, got {supersample}")
    if len(look.look.objects) != len(room.objects):
        raise ValueError(f"look.objects: expected {len(room.objects)} materials, got {len(look.look.objects)}")
    T = np.asarray(T_world_cam, dtype=np.float64)
    _yaw, cam = camera_yaw_position(T)
    width = 2 * height
    s = int(supersample)
    base = cast_view(room, T, height, width, appearance=False)
    fine = cast_view(room, T, s * height, s * width, appearance=True)
    cam_t = torch.tensor(cam, dtype=torch.float32)
    cam_h = float(cam[2] - room.floor_z)
    tripod = None if effects is None else effects.tripod
    # colour at the fine resolution
    rgb = _radiance(fine, room, look)
    fine_range = fine.depth.reshape(-1)
    for k, od in enumerate(look.fixtures.open_doors):
        idx = _door_pixels(fine, room, od)
        if idx.numel() == 0:
            continue
        b = _bearings(fine, idx)
        _t, face, hit, normal, local = _through_door(cam_t + fine_range[idx, None] * b, b, room, od)
        rgb[idx] = _beyond_colour(look, room, k, face, hit, normal, local)
    rgb = rgb.reshape(s * height, s * width, 3)
    if tripod is not None:
        r0, rng_t, n_t = tripod_hits(tripod, fine.phi, fine.col_dir, cam_h)
        hit = rng_t < fine.depth[r0:]
        if bool(hit.any()):
            b = _bearings(fine, torch.nonzero(hit.reshape(-1), as_tuple=True)[0] + r0 * s * width)
            pts = cam_t + rng_t[hit][:, None] * b
            e = object_light(pts, n_t[hit], look.fixtures, room.floor_z)
            rgb[r0:][hit] = torch.tensor(tripod.albedo, dtype=torch.float32) * e
    if s > 1:  # box filter (strided sums: faster than avg_pool2d on a channels-last image)
        rgb = cast(
            torch.Tensor, sum(rgb[i::s, j::s] for i in range(s) for j in range(s)) * (1.0 / (s * s))
        )  # s*s terms
    # ground truth at the base resolution
    depth = base.depth.clone()
    flat = depth.view(-1)
    for od in look.fixtures.open_doors:
        idx = _door_pixels(base, room, od)
        if idx.numel() == 0:
            continue
        b = _bearings(base, idx)
        t, *_ = _through_door(cam_t + flat[idx, None] * b, b, room, od)
        flat[idx] = flat[idx] + t
    classes = [*SEMANTIC_OF_SURFACE, *look.fixtures.object_classes(len(room.objects))]
    semantic = torch.tensor(classes, dtype=torch.uint8)[base.surface]
    if tripod is not None:
        r0, rng_t, _n = tripod_hits(tripod, base.phi, base.col_dir, cam_h)
        hit = rng_t < depth[r0:]
        depth[r0:] = torch.where(hit, rng_t, depth[r0:])
        semantic[r0:] = torch.where(hit, 6, semantic[r0:])
    theta = column_to_longitude(torch.arange(width, dtype=torch.float32) + 0.5, width)
    image, exposure = apply_camera(rgb, effects, base.phi, theta, look.exposure)
    layout = room_to_layout2d(room.polygon, room.floor_z, room.ceiling_z, T, height, width)
    planes = room_element_planes(room.polygon, room.floor_z, room.ceiling_z, T)
    out = ViewRender(
        image=image,
        semantic=semantic.numpy(),
        depth=depth.numpy().astype(np.float32),
        layout_depth=base.layout_range.numpy().astype(np.float32),
        element_index=base.element.to(torch.int16).numpy(),
        layout=layout,
        element_planes=planes,
    )
    return out, {"exposure": round(exposure, 6)}
