"""Cross-room hypotheses: two panoramas of neighbouring rooms registered through the doorway between them.

Two views of neighbouring rooms share little layout: what they share is the wall between the rooms (its two
faces, a wall's thickness apart, facing opposite ways) and what each sees of the other room through the
doorway. Every length is in camera heights and a pose is ``(yaw, t)`` as in
:mod:`~layoutmvs.pipeline.register_pairs` (``X_A = R(yaw) X_B + (t, 0)``).

**Top views** (:func:`top_views`). Each view's floor (``z = -1``) is resampled onto a square grid of
``cell`` camera heights, ``extent`` around the camera, in the view's *Manhattan frame* (turned by its
Manhattan direction ``alpha``, so that its walls run along the grid), once per quarter turn ``k``:

* *inside*: the grid cells in the view's own floor polygon that it sees (the layout does not hide them);
* *beyond*: the cells its layout says lie behind a wall. The pixel there shows the wall, except where there
  is a doorway: there it shows the floor of the next room, at that very place.

Each is standardised by its local (``window`` cells) mean and deviation
(:func:`~layoutmvs.pipeline.register_pairs.standardise`), so that a product summed over cells
approximates a local NCC summed over the area (untextured or barely seen cells count 0).

**Hypotheses** (:func:`cross_pair`). Under the relative yaw ``alpha_A - alpha_B + k pi/2`` the translation
``tau`` (Manhattan frame of A) is searched over the whole grid at once, by FFT correlation of the normalised
top views: ``S(tau)``, the sum of (A beyond) x (B inside) + (A inside) x (B beyond) times the cell area,
approximates the local NCC summed over the floor that one view sees through a doorway and the other sees in
its room. A translation is *admissible* only when the two floor polygons do not overlap and come within a
wall's thickness (``gap``) of each other along one wall: the two faces of one wall, facing opposite ways.
The ``candidates`` best admissible local maxima of ``S`` per yaw are refined to a sub-cell peak (a parabola
per axis) and checked exactly on the polygons (overlap at most ``max_overlap``, distance in ``gap``).

**Ranking** (:func:`evidence`). At each candidate the local NCC (``window + 2`` cells) of the two floors is
computed each way on the cells where it is defined; the area (camera heights squared) of the largest connected
blob where it is at least ``level``, the cells the looking camera sees counted (a subsample's line of sight),
summed both ways, ranks the candidates.

**Verification** (:func:`_verify`, :mod:`~layoutmvs.pipeline.register_doorway`). The ``peaks`` best distinct
candidates (``distinct`` camera heights or 3 degrees apart) get the *doorway evidence*: the floor and the walls
each view sees through the doorway matched with what the other sees in its room, each way, counted only where
the texture of both pins a position (structure-tensor isotropy at least ``iso``); the score is the sum of the
four areas. The pair keeps the best when its score is at least ``min_area`` and
``best / max(second, 0.05) >= ratio`` (the ratio test against its rivals, of all four yaws); the margin
``best - second`` is recorded.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import shapely
from scipy import ndimage
from scipy.fft import irfft2, next_fast_len, rfft2
from shapely import contains_xy
from shapely.geometry import Polygon

from .register_doorway import blob as _blob
from .register_doorway import floor_evidence, free_space, overlap_windows, sees, wall_evidence
from .register_pairs import (
    Hypothesis,
    PairResult,
    RegView,
    inverse_pose,
    local_ncc_map,
    project_pixels,
    rot2,
    same_pose,
    sample_image,
    standardise,
    wrap_angle,
)

__all__ = ["CrossConfig", "TopViews", "top_views", "cross_pair"]


#: The cross-room ratio test's default: the best hypothesis's doorway evidence over its best rival's.
RATIO = 1.6


@dataclass(frozen=True)
class CrossConfig:
    """Settings of the cross-room step (lengths in camera heights, areas in camera heights squared).

    ``cell``, ``extent``, ``window``: the top views' grid (the walls' strip shares ``cell``); ``gap``: the wall
    thicknesses admitted; ``candidates`` per yaw ranked by the floor, ``peaks`` of them verified; ``level``: the
    local NCC a matching cell needs; ``iso``: the structure-tensor isotropy both views' texture needs there
    (:func:`~layoutmvs.pipeline.register_doorway.isotropy`); ``min_area``, ``ratio``: the pair's ratio test;
    ``alone_area``, ``alone_ratio``, ``link_area``, ``room_overlap``, ``shrink``: the storey check's
    (:mod:`~layoutmvs.pipeline.register_storey`).
    """

    cell: float = 0.05
    extent: float = 5.0
    window: int = 5
    gap: tuple[float, float] = (0.03, 0.45)
    max_overlap: float = 0.05
    distinct: float = 0.3
    peaks: int = 6
    candidates: int = 40
    level: float = 0.75
    iso: float = 0.2
    min_area: float = 0.1
    ratio: float = RATIO
    alone_area: float = 0.6
    alone_ratio: float = 2.5
    link_area: float = 0.6
    room_overlap: float = 0.1
    shrink: float = 0.05


@dataclass
class TopViews:
    """One view's normalised floor top views per quarter turn ``k``: ``inside[k]``, ``beyond[k]`` and the
    floor polygon's mask ``mask[k]``, each ``(n, n)`` on the grid of :class:`CrossConfig`."""

    alpha: float
    inside: list[np.ndarray]
    beyond: list[np.ndarray]
    mask: list[np.ndarray]
    values: list[np.ndarray]
    seen: list[np.ndarray]
    past: list[np.ndarray]


