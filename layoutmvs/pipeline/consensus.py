"""One floor (and ceiling) per room across views: the world heights estimated jointly from every view's evidence.

Panoramas of one room stand on one floor plane and the poses give every camera's height, so a floor
at world height ``z`` puts view ``v``'s floor at distance ``z_cam,v - z``. Instead of trusting each
view's own scale (a view with one "measured" wall can put its camera half a metre too low), the floor
is estimated once per group of views:

1. **Groups.** The scene's rooms (``Panorama.room``) when they are given; otherwise storeys: views
   whose camera heights lie within :data:`STOREY_GAP` of a neighbour's (a split level keeps apart).
   The world frame's z origin carries no information and is never assumed to be the floor.
2. **Evidence.** A method with cost curves (``ViewEstimate.evidence["curves"]``, e.g. ``photometric``)
   contributes its whole floor curve, resampled on a common grid of world heights; the curves are
   normalised per view (0 at the view's best, 1 at its median) and summed with the view's support
   weight, so flat (textureless, occluded) curves carry little. A method without curves contributes
   its floor height if it measured it, with its confidence.
3. **Robustness.** Every view's own estimate (its floor, measured or inferred from its other
   elements) and every view's curve minimum is a candidate; the one the most views agree with (within
   ``tol`` of their camera height) wins, ties going to the candidate backed by more measured evidence
   (a periodic floor texture can put every view's floor curve at the same wrong height, while the
   walls and the ceiling put the views right). A curve candidate is refined on the agreeing views'
   summed curves near it; an estimate candidate becomes the confidence-weighted median of the views'
   estimates. Views that agree are "used", the others "outliers".
4. **Apply.** Each view's floor distance becomes ``z_cam - z_floor``; its scale is that camera
   height. Elements the method measured that agree with the new scale (within ``tol``, 5 % by
   default) keep their own distances; the others, and the inferred ones, take the 2D
   layout's shape at the new scale. The ceiling gets the same treatment when enough views support it.

The estimate per group (views used, outliers, spread, floor / ceiling z) is reported in
``summary.json`` (``"floor_consensus"``).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, cast

import numpy as np

__all__ = [
    "STOREY_GAP",
    "ConsensusView",
    "group_views",
    "floor_consensus",
    "apply_consensus",
    "consensus_for_estimates",
]

#: Cameras whose heights differ by more than this (in the poses' units) are on different storeys.
STOREY_GAP = 1.0
_GRID = 512


@dataclass
class ConsensusView:
    """What the consensus needs of one view."""

    id: str
    room: str | None
    cam_z: float
    planes: np.ndarray  # (E, 4) camera frame
    measured: np.ndarray  # (E,)
    confidence: np.ndarray  # (E,)
    unit: np.ndarray  # (E,) element distances at camera height 1 (the 2D layout's shape)
    curves: dict[int, tuple[np.ndarray, np.ndarray]]
    weight: np.ndarray | None  # (2,) support of the ceiling / floor curves


def group_views(views: Sequence[Any]) -> list[list[int]]:
    """Indices of the views of each group: by room when every view has one, else by storey.

    ``views``: anything with ``room`` and ``cam_z`` (:class:`ConsensusView`, the room solve's
    :class:`~layoutmvs.pipeline.room_solve.SolveView`), so that both stages group alike (``reconstruct`` hands
    the consensus's groups to the room solve; this is the room solve's default for other callers)."""
    if views and all(v.room is not None for v in views):
        rooms: dict[str, list[int]] = {}
        for i, v in enumerate(views):
            rooms.setdefault(str(v.room), []).append(i)
        return list(rooms.values())
    order = sorted(range(len(views)), key=lambda i: views[i].cam_z)
    groups: list[list[int]] = []
    for i in order:
        if groups and views[i].cam_z - views[groups[-1][-1]].cam_z <= STOREY_GAP:
            groups[-1].append(i)
        else:
            groups.append([i])
    return [sorted(g) for g in groups]


def _normalised(cost: np.ndarray) -> np.ndarray:
    lo, med = float(np.min(cost)), float(np.median(cost))
    return cast(np.ndarray, (cost - lo) / max(med - lo, 1e-9))


def _element_z(view: ConsensusView, k: int, d: float | np.ndarray) -> float | np.ndarray:
    """World height of element ``k`` (0 ceiling, 1 floor) at camera-frame distance ``d``."""
    return view.cam_z + d if k == 0 else view.cam_z - d


def _final_z(view: ConsensusView, k: int) -> float:
    """The height of element ``k`` in the view's own estimate (measured, or inferred from its other elements)."""
    return float(_element_z(view, k, float(view.planes[k, 3])))


