"""The doorway evidence of a cross-room hypothesis: what one view sees through the doorway, matched with what
the other sees in its own room, on the floor and on the walls, counted only where the texture pins a position.

A cross-room hypothesis (:mod:`~layoutmvs.pipeline.register_cross`) puts view B's room beside view A's, across
one wall. Where that wall has a doorway, A sees through it B's floor and B's walls, at places the hypothesis
fixes, and B sees them directly (and the other way round). Every length is in camera heights and a pose is
``(yaw, t)`` as in :mod:`~layoutmvs.pipeline.register_pairs` (``X_A = R(yaw) X_B + (t, 0)``).

* **Floor** (:func:`floor_evidence`): the two views' floor top views
  (:func:`~layoutmvs.pipeline.register_cross.top_views`) on the cells one sees *beyond* its walls and the
  other *inside* its room, each way.
* **Walls** (:func:`wall_evidence`): B's walls unrolled into one strip (along the floor polygon's boundary
  every ``cell``, from the floor ``z = -1`` to B's ceiling every ``cell``), sampled in B (where B's layout does
  not hide them) and in A (where they lie beyond A's layout: only a doorway shows them), each way.
* **Line of sight**: a cell counts only when the looking camera sees it along a ray inside the two rooms and
  the band between their facing walls (:func:`free_space`; through that wall, not another).
* **Texture that pins a position** (:func:`isotropy`): a cell counts only where the *structure tensor* of both
  views' values over the ``window`` has ``lambda_min / lambda_max >= iso`` in both (the texture varies both
  ways). A ramp (a lighting gradient, a texture coarser than the window), an edge or stripes match at any
  shift along themselves (the aperture problem): two rooms that share no door but whose walls or floors are
  alike (stripes, a smooth paint) would match over large areas at a wrong pose.

Each part's evidence is the area (camera heights squared) of the largest 8-connected blob of the counted
cells where the local ``window`` x ``window`` NCC of the two views' values is at least ``level`` (the view
cone through the doorway is one piece; a wrong pose matches in scattered cells). The hypothesis's score is the
sum of the four (floor and walls, each way).
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from typing import Any

import numpy as np
import shapely
from scipy import ndimage

from .register_pairs import RegView, local_ncc_map, masked_box_means, project_pixels, rot2, sample_image

__all__ = [
    "isotropy", "textured_blob_area", "free_space", "perimeter", "wall_evidence", "floor_evidence", "overlap_windows",
    "sees",
]  # fmt: skip


def window_of(a: np.ndarray, r0: int, r1: int, c0: int, c1: int) -> np.ndarray:
    """``a[r0:r1, c0:c1]``, zero where the window leaves ``a``."""
    out = np.zeros((r1 - r0, c1 - c0), dtype=a.dtype)
    n0, n1 = a.shape
    i0, i1, j0, j1 = max(r0, 0), min(r1, n0), max(c0, 0), min(c1, n1)
    if i0 < i1 and j0 < j1:
        out[i0 - r0 : i1 - r0, j0 - c0 : j1 - c0] = a[i0:i1, j0:j1]
    return out


def bbox(m: np.ndarray, pad: int) -> tuple[int, int, int, int] | None:
    """``(r0, r1, c0, c1)`` of the cells of ``m`` (``(h, w)`` bool), grown by ``pad``; ``None`` when none."""
    rows, cols = np.flatnonzero(m.any(1)), np.flatnonzero(m.any(0))
    if not len(rows):
        return None
    return rows[0] - pad, rows[-1] + 1 + pad, cols[0] - pad, cols[-1] + 1 + pad


def blob(ncc: np.ndarray, level: float) -> np.ndarray:
    """``(rows, cols)`` of the cells of the largest 8-connected blob where ``ncc >= level`` (``(2, 0)``: none)."""
    lab, count = ndimage.label(ncc >= level, structure=np.ones((3, 3)))
    if not count:
        return np.zeros((2, 0), dtype=np.int64)
    big = 1 + int(np.bincount(lab.ravel())[1:].argmax())
    return np.stack(np.nonzero(lab == big))


def free_space(a: Any, moved: Any, dist: float) -> Any:
    """The two rooms (shapely polygons in one frame) and the band between their facing walls (where a doorway
    can be), ``dist`` apart, slightly grown."""
    band = a.buffer(dist + 0.03, join_style="mitre").intersection(moved.buffer(dist + 0.03, join_style="mitre"))
    return shapely.union_all([a, moved, band]).buffer(0.02)


def isotropy(values: np.ndarray, mask: np.ndarray, window: int) -> np.ndarray:
    """``lambda_min / lambda_max`` ``(h, w)`` of the structure tensor of ``values`` ``(h, w)`` (Sobel gradients)
    over each ``window`` x ``window`` box of the cells in ``mask``: 1 for a texture that varies alike both
    ways, 0 for a ramp, an edge or stripes (and where flat)."""
    gr = ndimage.sobel(values, 0, mode="nearest")
    gc = ndimage.sobel(values, 1, mode="nearest")
    _, (jrr, jcc, jrc) = masked_box_means(mask, window, gr * gr, gc * gc, gr * gc)
    half = 0.5 * (jrr + jcc)
    disc = np.sqrt(np.maximum(half * half - (jrr * jcc - jrc * jrc), 0.0))
    big = half + disc
    return np.where(big > 1e-9, (half - disc) / np.maximum(big, 1e-12), 0.0)


def textured_blob_area(
    va: np.ndarray, vb: np.ndarray, mask: np.ndarray, window: int, level: float, iso: float, cell: float
) -> float:
    """The area of the largest blob where the local NCC of ``va`` and ``vb`` ``(h, w)`` over the cells of
    ``mask`` is at least ``level`` and both textures' :func:`isotropy` at least ``iso`` (cells of ``cell``)."""
    if not mask.any():
        return 0.0
    ncc = local_ncc_map(va, vb, mask, window)[0]
    if iso > 0:
        ok = (isotropy(va, mask, window) >= iso) & (isotropy(vb, mask, window) >= iso)
        ncc = np.where(ok, ncc, 0.0)
    return float(blob(ncc, level).shape[1]) * cell * cell