def _grid(cfg: CrossConfig) -> np.ndarray:
    n = int(round(2 * cfg.extent / cfg.cell))
    c = -cfg.extent + (np.arange(n) + 0.5) * cfg.cell
    return np.stack(np.meshgrid(c, c), axis=-1)  # (n, n, 2): [row, col] = (x = col, y = row)


def top_views(view: RegView, cfg: CrossConfig | None = None) -> TopViews:
    """The top views of ``view`` (module docstring)."""
    cfg = cfg or CrossConfig()
    g = _grid(cfg)
    h, w = view.gray.shape
    inside, beyond, mask, values, seens, pasts = [], [], [], [], [], []
    for k in range(4):
        p = g @ rot2(view.alpha - k * math.pi / 2).T  # camera frame: X = R(alpha - k pi/2) u'
        pts = np.concatenate([p, -np.ones(p.shape[:-1] + (1,))], axis=-1)
        rows, cols, r = project_pixels(pts, h, w)
        hide = sample_image(view.range_map, rows, cols, order=0)
        fine = view.gray if view.fine is None else view.fine
        if fine.shape != view.gray.shape:
            rows, cols, _ = project_pixels(pts, *fine.shape)
        vals = ndimage.gaussian_filter(sample_image(fine, rows, cols), 0.7)
        poly = contains_xy(view.shape, p[..., 0], p[..., 1])
        seen = poly & (r <= 1.03 * hide + 0.02)
        past = ~poly & (hide > 0) & (r > 1.02 * hide + 0.02)
        inside.append(standardise(vals, seen, cfg.window)[0])
        beyond.append(standardise(vals, past, cfg.window)[0])
        mask.append(poly.astype(np.float64))
        values.append(vals)
        seens.append(seen)
        pasts.append(past)
    return TopViews(view.alpha, inside, beyond, mask, values, seens, pasts)