def _curve_z(view: ConsensusView, k: int) -> float | None:
    """The minimum of the view's cost curve of element ``k`` (``None`` without a curve)."""
    if k not in view.curves or not np.isfinite(view.curves[k][1]).all():
        return None
    d, cost = view.curves[k]
    return float(_element_z(view, k, float(d[int(np.argmin(cost))])))


def _support(view: ConsensusView) -> float:
    """How much the view's own scale is worth: the summed confidence of the elements it measured."""
    return float(np.sum(np.where(view.measured, view.confidence, 0.0)))


def _agree(view: ConsensusView, z: float | None, c: float, tol: float) -> bool:
    return z is not None and abs(z - c) <= tol * max(abs(view.cam_z - c), 1e-6)


def _curve_sum(views: Sequence[ConsensusView], members: Sequence[int], k: int, lo: float, hi: float) -> float | None:
    """The minimum in ``[lo, hi]`` of the members' normalised, support-weighted cost curves of element ``k``."""
    grid = np.linspace(lo, hi, _GRID)
    total = np.zeros_like(grid)
    wsum = 0.0
    for i in members:
        if k not in views[i].curves:
            continue
        d, cost = views[i].curves[k]
        z = np.asarray(_element_z(views[i], k, d))
        order = np.argsort(z)
        weight = views[i].weight
        w = float(weight[k]) if weight is not None else 1.0
        if not np.isfinite(w) or w <= 0:
            continue
        w = np.sqrt(w)  # support counts, but a large view must not drown the others
        total += w * np.interp(grid, z[order], _normalised(cost)[order], left=1.0, right=1.0)
        wsum += w
    if wsum <= 0:
        return None
    j = int(np.argmin(total))
    if 0 < j < len(grid) - 1:
        a, b, c = total[j - 1], total[j], total[j + 1]
        den = a - 2 * b + c
        off = 0.5 * (a - c) / den if den > 1e-12 else 0.0
        return float(grid[j] + np.clip(off, -0.5, 0.5) * (grid[1] - grid[0]))
    return float(grid[j])


def _weighted_median(values: Sequence[float], weights: Sequence[float]) -> float:
    order = np.argsort(values)
    w = np.asarray(weights, dtype=np.float64)[order]
    if w.sum() <= 0:
        w = np.ones_like(w)
    cum = np.cumsum(w)
    return float(np.asarray(values)[order][int(np.searchsorted(cum, 0.5 * cum[-1]))])


def _evidence(view: ConsensusView, k: int) -> list[tuple[str, float, float]]:
    """The view's evidence of element ``k``'s height: ``(kind, z, support)`` items.

    Its own estimate (``final``, support the confidence of what it measured), its curve of ``k``
    (``curve``) and its curve of the other flat element (``other``) carried over by the 2D layout, which
    fixes the ratio of the ceiling's distance to the floor's in each view.
    """
    items = [("final", _final_z(view, k), _support(view))]
    c = _curve_z(view, k)
    if c is not None:
        items.append(("curve", c, float(view.confidence[k]) if view.measured[k] else 0.0))
    o = 1 - k
    co = _curve_z(view, o)
    if co is not None and view.unit[o] > 0 and view.unit[k] > 0:
        d_other = abs(co - view.cam_z)
        items.append(
            (
                "other",
                float(_element_z(view, k, d_other * view.unit[k] / view.unit[o])),
                float(view.confidence[o]) if view.measured[o] else 0.0,
            )
        )
    return items