def sees(eye: np.ndarray, x: np.ndarray, free: Any) -> np.ndarray:
    """Whether each segment ``eye`` -> ``x`` ``(m, 2)`` lies in ``free`` (``(m,)`` bool)."""
    if not len(x):
        return np.zeros(0, dtype=bool)
    lines = shapely.linestrings(np.stack([np.broadcast_to(eye, x.shape), x], axis=1))
    return np.asarray(shapely.covered_by(lines, free), dtype=bool)


def perimeter(polygon: np.ndarray, cell: float, inset: float = 0.01) -> np.ndarray:
    """``(m, 2)`` points along the boundary of ``polygon`` ``(N, 2)``, one per ``cell`` (each edge's length
    split evenly), moved ``inset`` inward (onto the room's side of its walls)."""
    ccw = (
        1.0
        if float(np.sum(polygon[:, 0] * np.roll(polygon[:, 1], -1) - np.roll(polygon[:, 0], -1) * polygon[:, 1])) > 0
        else -1.0
    )
    pts = []
    for e in range(len(polygon)):
        p0, p1 = polygon[e], polygon[(e + 1) % len(polygon)]
        length = float(np.hypot(*(p1 - p0)))
        if length < 1e-6:
            continue
        u = (p1 - p0) / length
        m = max(1, int(round(length / cell)))
        s = (np.arange(m) + 0.5) * (length / m)
        pts.append(p0 + s[:, None] * u + inset * ccw * np.array([-u[1], u[0]]))
    return np.concatenate(pts) if pts else np.zeros((0, 2))


def _smooth(v: np.ndarray, sigma: float = 0.7) -> np.ndarray:
    out: np.ndarray = ndimage.gaussian_filter1d(ndimage.gaussian_filter1d(v, sigma, 0), sigma, 1, mode="wrap")
    return out


