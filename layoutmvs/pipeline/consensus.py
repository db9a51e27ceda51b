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
3. **Robustness.** Each view's own best height is a candidate; the candidate that the most views
   agree with (within ``tol`` of their camera height) picks the views used, the others are outliers.
   Then the minimum of the used views' summed curves (parabolic refinement), or the weighted median of
   their measured heights, is the consensus.
4. **Apply.** Each view's floor distance becomes ``z_cam - z_floor``; its scale is that camera
   height. Elements the method measured that agree with the new scale (within ``tol``) keep their own
   distances; the others, and the inferred ones, take the 2D layout's shape at the new scale. The
   ceiling gets the same treatment when enough views support it.

The estimate per group (views used, outliers, spread, floor / ceiling z) is reported in
``summary.json`` (``"floor_consensus"``).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = ["STOREY_GAP", "ConsensusView", "group_views", "floor_consensus", "apply_consensus"]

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


def group_views(views: Sequence[ConsensusView]) -> list[list[int]]:
    """Indices of the views of each group: by room when every view has one, else by storey."""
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
    return (cost - lo) / max(med - lo, 1e-9)


def _element_z(view: ConsensusView, k: int, d: float | np.ndarray) -> float | np.ndarray:
    """World height of element ``k`` (0 ceiling, 1 floor) at camera-frame distance ``d``."""
    return view.cam_z + d if k == 0 else view.cam_z - d


def _best_z(view: ConsensusView, k: int) -> float | None:
    """The view's own height of element ``k``: its curve's minimum, or its measured distance."""
    if k in view.curves:
        d, cost = view.curves[k]
        return float(_element_z(view, k, float(d[int(np.argmin(cost))])))
    if view.measured[k]:
        return float(_element_z(view, k, float(view.planes[k, 3])))
    return None


def _estimate(views: Sequence[ConsensusView], members: Sequence[int], k: int) -> float | None:
    """The consensus height of element ``k`` over ``members`` (see the module docstring), or ``None``."""
    curved = [i for i in members if k in views[i].curves and np.isfinite(views[i].curves[k][1]).all()]
    if curved:
        lo = min(float(np.min(_element_z(views[i], k, views[i].curves[k][0]))) for i in curved)
        hi = max(float(np.max(_element_z(views[i], k, views[i].curves[k][0]))) for i in curved)
        grid = np.linspace(lo, hi, _GRID)
        total = np.zeros_like(grid)
        wsum = 0.0
        for i in curved:
            d, cost = views[i].curves[k]
            z = _element_z(views[i], k, d)
            c = _normalised(cost)
            order = np.argsort(z)
            w = float(views[i].weight[k]) if views[i].weight is not None else 1.0
            if not np.isfinite(w) or w <= 0:
                continue
            w = np.sqrt(w)  # support counts, but a large view must not drown the others
            total += w * np.interp(grid, z[order], c[order], left=1.0, right=1.0)
            wsum += w
        if wsum > 0:
            j = int(np.argmin(total))
            if 0 < j < len(grid) - 1:
                a, b, c = total[j - 1], total[j], total[j + 1]
                den = a - 2 * b + c
                off = 0.5 * (a - c) / den if den > 1e-12 else 0.0
                return float(grid[j] + np.clip(off, -0.5, 0.5) * (grid[1] - grid[0]))
            return float(grid[j])
    zs, ws = [], []
    for i in members:
        if views[i].measured[k] and views[i].confidence[k] > 0:
            zs.append(float(_element_z(views[i], k, float(views[i].planes[k, 3]))))
            ws.append(float(views[i].confidence[k]))
    if not zs:
        return None
    order = np.argsort(zs)
    cum = np.cumsum(np.asarray(ws)[order])
    return float(np.asarray(zs)[order][int(np.searchsorted(cum, 0.5 * cum[-1]))])


def _agreeing(views: Sequence[ConsensusView], members: Sequence[int], k: int, tol: float) -> list[int]:
    """The largest set of views whose own heights of element ``k`` agree within ``tol`` (relative).

    Every view's own best height is a candidate; the candidate that the most views agree with wins
    (ties: the larger summed support weight), so one confident outlier cannot pull the consensus.
    Views without evidence of their own are kept (they take the consensus, they do not vote).
    """
    own = {i: _best_z(views[i], k) for i in members}
    voters = [i for i in members if own[i] is not None]
    if not voters:
        return []
    best, best_key = [], (-1, -1.0)
    for c in (own[i] for i in voters):
        agree = [i for i in voters if abs(own[i] - c) <= tol * max(abs(views[i].cam_z - c), 1e-6)]
        w = sum(float(views[i].weight[k]) if views[i].weight is not None else 1.0 for i in agree)
        key = (len(agree), w)
        if key > best_key:
            best, best_key = agree, key
    return [i for i in members if i in best]


def floor_consensus(views: Sequence[ConsensusView], tol: float = 0.05) -> list[dict[str, Any]]:
    """Per group: ``{"views", "used", "outliers", "floor_z", "ceiling_z", "spread", "source"}``.

    ``spread`` is the median absolute deviation (pose units) of the used views' own floor heights from
    the consensus; ``floor_z`` / ``ceiling_z`` are ``None`` when no view of the group gives evidence.
    """
    out = []
    for members in group_views(views):
        entry: dict[str, Any] = {"views": [views[i].id for i in members]}
        for k, name in ((1, "floor_z"), (0, "ceiling_z")):
            used = _agreeing(views, members, k, tol)
            z = _estimate(views, used, k) if used else None
            entry[name] = z
            if k == 1:
                entry["used"] = [views[i].id for i in used]
                entry["outliers"] = [views[i].id for i in members if i not in used and _best_z(views[i], k) is not None]
                own = [_best_z(views[i], k) for i in used]
                own = [o for o in own if o is not None]
                entry["spread"] = float(np.median(np.abs(np.asarray(own) - z))) if own and z is not None else None
                entry["source"] = "curves" if any(1 in views[i].curves for i in used) else "measured"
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