#: Bins of camera heights in :func:`_best_candidate` (at most; each holds about as many items).
_CAM_BINS = 32
#: Two candidates whose agreeing weights are this close (relative) tie, and the first one wins.
_WEIGHT_TIE = 1e-9
#: How many tied candidates :func:`_best_candidate` sums exactly (in the old order) to break the tie.
_EXACT_TIES = 64


def _best_candidate(z: np.ndarray, w: np.ndarray, cam: np.ndarray, tol: float) -> int:
    """Index of the evidence item whose height the most items agree with (:func:`_agree`), ties going to the
    larger summed support of the agreeing items, then to the first: the winner of comparing every item
    with every other, without doing so.

    Items ``(z, w, cam)``: height, support and the camera height of the item's view. Item ``j`` agrees with
    a candidate height ``c`` when ``|z_j - c| <= tol * max(|cam_j - c|, 1e-6)``, a window that depends on
    the item's camera. The items are binned by camera height (:data:`_CAM_BINS` bins of about equal
    count) and sorted by height within a bin; in a bin whose cameras lie in ``[a, b]`` every item within
    ``tol`` times ``c``'s smallest distance to ``[a, b]`` agrees (counted, and its weights summed, by
    ``searchsorted`` on the sorted heights and their cumulative weights), none beyond ``tol`` times the
    largest distance does, and only the items in between (a thin ring when the bin's cameras are close)
    are tested one by one with :func:`_agree`'s own expression. Both windows carry a margin of ``1e-9``
    (relative) so that rounding never moves an item from one side to the other: the counts are exact.
    The summed weights are exact up to rounding (a cumulative sum's differences); candidates within
    :data:`_WEIGHT_TIE` of the best are compared by their agreeing weights summed in the items' order,
    as the old loop did, when there are at most :data:`_EXACT_TIES` of them, else the first wins (two
    candidates agreed with by the same items always have equal sums, so only different sets of items
    whose weights sum to within ``1e-9`` of each other could be ordered differently). Cost: about
    ``n log n`` per bin plus the rings, against ``n^2`` for the pairwise loop.
    """
    n = len(z)
    counts = np.zeros(n, dtype=np.int64)
    wsum = np.zeros(n, dtype=np.float64)
    c = z  # every item's height is a candidate
    by_cam = np.argsort(cam, kind="stable")
    for part in np.array_split(by_cam, min(_CAM_BINS, n)):
        if part.size == 0:
            continue
        a, b = float(cam[part].min()), float(cam[part].max())
        order = part[np.argsort(z[part], kind="stable")]
        zb, wb, camb = z[order], w[order], cam[order]
        cs = np.concatenate([[0.0], np.cumsum(wb)])
        near = np.where(c < a, a - c, np.where(c > b, c - b, 0.0))
        far = np.maximum(np.abs(a - c), np.abs(b - c))
        inner = tol * np.maximum(near, 1e-6)
        outer = tol * np.maximum(far, 1e-6)
        margin = 1e-9 * (np.abs(c) + outer) + 1e-300
        lo_in = np.searchsorted(zb, c - inner + margin, side="left")
        hi_in = np.maximum(np.searchsorted(zb, c + inner - margin, side="right"), lo_in)
        lo_out = np.minimum(np.searchsorted(zb, c - outer - margin, side="left"), lo_in)
        hi_out = np.maximum(np.searchsorted(zb, c + outer + margin, side="right"), hi_in)
        counts += hi_in - lo_in
        wsum += cs[hi_in] - cs[lo_in]
        for lo, hi in ((lo_out, lo_in), (hi_in, hi_out)):  # the rings: tested one by one
            length = hi - lo
            total = int(length.sum())
            if total == 0:
                continue
            cand = np.repeat(np.arange(n), length)
            start = np.repeat(lo - np.concatenate([[0], np.cumsum(length)[:-1]]), length)
            idx = start + np.arange(total)
            ok = np.abs(zb[idx] - c[cand]) <= tol * np.maximum(np.abs(camb[idx] - c[cand]), 1e-6)
            counts += np.bincount(cand[ok], minlength=n)
            wsum += np.bincount(cand[ok], weights=wb[idx][ok], minlength=n)
    best = np.flatnonzero(counts == counts.max())
    top = float(wsum[best].max())
    tied = best[wsum[best] >= top - _WEIGHT_TIE * max(1.0, abs(top))]
    if len(tied) == 1 or len(tied) > _EXACT_TIES:
        return int(tied[0])
    exact = []
    for i in tied:  # the old order of the sum: the agreeing items in the items' order, from 0
        ok = np.abs(z - c[i]) <= tol * np.maximum(np.abs(cam - c[i]), 1e-6)
        exact.append(float(np.cumsum(w[ok])[-1]) if ok.any() else 0.0)
    return int(tied[int(np.argmax(exact))])  # argmax: the first of equal sums