def wall_evidence(look: RegView, far: RegView, yaw: float, t: np.ndarray, free: Any, cfg: Any) -> float:
    """``look`` seeing ``far``'s walls through the doorway (``far`` at ``(yaw, t)`` in ``look``'s frame; ``free``
    in ``look``'s frame, :func:`free_space`); ``cfg`` a :class:`~layoutmvs.pipeline.register_cross.CrossConfig`
    (``cell``, ``window``, ``level``, ``iso``). The strip is ``(nz, m)``: heights by points along the walls."""
    cell = cfg.cell
    xy_far = perimeter(far.polygon, cell)
    nz = int(math.floor((far.ceiling + 1.0) / cell))
    if not len(xy_far) or nz < 1:
        return 0.0
    xy_look = xy_far @ rot2(yaw).T + t
    z = np.broadcast_to((-1.0 + (np.arange(nz) + 0.5) * cell)[:, None, None], (nz, len(xy_far), 1))
    ok = np.broadcast_to(sees(np.zeros(2), xy_look, free)[None, :], z.shape[:2]).copy()
    vals = []
    for view, xy, through in ((look, xy_look, True), (far, xy_far, False)):
        pts = np.concatenate([np.broadcast_to(xy, (nz,) + xy.shape), z], axis=-1)
        rows, cols, r = project_pixels(pts, *view.gray.shape)
        hide = sample_image(view.range_map, rows, cols, order=0)
        ok &= ((hide > 0) & (r > 1.02 * hide + 0.02)) if through else (r <= 1.03 * hide + 0.02)
        fine = view.gray if view.fine is None else view.fine
        if fine.shape != view.gray.shape:
            rows, cols, _ = project_pixels(pts, *fine.shape)
        vals.append(_smooth(sample_image(fine, rows, cols)))
    return textured_blob_area(vals[0], vals[1], ok, cfg.window + 2, cfg.level, cfg.iso, cell)


def overlap_windows(
    ta: Any, tb: Any, k: int, di: int, dj: int, pad: int
) -> Iterator[tuple[str, Any, Any, Any, tuple[int, int]]]:
    """The two ways of matching top views ``ta`` (A, quarter turn 0) and ``tb`` (B, quarter turn ``k``) at A's
    cell shift ``(di, dj)`` (A's cell ``q + (di, dj)`` on B's cell ``q``): per way ``(room, mask, a_values,
    b_values, (r0, c0))``, ``room`` ``"b"`` (A beyond its walls on B's room) then ``"a"`` (A's room on B beyond
    its walls); ``mask`` the cells both cover (bool, a new array), the values A's and B's over the same window,
    ``(r0, c0)`` the window's first cell in B's grid (A's is ``(r0 + di, c0 + dj)``). The window is the room's
    seen cells grown by ``pad``; a room that sees no cell gives ``mask`` ``None``."""
    for a_mask, b_mask, room in ((ta.past[0], tb.seen[k], "b"), (ta.seen[0], tb.past[k], "a")):
        box = bbox(tb.seen[k] if room == "b" else ta.seen[0], pad)
        if box is None:
            yield room, None, None, None, (0, 0)
            continue
        r0, r1, c0, c1 = box
        if room == "a":  # A's room in B's cells
            r0, r1, c0, c1 = r0 - di, r1 - di, c0 - dj, c1 - dj
        mask = window_of(a_mask, r0 + di, r1 + di, c0 + dj, c1 + dj) & window_of(b_mask, r0, r1, c0, c1)
        av = window_of(ta.values[0], r0 + di, r1 + di, c0 + dj, c1 + dj)
        yield room, mask, av, window_of(tb.values[k], r0, r1, c0, c1), (r0, c0)


def floor_evidence(
    ta: Any, tb: Any, k: int, di: int, dj: int, cfg: Any, free: Any, alpha_a: float, t: np.ndarray
) -> tuple[float, float]:
    """The floor one view sees beyond its walls matched with the floor the other sees in its room, each way
    (``(A into B's room, B into A's)``, camera heights squared): B's top views ``tb`` at quarter turn ``k``, A's
    cell ``q + (di, dj)`` on B's cell ``q``; ``free`` in A's camera frame, A's Manhattan direction ``alpha_a``,
    B's camera at ``t`` in A's frame."""
    out = []
    for room, mask, av, bv, (r0, c0) in overlap_windows(ta, tb, k, di, dj, cfg.window):
        if mask is None:
            out.append(0.0)
            continue
        ii, jj = np.nonzero(mask)
        u = -cfg.extent + (np.stack([jj, ii], axis=1) + [c0 + dj, r0 + di] + 0.5) * cfg.cell  # A's Manhattan frame
        eye = np.zeros(2) if room == "b" else np.asarray(t, dtype=np.float64)
        mask[ii, jj] = sees(eye, u @ rot2(alpha_a).T, free)
        out.append(textured_blob_area(av, bv, mask, cfg.window + 2, cfg.level, cfg.iso, cfg.cell))
    return out[0], out[1]