def evidence(
    ta: TopViews, tb: TopViews, k: int, di: int, dj: int, cfg: CrossConfig, sight: Any = None
) -> tuple[float, float]:
    """The doorway evidence of B (quarter turn ``k``) at A's cell shift ``(di, dj)`` (A's cell ``q + (di, dj)``
    on B's cell ``q``): the area of the largest blob of floor that one view sees through a doorway and the
    other in its room, alike (local NCC at least ``level``), each way (camera heights squared).

    ``sight``: ``(free, alpha_a, t)``, the free space of the two rooms and the wall between them (shapely, A's
    camera frame), A's Manhattan direction and B's camera in A's frame: then a blob cell counts only when
    the looking camera sees it along a ray inside ``free`` (through the wall between the rooms, not another).
    """
    out = []
    for room, mask, av, bv, (r0, c0) in overlap_windows(ta, tb, k, di, dj, cfg.window):
        if mask is None:
            out.append(0.0)
            continue
        ncc = local_ncc_map(av, bv, mask, cfg.window + 2)[0]
        cells = _blob(ncc, cfg.level)
        count = float(cells.shape[1])
        if sight is not None and count:
            free, alpha_a, t = sight
            keep = cells[:, :: max(1, cells.shape[1] // 48)]
            u = -cfg.extent + (keep[::-1].T + [c0 + dj, r0 + di] + 0.5) * cfg.cell  # A's Manhattan frame (x, y)
            x = u @ rot2(alpha_a).T  # A's camera frame
            eye = np.zeros(2) if room == "b" else np.asarray(t)
            count *= float(np.mean(sees(eye, x, free)))
        out.append(count * cfg.cell**2)
    return out[0], out[1]


def _correlate(fa: np.ndarray, b: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """``out[s] = sum_q a[q + s - (n - 1)] b[q]`` for every shift (``fa``: rfft2 of ``a`` padded to ``shape``)."""
    fb = rfft2(b[::-1, ::-1], shape)
    return fa * fb  # type: ignore[no-any-return]


def _peaks(score: np.ndarray, ok: np.ndarray, cells: int, count: int) -> list[tuple[int, int]]:
    s = np.where(ok, score, -np.inf)
    top = ndimage.maximum_filter(s, size=2 * cells + 1, mode="constant", cval=-np.inf)
    idx = np.argwhere((s == top) & np.isfinite(s) & (s > 0))
    order = np.argsort(-s[idx[:, 0], idx[:, 1]], kind="stable")
    return [(int(i), int(j)) for i, j in idx[order[:count]]]


def _subcell(score: np.ndarray, i: int, j: int) -> tuple[float, float]:
    def para(m: float, c: float, p: float) -> float:
        den = m - 2 * c + p
        return float(np.clip(0.5 * (m - p) / den, -0.5, 0.5)) if den < 0 else 0.0

    n0, n1 = score.shape
    di = para(score[i - 1, j], score[i, j], score[i + 1, j]) if 0 < i < n0 - 1 else 0.0
    dj = para(score[i, j - 1], score[i, j], score[i, j + 1]) if 0 < j < n1 - 1 else 0.0
    return i + di, j + dj


def _verify(
    a: RegView,
    b: RegView,
    ta: TopViews,
    tb: TopViews,
    h: Hypothesis,
    k: int,
    di: int,
    dj: int,
    free: Any,
    cfg: CrossConfig,
) -> Hypothesis:
    """Fill ``h``'s doorway evidence (:mod:`~layoutmvs.pipeline.register_doorway`): the floor and the walls each
    view sees through the doorway, each way; its score their sum."""
    h.doorway = floor_evidence(ta, tb, k, di, dj, cfg, free, a.alpha, h.t)  # A into B's room, B into A's
    inv_yaw, inv_t = inverse_pose(h.yaw, h.t)
    free_b = shapely.transform(free, lambda xy: (xy - h.t) @ rot2(h.yaw))  # B's frame: R^T (x - t)
    h.walls = (wall_evidence(a, b, h.yaw, h.t, free, cfg), wall_evidence(b, a, inv_yaw, inv_t, free_b, cfg))
    h.score = float(sum(h.doorway) + sum(h.walls))
    return h


def cross_pair(
    a: RegView, b: RegView, ta: TopViews, tb: TopViews, ia: int, ib: int, cfg: CrossConfig | None = None
) -> PairResult:
    """Cross-room hypotheses of B in A's frame, their evidence and the ratio test (module docstring)."""
    cfg = cfg or CrossConfig()
    n = ta.inside[0].shape[0]
    shape = (next_fast_len(2 * n - 1, real=True), next_fast_len(2 * n - 1, real=True))
    dil = ndimage.binary_dilation(ta.mask[0] > 0, structure=np.ones((3, 3)), iterations=int(cfg.gap[1] / cfg.cell))
    fa_in, fa_out = rfft2(ta.inside[0], shape), rfft2(ta.beyond[0], shape)
    fa_m, fa_d = rfft2(ta.mask[0], shape), rfft2(dil.astype(np.float64), shape)
    area = cfg.cell**2
    radius = max(1, int(round(cfg.distinct / cfg.cell)))
    cands: list[tuple[Hypothesis, int, int, int, Any]] = []
    for k in range(4):
        s = irfft2(_correlate(fa_out, tb.inside[k], shape) + _correlate(fa_in, tb.beyond[k], shape), shape)
        over = irfft2(_correlate(fa_m, tb.mask[k], shape), shape)
        near = irfft2(_correlate(fa_d, tb.mask[k], shape), shape)
        s, over, near = (x[: 2 * n - 1, : 2 * n - 1] * area for x in (s, over, near))
        ok = (over <= cfg.max_overlap + 4 * cfg.cell) & (near - over > 2 * area)
        yaw = float(wrap_angle(a.alpha - b.alpha + k * math.pi / 2))
        poly_b = b.polygon @ rot2(yaw).T
        for i, j in _peaks(s, ok, max(1, radius // 3), cfg.candidates):
            fi, fj = _subcell(s, i, j)
            tau = np.array([(fj - (n - 1)) * cfg.cell, (fi - (n - 1)) * cfg.cell])  # (x: columns, y: rows)
            t = rot2(a.alpha) @ tau
            moved = Polygon(poly_b + t).buffer(0)
            inter = float(a.shape.intersection(moved).area)
            dist = float(a.shape.distance(moved))
            if inter > cfg.max_overlap or not (cfg.gap[0] <= dist <= cfg.gap[1]):
                continue
            h = Hypothesis(yaw, t, f"cross k={k}", 0, inter / max(min(a.shape.area, moved.area), 1e-9))
            free = free_space(a.shape, moved, dist)
            e1, e2 = evidence(ta, tb, k, i - (n - 1), j - (n - 1), cfg, (free, a.alpha, t))
            h.score = e1 + e2  # the search's floor evidence: ranks the candidates
            h.kind = "cross-room"
            h.gap = dist
            cands.append((h, k, i - (n - 1), j - (n - 1), free))
    cands.sort(key=lambda c: -c[0].score)
    distinct: list[tuple[Hypothesis, int, int, int, Any]] = []
    for c in cands:
        if not any(same_pose(c[0], g, cfg.distinct, math.radians(3)) for g, *_ in distinct):
            distinct.append(c)
    hyps = [_verify(a, b, ta, tb, *c, cfg) for c in distinct[: cfg.peaks]]
    hyps.sort(key=lambda h: -h.score)
    if not hyps:
        return PairResult(ia, ib, [], None, 0.0, 0.0, "no cross-room hypothesis: the rooms never meet across a wall")
    best = hyps[0].score
    second = hyps[1].score if len(hyps) > 1 else 0.0
    ratio = best / max(second, 0.05)
    margin = best - second
    if best < cfg.min_area:
        return PairResult(ia, ib, hyps, None, margin, ratio, f"cross-room: evidence {best:.3f} < {cfg.min_area}")
    if ratio < cfg.ratio:
        why = f"cross-room: ratio {ratio:.3f} < {cfg.ratio}: a rival is as good"
        return PairResult(ia, ib, hyps, None, margin, ratio, why)
    return PairResult(ia, ib, hyps, hyps[0], margin, ratio, "accepted (cross-room)", "cross-room")