def _element_consensus(
    views: Sequence[ConsensusView], members: Sequence[int], k: int, tol: float
) -> tuple[float | None, list[int], str]:
    """``(height, views that agree with it, source)`` of element ``k`` over ``members``.

    Every item of every view's evidence (:func:`_evidence`) is a candidate; the candidate that the most
    items agree with (within ``tol`` of the camera height) wins, ties going to the larger summed support.
    So a floor curve that a periodic floor texture puts at the same wrong height in every view loses to
    the same views' ceiling curves and estimates, and estimates that scatter lose to curves that agree.
    The height is then the support-weighted median of the agreeing views' own estimates (their fine pass
    over every element is more precise than a coarse curve); when no estimate agrees, the agreeing
    curves of ``k`` summed near the winner; else the median of the agreeing items.
    """
    ev = {i: _evidence(views[i], k) for i in members}
    items = [(j, kind, z, w) for j in members for kind, z, w in ev[j]]
    if not items:
        return None, [], "none"
    cams = np.array([views[j].cam_z for j, *_ in items], dtype=np.float64)
    c = items[_best_candidate(np.array([z for _, _, z, _ in items]), np.array([w for *_, w in items]), cams, tol)][2]
    agree = [(j, kind, z, w) for j, kind, z, w in items if _agree(views[j], z, c, tol)]
    if not any(w > 0 for *_, w in agree) and not any(kind != "final" for _, kind, _, _ in agree):
        return None, [], "none"  # nothing measured, no curve: the views' heights are guesses, leave them
    used = sorted({j for j, *_ in agree})
    finals = [(z, w) for _, kind, z, w in agree if kind == "final"]
    if finals:  # the views' own estimates (fine pass, every element) are more precise than the coarse curves
        return _weighted_median([z for z, _ in finals], [max(w, 1e-3) for _, w in finals]), used, "estimates"
    curve_views = [j for j, kind, _, _ in agree if kind == "curve"]
    if curve_views:
        h = max(abs(np.mean([views[j].cam_z for j in curve_views]) - c), 1e-6)
        z = _curve_sum(views, curve_views, k, c - tol * h, c + tol * h)
        if z is not None:
            return z, used, "curves"
    zs = [z for _, _, z, _ in agree]
    ws = [max(w, 1e-3) for *_, w in agree]
    return _weighted_median(zs, ws), used, "estimates"


def floor_consensus(views: Sequence[ConsensusView], tol: float = 0.05) -> list[dict[str, Any]]:
    """Per group: ``{"views", "used", "outliers", "floor_z", "ceiling_z", "spread", "source"}``.

    ``used`` are the views that agree with the floor, ``outliers`` the others; ``spread`` is the median
    absolute deviation (pose units) of the used views' own floor heights from the consensus;
    ``floor_z`` / ``ceiling_z`` are ``None`` when the group gives no evidence.
    """
    out = []
    for members in group_views(views):
        entry: dict[str, Any] = {"views": [views[i].id for i in members]}
        for k, name in ((1, "floor_z"), (0, "ceiling_z")):
            z, used, source = _element_consensus(views, members, k, tol)
            entry[name] = z
            if k == 1:
                entry["used"] = [views[i].id for i in used]
                used_set = set(used)
                entry["outliers"] = [views[i].id for i in members if i not in used_set] if z is not None else []
                own = [_final_z(views[i], k) for i in used]
                entry["spread"] = float(np.median(np.abs(np.asarray(own) - z))) if own and z is not None else None
                entry["source"] = source
        out.append(entry)
    return out


