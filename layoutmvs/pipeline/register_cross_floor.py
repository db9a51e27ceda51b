"""Cross-room hypotheses for *predicted* layouts: two neighbouring rooms through their doorway, from the floor
alone, without trusting the predicted walls.

:mod:`~layoutmvs.pipeline.register_cross` registers two rooms across the wall between them: its hypotheses put
the two floor polygons a wall's thickness apart, and its Manhattan directions are the layouts'. A predicted
layout's walls are often 0.2 to 1 camera height off and its Manhattan direction 1 to 4 degrees, so with
predicted layouts the right pose is rarely among those hypotheses at all (docs/benchmarks.md). This step keeps
what does not depend on the walls: the floor plane ``z = -1``, on which what one view sees *through* the
doorway lies exactly where the other view sees it in its own room. Lengths in camera heights and a pose
``(yaw, t)`` as in :mod:`~layoutmvs.pipeline.register_pairs` (``X_A = R(yaw) X_B + (t, 0)``).

**Top views** (:func:`cross_floor_views`). As :func:`~layoutmvs.pipeline.register_cross.top_views`, on a grid of
``cell`` out to ``radius``, in the view's Manhattan frame from its own lines (the floor search's
:attr:`~layoutmvs.pipeline.register_floor.FloorViews.alpha`, not the layout's), once per quarter turn, with the
predicted room's uncertainty kept out: *inside* is the floor the view sees in its predicted polygon shrunk by
``margin``; *beyond* what it sees past its predicted walls outside the polygon grown by ``margin`` (the floor of a
room seen through a doorway; elsewhere the view's own walls smeared over the plane, which the texture gate
below refuses: a wall projected onto the floor is stretched along the rays, a 1D texture).

**Hypotheses** (:func:`cross_floor_pair`). Under each relative yaw ``alpha_A - alpha_B + k pi / 2`` every
translation is scored at once by FFT correlation: the products of (A beyond) x (B inside) and (A inside) x
(B beyond), standardised values, over the square root of the cells both count (a z-score, as the floor search
scores). A translation is *admissible* when the two shrunk rooms overlap by at most ``max_overlap`` of the smaller
(two rooms of one storey do not share floor; the predicted ones overlap a little), the cells matched cover at
least ``min_count`` camera heights squared, and neither camera lies in the other's shrunk room. The
``candidates`` best admissible local maxima per yaw are refined to a sub-cell peak, the ``peaks`` best distinct
ones (``distinct`` camera heights or 3 degrees apart) get the *floor evidence* of
:func:`~layoutmvs.pipeline.register_doorway.textured_blob_area`: the area of the largest blob where the two
views' local NCC is at least ``level`` and both textures pin a position (structure-tensor isotropy at least
``iso``), each way, summed. The pair keeps the best when its evidence is at least ``min_area`` and ``ratio``
times its best rival's; then the storey check (:func:`~layoutmvs.pipeline.register_storey.storey_check`, with
this config's ``link_area``, ``alone_area``, ``alone_ratio``, ``room_overlap`` and ``shrink``) keeps only links
of rooms that agree with each other and with the storey.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.fft import irfft2, next_fast_len, rfft2
from shapely import contains_xy
from shapely.geometry import Point

from .register_cross import floor_samples, grid_peaks, ratio_test, subcell
from .register_doorway import overlap_windows, textured_blob_area
from .register_pairs import (
    Hypothesis,
    PairResult,
    RegView,
    inverse_pose,
    rot2,
    same_pose,
    standardise,
    wrap_angle,
)

__all__ = ["CrossFloorConfig", "CrossFloorViews", "cross_floor_views", "cross_floor_pair"]


@dataclass(frozen=True)
class CrossFloorConfig:
    """Settings of the cross-room step for predicted layouts (lengths in camera heights, areas in camera heights
    squared); the module docstring says what each does. ``alone_area``, ``alone_ratio``, ``link_area``,
    ``room_overlap``, ``shrink`` and ``ratio`` are also the storey check's
    (:func:`~layoutmvs.pipeline.register_storey.storey_check`): ``shrink`` at ``margin``, the predicted rooms'
    uncertainty, so that two rooms a predicted wall too far apart do not count as overlapping."""

    cell: float = 0.05
    extent: float = 5.0
    radius: float = 4.5
    window: int = 5
    margin: float = 0.3
    max_overlap: float = 0.3
    min_count: float = 0.3
    candidates: int = 20
    peaks: int = 6
    distinct: float = 0.3
    level: float = 0.75
    iso: float = 0.2
    min_area: float = 0.1
    ratio: float = 1.5
    alone_area: float = 0.5
    alone_ratio: float = 2.5
    link_area: float = 0.2
    room_overlap: float = 0.25
    shrink: float = 0.3


@dataclass
class CrossFloorViews:
    """One view's top views per quarter turn ``k`` (each ``(n, n)``): the standardised ``inside`` / ``beyond``
    values and where they are defined (``inside_ok`` / ``beyond_ok``, float), the shrunk room ``mask``, the
    smoothed grey ``values``, and the cells ``seen`` inside and ``past`` beyond (bool; as
    :func:`~layoutmvs.pipeline.register_doorway.overlap_windows` reads them)."""

    alpha: float
    inside: list[np.ndarray]
    beyond: list[np.ndarray]
    inside_ok: list[np.ndarray]
    beyond_ok: list[np.ndarray]
    mask: list[np.ndarray]
    values: list[np.ndarray]
    seen: list[np.ndarray]
    past: list[np.ndarray]


def cross_floor_views(view: RegView, alpha: float, cfg: CrossFloorConfig | None = None) -> CrossFloorViews:
    """The top views of ``view`` in the Manhattan frame ``alpha`` (rad; its own lines') (module docstring)."""
    cfg = cfg or CrossFloorConfig()
    n = int(round(2 * cfg.extent / cfg.cell))
    c = -cfg.extent + (np.arange(n) + 0.5) * cfg.cell
    g = np.stack(np.meshgrid(c, c), axis=-1)  # (n, n, 2): [row, col] = (x = col, y = row)
    near = np.hypot(g[..., 0], g[..., 1]) < cfg.radius
    inner, outer = view.shape.buffer(-cfg.margin), view.shape.buffer(cfg.margin)
    out = CrossFloorViews(float(alpha), [], [], [], [], [], [], [], [])
    for k in range(4):
        p = g @ rot2(alpha - k * math.pi / 2).T  # camera frame: X = R(alpha - k pi/2) u
        r, hide, vals = floor_samples(view, p)
        room = contains_xy(inner, p[..., 0], p[..., 1]) if not inner.is_empty else np.zeros(near.shape, dtype=bool)
        seen = room & near & (r <= 1.03 * hide + 0.02)
        past = ~contains_xy(outer, p[..., 0], p[..., 1]) & near & (hide > 0) & (r > 1.02 * hide + 0.02)
        zi, oki = standardise(vals, seen, cfg.window)
        zb, okb = standardise(vals, past, cfg.window)
        out.inside.append(zi)
        out.beyond.append(zb)
        out.inside_ok.append(oki.astype(np.float64))
        out.beyond_ok.append(okb.astype(np.float64))
        out.mask.append(room.astype(np.float64))
        out.values.append(vals)
        out.seen.append(seen)
        out.past.append(past)
    return out


def _correlate(fa: np.ndarray, b: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    out: np.ndarray = fa * rfft2(b[::-1, ::-1], shape)
    return out


def cross_floor_pair(
    a: RegView,
    b: RegView,
    ta: CrossFloorViews,
    tb: CrossFloorViews,
    ia: int,
    ib: int,
    cfg: CrossFloorConfig | None = None,
) -> PairResult:
    """Cross-room hypotheses of B in A's frame from the floor seen through the doorway, their floor evidence and
    the ratio test (module docstring). The hypotheses have ``kind`` ``cross-room``, ``source`` ``cross-floor
    k=..``, ``score`` the evidence, ``doorway`` its two ways and ``floor`` the search's z-score."""
    cfg = cfg or CrossFloorConfig()
    n = ta.inside[0].shape[0]
    shape = (next_fast_len(2 * n - 1, real=True),) * 2
    f_in, f_out, f_iok, f_bok, f_m = (
        rfft2(x[0], shape) for x in (ta.inside, ta.beyond, ta.inside_ok, ta.beyond_ok, ta.mask)
    )  # fmt: skip
    area = cfg.cell**2
    cands: list[tuple[float, Hypothesis, int, int, int]] = []
    for k in range(4):
        s = irfft2(_correlate(f_out, tb.inside[k], shape) + _correlate(f_in, tb.beyond[k], shape), shape)
        count = irfft2(_correlate(f_bok, tb.inside_ok[k], shape) + _correlate(f_iok, tb.beyond_ok[k], shape), shape)
        over = irfft2(_correlate(f_m, tb.mask[k], shape), shape)
        s, count, over = (x[: 2 * n - 1, : 2 * n - 1] for x in (s, count, over))
        z = s / np.sqrt(np.maximum(count, 1.0))
        small = min(float(ta.mask[0].sum()), float(tb.mask[k].sum()))
        ok = (over <= cfg.max_overlap * small) & (count * area >= cfg.min_count)
        yaw = float(wrap_angle(ta.alpha - tb.alpha + k * math.pi / 2))
        for i, j in grid_peaks(z, ok, 2, cfg.candidates):
            fi, fj = subcell(z, i, j)
            t = rot2(ta.alpha) @ np.array([(fj - (n - 1)) * cfg.cell, (fi - (n - 1)) * cfg.cell])
            if a.shape.buffer(-cfg.margin).contains(Point(*t)):
                continue  # B's camera in A's room
            if b.shape.buffer(-cfg.margin).contains(Point(*inverse_pose(yaw, t)[1])):
                continue
            h = Hypothesis(yaw, t, f"cross-floor k={k}", kind="cross-room")
            h.floor = float(z[i, j])
            cands.append((h.floor, h, k, i - (n - 1), j - (n - 1)))
    cands.sort(key=lambda c: -c[0])
    distinct: list[tuple[float, Hypothesis, int, int, int]] = []
    for c in cands:
        if not any(same_pose(c[1], d[1], cfg.distinct, math.radians(3.0)) for d in distinct):
            distinct.append(c)
        if len(distinct) == cfg.peaks:
            break
    hyps = []
    for _, h, k, di, dj in distinct:
        ways = [
            0.0 if mask is None else textured_blob_area(av, bv, mask, cfg.window + 2, cfg.level, cfg.iso, cfg.cell)
            for _room, mask, av, bv, _at in overlap_windows(ta, tb, k, di, dj, cfg.window)
        ]
        h.doorway = (ways[0], ways[1])
        h.score = float(sum(ways))
        hyps.append(h)
    why = "accepted (cross-room, the floor through a doorway)"
    return ratio_test(ia, ib, hyps, cfg.min_area, cfg.ratio, "cross-room (floor)", why)
