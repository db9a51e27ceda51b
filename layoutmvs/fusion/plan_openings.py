"""Openings seen through a wall: the photometric evidence of the storey plan (:mod:`layoutmvs.fusion.plan`,
stage 7; docs/design.md "Storey plan").

A view ``v`` of room I that sees a shared wall between rooms I and J looks, at each stretch of the wall, either
at the wall (*closed*) or through it into J (*open*). Both hypotheses put the pixels of ``v``'s ray somewhere
known: on I's face of the wall (``X_closed``), or on J's far surfaces, its walls, floor or ceiling as the plan has
them (``X_open``: the ray continued through the wall's thickness until it leaves J's polygon or meets J's floor or
ceiling). Each hypothesis is scored by how well the other views agree with ``v`` there:

* *closed*: the other views of room I that see ``X_closed`` (the 2D sight line inside I's polygon);
* *open*: the views of room J that see ``X_open`` (inside J's polygon).

Per wall and side: the wall is sampled every :data:`STEP` along its extent (columns) and at :data:`ROWS` heights
on the near face from :data:`BAND_LOW` above the floor up to the door band's top (``door_top`` above the floor,
given by the plan: below any lintel). Each column's patch is the :data:`HALF_WINDOW` columns either side and all
rows; a source's score is the zero-normalised cross-correlation (NCC) of the grey levels of ``v`` and of the
source over the patch's valid samples (the variances regularised by :data:`EPS`; images blurred by
:data:`BLUR` pixels so that the samples match the pixels' footprint), a hypothesis's score the best source's.
A view votes *open* at a column when ``open >= MIN_NCC`` and ``open - closed >= MARGIN`` (or, with no source for
*closed*, ``open >= MIN_NCC_ALONE``), *closed* when ``closed - open >= MARGIN``. Rays that meet the wall at a
grazing angle (``|cos| <`` :data:`MIN_COS`) or leave the view's room before the wall do not vote. A column is open
where it has more open votes than closed ones; consecutive open columns (gaps of at most :data:`FILL` closed
over) form an interval, which reaches as far as its end columns' windows (the evidence their scores rest on).
:func:`photometric_openings` returns the intervals per wall, the views that show them (the views that voted open
and the sources that agreed with them) and each interval's score (the mean margin of its open votes).

Everything is numpy plus the package's equirectangular camera and blur (:mod:`layoutmvs.geometry`,
:mod:`layoutmvs.models.ncc`); a pure function of the plan's geometry and the images.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = [
    "ViewImage",
    "ViewsEvidence",
    "PhotoInterval",
    "WallPhoto",
    "photometric_walls",
    "photometric_openings",
    "door_band_top",
]

STEP = 0.05  #: column spacing along the wall (scene units)
ROWS = 16  #: heights sampled on the near face
BAND_LOW = 0.1  #: the lowest height above the floor (below it the floor's threshold)
HALF_WINDOW = 2  #: the NCC patch: this many columns either side of a column, all rows
EPS = 1e-3  #: NCC variance regulariser (grey levels in [0, 1]); damps textureless patches towards 0
BLUR = 1.0  #: Gaussian blur of the grey images (pixels) before sampling
MIN_COS = 0.2  #: smallest |cos| between a ray and the wall's normal
MIN_NCC = 0.3
MIN_NCC_ALONE = 0.5
MARGIN = 0.2
MIN_VALID = 0.5  #: a source scores a patch only where this share of its samples is valid
FILL = 0.1  #: closed gaps up to this long inside an open interval are closed over
DOOR_TOP_M = 1.9  #: the door band's top in metres (doors are about 2 m high)


@dataclass(frozen=True)
class ViewImage:
    """One panorama for the evidence: ``grey`` ``(H, W)`` float32 in [0, 1] (``W = 2H``), its ``T_world_cam``."""

    grey: np.ndarray
    T_world_cam: np.ndarray

    def __post_init__(self) -> None:
        g = np.asarray(self.grey)
        if g.ndim != 2 or g.shape[1] != 2 * g.shape[0] or g.shape[0] < 8:
            raise ValueError(f"view image: expected a (H, 2H) grey panorama, H >= 8, got shape {g.shape}")
        if np.asarray(self.T_world_cam).shape != (4, 4):
            raise ValueError("view image: T_world_cam must be (4, 4)")


@dataclass(frozen=True)
class ViewsEvidence:
    """The images the plan may look at: panorama id -> :class:`ViewImage`; ``source`` says where they came from."""

    images: Mapping[str, ViewImage]
    source: str = ""


@dataclass(frozen=True)
class PhotoInterval:
    """An open stretch ``[s0, s1]`` of a wall (along its direction), the views that show it, its mean margin."""

    s0: float
    s1: float
    views: frozenset[str]
    score: float


@dataclass(frozen=True)
class WallPhoto:
    """What the images say of one wall: its open ``intervals`` and its ``closed`` stretches ``(s0, s1)`` (runs of
    columns with more closed votes than open ones, each column ``STEP`` wide)."""

    intervals: list[PhotoInterval]
    closed: list[tuple[float, float]]


def door_band_top(floor_z: float, ceiling_z: float, metres: bool) -> float:
    """Height above the floor of the band's top: 0.7 of the room's height, and at most 1.9 m in metres."""
    h = 0.7 * max(ceiling_z - floor_z, 0.0)
    return min(h, DOOR_TOP_M) if metres else h


# ------------------------------------------------------------------------------------------------ 2D rays


def _edges(poly: Any) -> tuple[np.ndarray, np.ndarray]:
    rings = [poly.exterior, *poly.interiors]
    a = np.concatenate([np.asarray(r.coords)[:-1] for r in rings])
    b = np.concatenate([np.asarray(r.coords)[1:] for r in rings])
    return a, b - a


def _exit(edges: tuple[np.ndarray, np.ndarray], o: np.ndarray, d: np.ndarray, t_min: float = 1e-6) -> np.ndarray:
    """Distance ``(N,)`` along rays ``o + t d`` (``d`` unit, ``(N, 2)``) to the first edge beyond ``t_min``."""
    a, e = edges
    w = a[None] - o[:, None]  # (N, E, 2)
    den = d[:, None, 0] * e[None, :, 1] - d[:, None, 1] * e[None, :, 0]
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (w[..., 0] * e[None, :, 1] - w[..., 1] * e[None, :, 0]) / den
        u = (w[..., 0] * d[:, None, 1] - w[..., 1] * d[:, None, 0]) / den
    ok = (np.abs(den) > 1e-12) & (u >= -1e-9) & (u <= 1 + 1e-9) & (t > t_min)
    return np.where(ok, t, np.inf).min(axis=1) if e.shape[0] else np.full(o.shape[0], np.inf)


def _sees(edges: tuple[np.ndarray, np.ndarray], c: np.ndarray, pts: np.ndarray, slack: float) -> np.ndarray:
    """Whether camera ``c`` (2,) sees each point of ``pts`` (N, 2) inside its room (no edge before it)."""
    v = pts - c[None]
    dist = np.linalg.norm(v, axis=1)
    d = v / np.maximum(dist, 1e-12)[:, None]
    return np.asarray(_exit(edges, np.broadcast_to(c, pts.shape).copy(), d) >= dist - slack)


# --------------------------------------------------------------------------------------------------- images


class _Sampler:
    """Grey panoramas blurred once, sampled at world points (bilinear, across the seam)."""

    def __init__(self, images: Mapping[str, ViewImage]) -> None:
        self.images = images
        self.cache: dict[str, Any] = {}  # view id -> padded blurred grey (1, 1, H, W + 2)

    def sample(self, pid: str, X: np.ndarray) -> np.ndarray:
        """Grey levels ``(N,)`` of world points ``X`` ``(N, 3)`` in view ``pid``, by
        :func:`~layoutmvs.geometry.sampling.sample_padded_equirect` (bilinear, across the seam, rows clamped
        at the poles) from the blurred panorama padded once per view."""
        # lazy: torch is only needed when the plan has images to look at
        import torch

        from layoutmvs.geometry.camera import bearing_to_pixel
        from layoutmvs.geometry.sampling import pad_equirect, sample_padded_equirect
        from layoutmvs.models.ncc import gaussian_blur

        img = self.images[pid]
        if pid not in self.cache:
            g = torch.as_tensor(np.asarray(img.grey, dtype=np.float32))[None, None]
            self.cache[pid] = pad_equirect(gaussian_blur(g, BLUR).to(torch.float64))
        padded = self.cache[pid]
        H, W = padded.shape[-2], padded.shape[-1] - 2
        T = np.asarray(img.T_world_cam, dtype=np.float64)
        local = (X - T[:3, 3]) @ T[:3, :3]  # world -> camera frame
        uv = bearing_to_pixel(torch.as_tensor(local, dtype=torch.float64), H, W)
        grid = torch.stack([uv[:, 0] * (2.0 / W) - 1.0, uv[:, 1] * (2.0 / H) - 1.0], dim=-1)
        return sample_padded_equirect(padded, grid[None, None])[0, 0, 0].numpy()


def _patch_ncc(ref: np.ndarray, src: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """NCC ``(S,)`` of ``(S, R)`` samples over each column's window (:data:`HALF_WINDOW`), valid ones only;
    NaN where too few are valid."""
    k = 2 * HALF_WINDOW + 1
    m = valid.astype(np.float64)
    sums = [(m * x).sum(axis=1) for x in (np.ones_like(ref), ref, src, ref * ref, src * src, ref * src)]
    pad = [np.concatenate([np.zeros(HALF_WINDOW), x, np.zeros(HALF_WINDOW)]) for x in sums]
    win = [np.convolve(x, np.ones(k), mode="valid") for x in pad]
    n, sr, ss, srr, sss, srs = win
    full = np.convolve(np.concatenate([np.zeros(HALF_WINDOW), np.full(ref.shape[0], ref.shape[1]),
                                       np.zeros(HALF_WINDOW)]), np.ones(k), mode="valid")  # fmt: skip
    with np.errstate(divide="ignore", invalid="ignore"):
        mr, ms = sr / n, ss / n
        vr, vs = srr / n - mr * mr, sss / n - ms * ms
        cov = srs / n - mr * ms
        ncc = cov / np.sqrt((np.maximum(vr, 0) + EPS) * (np.maximum(vs, 0) + EPS))
    return np.where(n >= MIN_VALID * full, np.clip(ncc, -1.0, 1.0), np.nan)


# ----------------------------------------------------------------------------------------------- the test


def _votes(
    sh: Any,
    side: int,
    rooms: Sequence[Any],
    cams: Mapping[str, np.ndarray],
    sampler: _Sampler,
    band: tuple[float, float],
    s_cols: np.ndarray,
) -> list[tuple[str, np.ndarray, np.ndarray, list[set[str]]]]:
    """Per view of the near room: ``(view, vote (S,) in {-1, 0, 1}, margin (S,), agreeing sources per column)``."""
    i, j = sh.rooms[side], sh.rooms[1 - side]
    sign = 1.0 if side == 0 else -1.0
    n_out = sign * np.asarray(sh.n, dtype=np.float64)
    d = np.asarray(sh.d, dtype=np.float64)
    ref_face = sign * (sh.mid - sign * sh.thickness / 2)  # offset along n_out
    far_face = sign * (sh.mid + sign * sh.thickness / 2)
    ri, rj = rooms[i], rooms[j]
    ei, ej = _edges(ri.poly), _edges(rj.poly)
    lo_z = ri.floor_z + BAND_LOW
    zs = np.linspace(lo_z, ri.floor_z + band[side], ROWS)
    P = n_out[None] * ref_face + d[None] * s_cols[:, None]  # (S, 2) on the near face
    S, R = len(s_cols), ROWS
    X_closed = np.concatenate([np.repeat(P, R, axis=0), np.tile(zs, S)[:, None]], axis=1)  # (S*R, 3)
    views_i = [v for v in ri.views if v in cams]
    views_j = [v for v in rj.views if v in cams]
    out = []
    for v in views_i:
        c = cams[v]
        if float(c[:2] @ n_out) > ref_face - 0.05:
            continue
        ray = P - c[None, :2]
        r_near = np.linalg.norm(ray, axis=1)
        u = ray / np.maximum(r_near, 1e-12)[:, None]
        cos = np.abs(u @ n_out)
        col_ok = (cos >= MIN_COS) & _sees(ei, c[:2], P, 0.05)
        if not col_ok.any():
            continue
        r_ff = r_near + (far_face - ref_face) / np.maximum(cos, 1e-6)
        q = c[None, :2] + u * (r_ff + 0.02)[:, None]
        inside = _inside(rj.poly, q)
        col_ok &= inside
        r_far = r_ff + 0.02 + np.where(inside, _exit(ej, q, u), np.inf)
        col_ok &= np.isfinite(r_far)
        slope = (zs[None, :] - c[2]) / np.maximum(r_near, 1e-9)[:, None]  # (S, R)
        z_far = c[2] + slope * r_far[:, None]
        with np.errstate(divide="ignore", invalid="ignore"):
            r_hit = np.where(
                z_far < rj.floor_z, (rj.floor_z - c[2]) / slope,
                np.where(z_far > rj.ceiling_z, (rj.ceiling_z - c[2]) / slope, r_far[:, None]),
            )  # fmt: skip
        hyp_ok = col_ok[:, None] & np.isfinite(r_hit) & (r_hit >= r_ff[:, None] + 0.02)
        r_hit = np.where(hyp_ok, r_hit, r_far[:, None])
        xy = c[None, None, :2] + u[:, None, :] * np.where(np.isfinite(r_hit), r_hit, 0.0)[..., None]
        zo = np.clip(c[2] + slope * np.where(np.isfinite(r_hit), r_hit, 0.0), rj.floor_z, rj.ceiling_z)
        X_open = np.concatenate([xy.reshape(-1, 2), zo.reshape(-1, 1)], axis=1)
        ref = sampler.sample(v, X_closed).reshape(S, R)
        best = {}
        agree: dict[str, list[tuple[str, np.ndarray]]] = {"closed": [], "open": []}
        for name, X, srcs, edges, slack in (
            ("closed", X_closed, [w for w in views_i if w != v], ei, 0.05),
            ("open", X_open, views_j, ej, 0.05),
        ):
            scores = np.full((len(srcs), S), np.nan)
            for k, w in enumerate(srcs):
                cw = cams[w]
                seen = _sees(edges, cw[:2], X[:, :2], slack).reshape(S, R)
                ok = seen & hyp_ok
                if not ok.any():
                    continue
                val = sampler.sample(w, X).reshape(S, R)
                scores[k] = _patch_ncc(ref, val, ok)
                agree[name].append((w, scores[k]))
            top = np.where(np.isnan(scores), -np.inf, scores).max(axis=0) if len(srcs) else np.full(S, -np.inf)
            best[name] = np.where(np.isfinite(top), top, np.nan)
        o, cl = best["open"], best["closed"]
        margin = np.where(np.isnan(cl), o - MIN_NCC_ALONE + MARGIN, o - cl)
        vote = np.zeros(S, dtype=np.int64)
        has_o = ~np.isnan(o)
        opened = has_o & np.where(np.isnan(cl), o >= MIN_NCC_ALONE, (o >= MIN_NCC) & (o - cl >= MARGIN))
        closed = has_o & ~np.isnan(cl) & (cl - o >= MARGIN)
        vote[opened], vote[closed] = 1, -1
        vote[~col_ok] = 0
        who = [
            {w for w, sc in agree["open"] if np.nan_to_num(sc[k], nan=-1.0) >= MIN_NCC} | {v} if vote[k] > 0 else set()
            for k in range(S)
        ]
        out.append((v, vote, np.nan_to_num(margin, nan=0.0), who))
    return out


def _inside(poly: Any, pts: np.ndarray) -> np.ndarray:
    # lazy: shapely is imported by whoever built the polygons
    import shapely

    return np.asarray(shapely.contains_xy(poly, pts[:, 0], pts[:, 1]))


def photometric_openings(
    walls: Sequence[Any],
    rooms: Sequence[Any],
    evidence: ViewsEvidence,
    band_tops: Sequence[tuple[float, float]],
) -> list[list[PhotoInterval]]:
    """Per shared wall the open intervals the images show (:func:`photometric_walls`' ``intervals``)."""
    return [w.intervals for w in photometric_walls(walls, rooms, evidence, band_tops)]


def photometric_walls(
    walls: Sequence[Any],
    rooms: Sequence[Any],
    evidence: ViewsEvidence,
    band_tops: Sequence[tuple[float, float]],
) -> list[WallPhoto]:
    """Per shared wall (``plan_partition.SharedWall``) what the images show of it (module docstring).

    Args:
        walls: the shared walls (``rooms``, ``n``, ``d``, ``mid``, ``lo``, ``hi``, ``thickness``).
        rooms: the plan's rooms (``poly``, ``views``, ``floor_z``, ``ceiling_z``), the walls' faces fitted.
        evidence: the images and poses.
        band_tops: per wall, the door band's top above each side's floor (:func:`door_band_top`).
    """
    images = evidence.images
    cams = {pid: np.asarray(im.T_world_cam, dtype=np.float64)[:3, 3] for pid, im in images.items()}
    sampler = _Sampler(images)
    out: list[WallPhoto] = []
    for sh, band in zip(walls, band_tops, strict=True):
        n_cols = max(int(math.floor((sh.hi - sh.lo) / STEP)), 0)
        if n_cols < 2 * HALF_WINDOW + 1:
            out.append(WallPhoto([], []))
            continue
        s_cols = sh.lo + STEP * (np.arange(n_cols) + 0.5) + 0.5 * ((sh.hi - sh.lo) - STEP * n_cols)
        tally = np.zeros(n_cols, dtype=np.int64)
        opens = np.zeros(n_cols, dtype=np.int64)
        margin_sum = np.zeros(n_cols)
        who: list[set[str]] = [set() for _ in range(n_cols)]
        for side in (0, 1):
            for _, vote, margin, agree in _votes(sh, side, rooms, cams, sampler, band, s_cols):
                tally += vote
                opens += vote > 0
                margin_sum += np.where(vote > 0, margin, 0.0)
                for k in np.nonzero(vote > 0)[0]:
                    who[k] |= agree[k]
        is_open = (tally > 0) & (opens > 0)
        runs = _runs(tally < 0, 0.0)
        closed = [(float(s_cols[a] - STEP / 2), float(s_cols[b] + STEP / 2)) for a, b in runs]
        out.append(WallPhoto(_intervals(s_cols, is_open, opens, margin_sum, who, float(sh.lo), float(sh.hi)), closed))
    return out


def _runs(mask: np.ndarray, fill: float) -> list[list[int]]:
    """``[first, last]`` column of each run of ``mask``, gaps up to ``fill`` long bridged."""
    runs: list[list[int]] = []
    for k in np.nonzero(mask)[0]:
        if runs and (k - runs[-1][1] - 1) * STEP <= fill + 1e-9:
            runs[-1][1] = int(k)
        else:
            runs.append([int(k), int(k)])
    return runs


def _intervals(
    s_cols: np.ndarray,
    is_open: np.ndarray,
    opens: np.ndarray,
    margin_sum: np.ndarray,
    who: list[set[str]],
    lo: float,
    hi: float,
) -> list[PhotoInterval]:
    """Runs of open columns (closed gaps up to :data:`FILL` closed over), each reaching as far as the windows
    of its end columns (the evidence a column's score rests on), within the wall's extent ``[lo, hi]``."""
    out = []
    for a, b in _runs(is_open, FILL):
        sl = slice(a, b + 1)
        n = max(int(opens[sl].sum()), 1)
        views = frozenset().union(*who[sl])
        reach = (HALF_WINDOW + 0.5) * STEP  # the open columns' windows
        out.append(
            PhotoInterval(float(max(s_cols[a] - reach, lo)), float(min(s_cols[b] + reach, hi)), views,
                          float(margin_sum[sl].sum() / n))
        )  # fmt: skip
    return out
