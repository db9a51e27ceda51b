"""View-independent light of real rooms: point lights with falloff and shadows, ambient occlusion,
baked into light maps over the floor, the ceiling and the walls.

Irradiance at a surface point (linear RGB) is

    E = ambient * AO + blur(direct) * (0.6 + 0.4 AO),
    direct = sum_l color_l max(0, n . l) lobe_l visibility_l / (d_l^2 + radius_l^2),

where ``AO`` darkens towards floor-wall and ceiling-wall edges, concave vertical corners and furniture
(contact shadows, :class:`~.fixtures.AmbientOcclusion`), ``visibility`` is a hard shadow test of the
segment to the light against the furniture, softened by blurring the light map (about 6 cm). It depends
on the point and its normal only: every view sees a surface point under the same light. The room's
walls, floor and ceiling are baked once per room (:func:`bake_light_maps`, texels of ``texel`` metres;
walls over ``(perimeter position, z)``, the renderer's wall coordinates); furniture, jambs and the tripod
are lit per pixel by :func:`direct_light` with a height term instead of the baked AO.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import cast

import numpy as np
import torch
import torch.nn.functional as F

from .fixtures import Fixtures, Light
from .rooms import Box, Cylinder, SyntheticRoom

__all__ = ["LightMap", "LightMaps", "bake_light_maps", "direct_light", "object_light"]


@dataclass
class LightMap:
    """Irradiance over a rectangle of surface coordinates.

    Attributes:
        texture: ``(1, 3, h, w)`` float32 irradiance; texel ``(i, j)`` is centred at
            ``origin + ((j + 0.5) du, (i + 0.5) dv)``.
        origin: ``(u0, v0)`` surface coordinates of the grid's corner (m).
        texel: ``(du, dv)`` metres per texel.
        wrap_u: the u axis is periodic over ``w du`` (the walls' perimeter).
    """

    texture: torch.Tensor
    origin: tuple[float, float]
    texel: tuple[float, float]
    wrap_u: bool = False

    def lookup(self, st: torch.Tensor) -> torch.Tensor:
        """Bilinear irradiance ``(M, 3)`` at surface coordinates ``st`` ``(M, 2)`` (m)."""
        h, w = self.texture.shape[-2:]
        (u0, v0), (du, dv) = self.origin, self.texel
        if self.wrap_u:  # one texel of circular padding on each side, cached
            tex = self.__dict__.get("_padded")
            if tex is None:
                tex = torch.cat([self.texture[..., -1:], self.texture, self.texture[..., :1]], -1)
                self.__dict__["_padded"] = tex
            gu = torch.remainder(st[:, 0] - u0, w * du) * (2.0 / ((w + 2) * du)) + (2.0 / (w + 2) - 1.0)
        else:
            tex = self.texture
            gu = st[:, 0] * (2.0 / (w * du)) - (2.0 * u0 / (w * du) + 1.0)
        gv = st[:, 1] * (2.0 / (h * dv)) - (2.0 * v0 / (h * dv) + 1.0)
        grid = torch.stack([gu, gv], -1).to(tex.dtype)
        out = F.grid_sample(tex, grid[None, None], mode="bilinear", padding_mode="border", align_corners=False)
        return out[0, :, 0].T


@dataclass
class LightMaps:
    """The baked light of one room: ``floor`` and ``ceiling`` over world ``(x, y)``, ``wall`` over
    ``(perimeter position, z)``."""

    floor: LightMap
    ceiling: LightMap
    wall: LightMap


def _blocked(p: torch.Tensor, light: torch.Tensor, obj: Box | Cylinder) -> torch.Tensor:
    """``(M,)`` bool: the segment from points ``p`` ``(M, 3)`` to ``light`` ``(3,)`` passes through ``obj``."""
    eps = 1e-3
    seg = light[None, :] - p  # (M, 3): the segment is p + t seg, 0 < t < 1
    tiny = 1e-9
    if isinstance(obj, Box):
        c, s = math.cos(obj.yaw), math.sin(obj.yaw)
        R = p.new_tensor([[c, -s], [s, c]])
        ol = (p[:, :2] - p.new_tensor(obj.center)) @ R
        dl = seg[:, :2] @ R
        dl = torch.where(dl.abs() < tiny, torch.full_like(dl, tiny), dl)
        half = p.new_tensor(obj.half)
        t1, t2 = (-half - ol) / dl, (half - ol) / dl
        lo = torch.minimum(t1, t2).max(1).values
        hi = torch.maximum(t1, t2).min(1).values
    else:
        w = p[:, :2] - p.new_tensor(obj.center)
        d = seg[:, :2]
        qa = (d * d).sum(1).clamp_min(tiny)
        qb = (w * d).sum(1)
        qc = (w * w).sum(1) - obj.radius**2
        disc = qb * qb - qa * qc
        sq = torch.sqrt(disc.clamp_min(0))
        lo = torch.where(disc > 0, (-qb - sq) / qa, torch.full_like(qa, math.inf))
        hi = torch.where(disc > 0, (-qb + sq) / qa, torch.full_like(qa, -math.inf))
    dz = torch.where(seg[:, 2].abs() < tiny, torch.full_like(seg[:, 2], tiny), seg[:, 2])
    z1, z2 = (obj.z0 - p[:, 2]) / dz, (obj.z1 - p[:, 2]) / dz
    lo = torch.maximum(lo, torch.minimum(z1, z2))
    hi = torch.minimum(hi, torch.maximum(z1, z2))
    return (lo < hi) & (hi > eps) & (lo < 1 - eps)


def direct_light(
    points: torch.Tensor,
    normals: torch.Tensor,
    lights: list[Light],
    casters: Sequence[Box | Cylinder] = (),
) -> torch.Tensor:
    """Direct irradiance ``(M, 3)`` at ``points`` ``(M, 3)`` with unit ``normals`` ``(M, 3)``.

    Each light contributes ``color max(0, n . l) lobe / (d^2 + radius^2)`` (``lobe`` = ``max(0, -axis . l)``
    for directional lights), zero where the segment to it crosses one of ``casters``.
    """
    out = points.new_zeros(points.shape[0], 3)
    for li in lights:
        pos = points.new_tensor(li.position)
        v = pos[None, :] - points
        d2 = (v * v).sum(1)
        inv = torch.rsqrt(d2.clamp_min(1e-12))
        g = ((v * normals).sum(1) * inv).clamp_min(0.0) / (d2 + li.radius**2)
        if li.direction is not None:
            g = g * (-(v @ points.new_tensor(li.direction)) * inv).clamp_min(0.0)
        if casters:
            lit = g > 0
            idx = torch.nonzero(lit, as_tuple=True)[0]
            if idx.numel():
                sub = points[idx]
                shadow = torch.zeros(idx.numel(), dtype=torch.bool)
                for obj in casters:
                    shadow |= _blocked(sub, pos, obj)
                g = g.index_put((idx,), torch.where(shadow, 0.0, g[idx]))
        out += g[:, None] * points.new_tensor(li.color)[None, :]
    return out


def object_light(points: torch.Tensor, normals: torch.Tensor, fixtures: Fixtures, floor_z: float) -> torch.Tensor:
    """Irradiance ``(M, 3)`` of furniture, jambs and the tripod: direct light (no shadows) plus ambient,
    darker near the floor (a height term standing in for the light maps' contact AO)."""
    ao = fixtures.ao
    near = 1.0 - ao.contact * torch.exp(-(points[:, 2] - floor_z).clamp_min(0) / max(3 * ao.contact_scale, 1e-3))
    amb = points.new_tensor(fixtures.ambient)[None, :] * near[:, None]
    return amb + direct_light(points, normals, fixtures.lights) * (0.6 + 0.4 * near[:, None])


def _object_distance(p: torch.Tensor, obj: Box | Cylinder) -> torch.Tensor:
    """``(M,)`` Euclidean distance from points ``p`` ``(M, 3)`` to the solid ``obj`` (0 inside)."""
    dz = torch.maximum(obj.z0 - p[:, 2], p[:, 2] - obj.z1).clamp_min(0)
    if isinstance(obj, Box):
        c, s = math.cos(obj.yaw), math.sin(obj.yaw)
        ol = (p[:, :2] - p.new_tensor(obj.center)) @ p.new_tensor([[c, -s], [s, c]])
        q = (ol.abs() - p.new_tensor(obj.half)).clamp_min(0)
        dxy2 = (q * q).sum(1)
    else:
        r = torch.linalg.vector_norm(p[:, :2] - p.new_tensor(obj.center), dim=1)
        dxy2 = (r - obj.radius).clamp_min(0) ** 2
    return torch.sqrt(dxy2 + dz * dz)


def _segment_distance(xy: torch.Tensor, a: np.ndarray, b: np.ndarray) -> torch.Tensor:
    """``(M,)`` distance from points ``xy`` ``(M, 2)`` to the segment ``a b``."""
    a_t, e = xy.new_tensor(a), xy.new_tensor(b - a)
    t = (((xy - a_t) @ e) / float(e @ e)).clamp(0, 1)
    q = xy - a_t - t[:, None] * e
    return cast(torch.Tensor, torch.linalg.vector_norm(q, dim=1))


def _falloff(d: torch.Tensor, strength: float, scale: float) -> torch.Tensor:
    return 1.0 - strength * torch.exp(-d / max(scale, 1e-4))


def _blur(tex: torch.Tensor, sigma: float, wrap_u: bool) -> torch.Tensor:
    """Separable Gaussian blur of ``(1, C, h, w)`` (``sigma`` in texels), circular in u when ``wrap_u``."""
    r = max(1, int(math.ceil(2.5 * sigma)))
    x = torch.arange(-r, r + 1, dtype=tex.dtype)
    k = torch.exp(-0.5 * (x / sigma) ** 2)
    k = k / k.sum()
    C = tex.shape[1]
    out = F.pad(tex, (r, r, 0, 0), mode="circular" if wrap_u else "replicate")
    out = F.conv2d(out, k.view(1, 1, 1, -1).expand(C, 1, 1, -1), groups=C)
    out = F.pad(out, (0, 0, r, r), mode="replicate")
    return F.conv2d(out, k.view(1, 1, -1, 1).expand(C, 1, -1, 1), groups=C)


def bake_light_maps(room: SyntheticRoom, fixtures: Fixtures, texel: float = 0.05) -> LightMaps:
    """Bake the floor, ceiling and wall light maps of ``room`` (texels of about ``texel`` metres).

    Shadows are cast by every object but the lamps; contact AO comes from every object but the lamps.
    """
    dt = torch.float32
    lamps = set(fixtures.lamps)
    solids = [o for k, o in enumerate(room.objects) if k not in lamps]
    ao = fixtures.ao
    poly = room.polygon
    n = len(poly)
    amb = torch.tensor(fixtures.ambient, dtype=dt)
    lo, hi = poly.min(0) - texel, poly.max(0) + texel
    nx, ny = (int(math.ceil(v)) for v in (hi - lo) / texel)
    xs = torch.tensor(lo[0] + (np.arange(nx) + 0.5) * texel, dtype=dt)
    ys = torch.tensor(lo[1] + (np.arange(ny) + 0.5) * texel, dtype=dt)
    gy, gx = torch.meshgrid(ys, xs, indexing="ij")
    xy = torch.stack([gx.reshape(-1), gy.reshape(-1)], 1)
    edge = torch.ones(xy.shape[0], dtype=dt)
    for k in range(n):
        edge = edge * _falloff(_segment_distance(xy, poly[k], poly[(k + 1) % n]), ao.edge, ao.edge_scale)

    def finish(
        points: torch.Tensor,
        normals: torch.Tensor,
        edge_ao: torch.Tensor,
        shadows: bool,
        shape: tuple[int, int],
        wrap: bool,
    ) -> torch.Tensor:
        occ = edge_ao
        for o in solids:
            dist = _object_distance(points, o)
            occ = occ * _falloff(dist, ao.contact, ao.contact_scale) * _falloff(dist, ao.broad, ao.broad_scale)
        direct = direct_light(points, normals, fixtures.lights, solids if shadows else ())
        direct = direct.T.reshape(1, 3, *shape)
        if shadows:
            direct = _blur(direct, 1.2, wrap)
        occ = occ.reshape(1, 1, *shape)
        return amb.view(1, 3, 1, 1) * occ + direct * (0.6 + 0.4 * occ)

    maps = []
    for z, nz, strength in ((room.floor_z, 1.0, 1.0), (room.ceiling_z, -1.0, 0.8)):
        pts = torch.cat([xy, torch.full_like(xy[:, :1], z)], 1)
        nrm = torch.tensor([0.0, 0.0, nz], dtype=dt).expand_as(pts)
        e = 1.0 - (1.0 - edge) * strength
        tex = finish(pts, nrm, e, shadows=nz > 0, shape=(ny, nx), wrap=False)
        maps.append(LightMap(tex, (float(lo[0]), float(lo[1])), (texel, texel)))
    # walls over (perimeter position s, z)
    lengths = np.linalg.norm(np.roll(poly, -1, 0) - poly, axis=1)
    perim = np.concatenate([[0.0], np.cumsum(lengths)])
    nu = int(math.ceil(perim[-1] / texel))
    du = perim[-1] / nu
    height = room.ceiling_z - room.floor_z
    nv = int(math.ceil(height / texel))
    dv = height / nv
    s = (np.arange(nu) + 0.5) * du
    wall = np.clip(np.searchsorted(perim, s, side="right") - 1, 0, n - 1)
    along = s - perim[wall]
    d = (np.roll(poly, -1, 0) - poly) / lengths[:, None]
    inward = np.stack([-d[:, 1], d[:, 0]], 1)
    pxy = poly[wall] + along[:, None] * d[wall]
    # concave vertical corners (interior angle < 180 deg) darken the walls that meet there
    prev = np.roll(d, 1, 0)  # wall k - 1 arrives at vertex k, wall k leaves it
    cross = prev[:, 0] * d[:, 1] - prev[:, 1] * d[:, 0]  # > 0: a left turn of the CCW outline
    concave = cross > 1e-9
    zs = room.floor_z + (np.arange(nv) + 0.5) * dv
    corner = np.ones(nu)
    for k in range(n):
        if concave[k]:  # vertex k starts wall k and ends wall k - 1
            corner *= np.where(wall == k, 1 - ao.edge * np.exp(-along / ao.edge_scale), 1.0)
        if concave[(k + 1) % n]:
            corner *= np.where(wall == k, 1 - ao.edge * np.exp(-(lengths[k] - along) / ao.edge_scale), 1.0)
    zf = torch.tensor(zs - room.floor_z, dtype=dt)[:, None]
    zc = torch.tensor(room.ceiling_z - zs, dtype=dt)[:, None]
    e = _falloff(zf, ao.edge, ao.edge_scale) * _falloff(zc, 0.8 * ao.edge, ao.edge_scale)
    e = (e * torch.tensor(corner, dtype=dt)[None, :]).reshape(-1)
    pts = torch.stack(
        [
            torch.tensor(pxy[:, 0], dtype=dt)[None, :].expand(nv, nu).reshape(-1),
            torch.tensor(pxy[:, 1], dtype=dt)[None, :].expand(nv, nu).reshape(-1),
            torch.tensor(zs, dtype=dt)[:, None].expand(nv, nu).reshape(-1),
        ],
        1,
    )
    nw = torch.tensor(np.concatenate([inward[wall], np.zeros((nu, 1))], 1), dtype=dt)
    nrm = nw[None].expand(nv, nu, 3).reshape(-1, 3)
    tex = finish(pts, nrm, e, shadows=True, shape=(nv, nu), wrap=True)
    wall_map = LightMap(tex, (0.0, float(room.floor_z)), (float(du), float(dv)), wrap_u=True)
    return LightMaps(maps[0], maps[1], wall_map)