def apply_consensus(
    view: ConsensusView, floor_z: float | None, ceiling_z: float | None, tol: float = 0.05
) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict[str, Any]] | None:
    """The view's planes, measured flags and confidences at the consensus scale (``None``: no change).

    Returns ``(planes, measured, confidence, info)``; ``info`` says what changed.
    """
    if floor_z is None:
        return None
    h = view.cam_z - floor_z
    if not h > 0:
        return None
    planes = view.planes.copy()
    measured = view.measured.copy()
    conf = view.confidence.copy()
    old_h = float(view.planes[1, 3])
    scale = h / max(float(view.unit[1]), 1e-9)
    planes[1, 3] = h
    measured[1] = True
    if ceiling_z is not None and ceiling_z - view.cam_z > 0:
        planes[0, 3] = ceiling_z - view.cam_z
        measured[0] = True
    kept, rescaled = [], []
    for e in range(len(planes)):
        if e == 1 or (e == 0 and ceiling_z is not None):
            continue
        own = float(view.planes[e, 3]) / max(float(view.unit[e]), 1e-9)
        if view.measured[e] and abs(own - scale) <= tol * scale:
            kept.append(e)
            continue
        planes[e, 3] = float(view.unit[e]) * scale
        measured[e] = False
        conf[e] = 0.0
        rescaled.append(e)
    info = {"camera_height_before": old_h, "kept_elements": kept, "rescaled_elements": rescaled}
    return planes, measured, conf, info


def consensus_for_estimates(
    meta: dict[int, tuple[str, str | None, np.ndarray, Any]], estimates: dict[int, Any], tol: float = 0.05
) -> list[dict[str, Any]]:
    """Run the consensus over methods' estimates and apply it to them in place; returns the groups.

    The floor consensus's one entry on ``reconstruct``'s path; the groups' ``views`` are the room solve's groups
    (:func:`~layoutmvs.pipeline.room_solve.room_solve_for_estimates`).

    Args:
        meta: per view index ``(id, room, T_world_cam (4, 4), 2D layout)``.
        estimates: per view index its :class:`~layoutmvs.methods.base.ViewEstimate` (replaced by the
            consensus-scaled one, ``info["floor_consensus"]`` saying what changed).
        tol: relative tolerance (which views agree).
    """
    import dataclasses

    from layoutmvs.layout.lift import layout_element_planes

    idx = sorted(estimates)
    cviews = []
    for i in idx:
        pid, room, T, layout = meta[i]
        est = estimates[i]
        cviews.append(
            ConsensusView(
                id=pid,
                room=room,
                cam_z=float(np.asarray(T)[2, 3]),
                planes=est.planes,
                measured=est.measured,
                confidence=est.confidence,
                unit=layout_element_planes(layout, 1.0)[:, 3],
                curves=dict(est.evidence.get("curves", {})),
                weight=est.evidence.get("weight"),
            )
        )
    groups = floor_consensus(cviews, tol=tol)
    by_id = {c.id: (i, c) for i, c in zip(idx, cviews, strict=True)}
    for g in groups:
        for pid in g["views"]:
            i, c = by_id[pid]
            changed = apply_consensus(c, g["floor_z"], g["ceiling_z"], tol=tol)
            if changed is None:
                continue
            planes, measured, conf, info = changed
            est = estimates[i]
            estimates[i] = dataclasses.replace(
                est,
                planes=planes,
                measured=measured,
                confidence=conf,
                info={**est.info, "floor_consensus": {"applied": True, **info}},
            )
    return groups
