"""Metrics of a storey plan (``fused/plan.json``) against a scene's true rooms (docs/design.md, "Metrics").

Pure functions of polygons, ids and numbers (shapely, scipy), so each can be checked by hand:

* ``plan_iou``: IoU of the union of the plan's rooms with the union of the true rooms;
* ``match_rooms``: plan rooms matched one to one to true rooms by their views (the count of a plan room's views
  whose panorama stands in the true room; ``scipy.optimize.linear_sum_assignment`` maximising the total;
  pairs sharing no view are not matched);
* ``room_iou`` (mean over matched pairs) and ``area_error`` (mean ``|A_plan - A_true| / A_true``);
* ``room_count`` (plan, true);
* ``overlap``: the sum of the pairwise overlap areas of the plan's rooms over the area of their union (0 for a
  partition);
* ``opening_recall``: the share of true openings with a plan opening on the same (matched) pair of rooms whose
  centre lies within ``tol`` (0.5 m) of the true one (each plan opening used once); ``None`` without true openings;
* ``opening_precision``: the share of the plan's openings so matched to a true one; ``None`` without plan openings;
* ``wall_thickness_error``: the mean ``|t_plan - t_true|`` over the true walls between two rooms matched to a
  plan wall between the matched rooms whose centre line's midpoint lies within ``tol`` of the true line;
  ``None`` without true walls.

:func:`evaluate_plan` reads the truth defensively: ``scene.openings`` / ``scene.walls`` when the Scene type has
them, else the same keys of the raw ``scene.json``.
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

__all__ = [
    "plan_iou",
    "match_rooms",
    "room_ious",
    "area_error",
    "overlap_ratio",
    "match_openings",
    "opening_recall",
    "opening_precision",
    "opening_scores",
    "wall_thickness_error",
    "evaluate_plan",
]


def _poly(xy: Any) -> Any:
    from shapely.geometry import Polygon

    p = Polygon(np.asarray(xy, dtype=np.float64))
    return p if p.is_valid else p.buffer(0)


def plan_iou(plan_polygons: Sequence[Any], true_polygons: Sequence[Any]) -> float:
    """IoU of the union of ``plan_polygons`` with the union of ``true_polygons`` (lists of ``[x, y]`` corners)."""
    import shapely

    a = shapely.union_all([_poly(p) for p in plan_polygons])
    b = shapely.union_all([_poly(p) for p in true_polygons])
    union = a.union(b).area
    return float(a.intersection(b).area / union) if union > 0 else 0.0


def match_rooms(plan_views: Sequence[Sequence[str]], true_room_of: Mapping[str, str | None]) -> dict[int, str]:
    """``{plan room index: true room id}`` (module docstring): ``true_room_of`` maps each panorama to its room."""
    from scipy.optimize import linear_sum_assignment

    true_ids = sorted({r for r in true_room_of.values() if r is not None})
    if not plan_views or not true_ids:
        return {}
    counts = np.zeros((len(plan_views), len(true_ids)))
    for i, views in enumerate(plan_views):
        for v in views:
            r = true_room_of.get(v)
            if r is not None:
                counts[i, true_ids.index(r)] += 1
    rows, cols = linear_sum_assignment(-counts)
    return {int(i): true_ids[int(j)] for i, j in zip(rows, cols, strict=True) if counts[i, j] > 0}


def room_ious(plan_polygons: Sequence[Any], true_polygons: Mapping[str, Any], match: Mapping[int, str]) -> list[float]:
    """2D IoU of each matched pair (in the order of the plan's rooms)."""
    out = []
    for i in sorted(match):
        a, b = _poly(plan_polygons[i]), _poly(true_polygons[match[i]])
        union = a.union(b).area
        out.append(float(a.intersection(b).area / union) if union > 0 else 0.0)
    return out


def area_error(
    plan_polygons: Sequence[Any], true_polygons: Mapping[str, Any], match: Mapping[int, str]
) -> float | None:
    """Mean ``|A_plan - A_true| / A_true`` over the matched pairs (``None`` when none is matched)."""
    errs = []
    for i in sorted(match):
        a, b = _poly(plan_polygons[i]).area, _poly(true_polygons[match[i]]).area
        errs.append(abs(a - b) / b)
    return float(np.mean(errs)) if errs else None


def overlap_ratio(plan_polygons: Sequence[Any]) -> float:
    """Sum of the pairwise overlap areas over the area of the union (0 when the rooms partition)."""
    import shapely

    polys = [_poly(p) for p in plan_polygons]
    total = shapely.union_all(polys).area if polys else 0.0
    s = sum(polys[i].intersection(polys[j]).area for i in range(len(polys)) for j in range(i + 1, len(polys)))
    return float(s / total) if total > 0 else 0.0


def match_openings(
    true_openings: Sequence[Mapping[str, Any]],
    plan_openings: Sequence[Mapping[str, Any]],
    plan_to_true: Mapping[str, str],
    tol: float = 0.5,
) -> int:
    """How many of ``true_openings`` (``rooms``, ``center``) are found by ``plan_openings`` (``rooms`` as plan room
    ids, ``center``): same pair of rooms once mapped by ``plan_to_true`` (plan id -> true id), centre within
    ``tol``, the nearest unused plan opening taken for each true one in turn (each plan opening used once)."""
    used: set[int] = set()
    for t in true_openings:
        pair = set(t["rooms"])
        best, best_d = None, tol
        for k, p in enumerate(plan_openings):
            if k in used or {plan_to_true.get(r) for r in p["rooms"]} != pair:
                continue
            d = float(np.linalg.norm(np.asarray(p["center"], float) - np.asarray(t["center"], float)))
            if d <= best_d:
                best, best_d = k, d
        if best is not None:
            used.add(best)
    return len(used)


def opening_recall(
    true_openings: Sequence[Mapping[str, Any]],
    plan_openings: Sequence[Mapping[str, Any]],
    plan_to_true: Mapping[str, str],
    tol: float = 0.5,
) -> float | None:
    """Share of ``true_openings`` found (:func:`match_openings`); ``None`` without true openings."""
    return opening_scores(true_openings, plan_openings, plan_to_true, tol)[0]


def opening_precision(
    true_openings: Sequence[Mapping[str, Any]],
    plan_openings: Sequence[Mapping[str, Any]],
    plan_to_true: Mapping[str, str],
    tol: float = 0.5,
) -> float | None:
    """Share of ``plan_openings`` that match a true opening (:func:`match_openings`): recall alone is met by
    openings everywhere. ``None`` when the plan has no openings or the truth has none recorded."""
    return opening_scores(true_openings, plan_openings, plan_to_true, tol)[1]


def opening_scores(
    true_openings: Sequence[Mapping[str, Any]],
    plan_openings: Sequence[Mapping[str, Any]],
    plan_to_true: Mapping[str, str],
    tol: float = 0.5,
) -> tuple[float | None, float | None]:
    """``(recall, precision)`` of :func:`opening_recall` and :func:`opening_precision` from one matching."""
    if not true_openings:
        return None, None
    found = match_openings(true_openings, plan_openings, plan_to_true, tol)
    return found / len(true_openings), (found / len(plan_openings) if plan_openings else None)


def _line_distance(p: Any, line: Any) -> float:
    from shapely.geometry import LineString, Point

    return float(LineString(np.asarray(line, float)).distance(Point(np.asarray(p, float))))


def wall_thickness_error(
    true_walls: Sequence[Mapping[str, Any]],
    plan_walls: Sequence[Mapping[str, Any]],
    plan_to_true: Mapping[str, str],
    tol: float = 0.5,
) -> float | None:
    """Mean ``|t_plan - t_true|`` over the true walls between two rooms with a matching plan wall (module
    docstring); ``None`` when no true wall is matched."""
    errs = []
    for t in true_walls:
        if len(t.get("rooms", [])) != 2:
            continue
        best, best_d = None, tol
        for p in plan_walls:
            if len(p["rooms"]) != 2 or {plan_to_true.get(r) for r in p["rooms"]} != set(t["rooms"]):
                continue
            d = _line_distance(np.mean(np.asarray(p["line"], float), axis=0), t["line"])
            if d <= best_d:
                best, best_d = p, d
        if best is not None:
            errs.append(abs(float(best["thickness"]) - float(t["thickness"])))
    return float(np.mean(errs)) if errs else None


def _truth(scene: Any, key: str, scene_dir: str | Path | None) -> list[Mapping[str, Any]]:
    val = getattr(scene, key, None)
    if val is None and scene_dir is not None:
        path = Path(scene_dir) / "scene.json"
        try:
            val = json.loads(path.read_text(encoding="utf-8")).get(key)
        except (OSError, ValueError, AttributeError):
            val = None
    out: list[Mapping[str, Any]] = []
    for x in val or []:
        d = x if isinstance(x, Mapping) else getattr(x, "__dict__", {})
        if "rooms" in d and ("center" in d or "line" in d):
            out.append({k: (list(v) if isinstance(v, tuple) else v) for k, v in d.items()})
    return out


def evaluate_plan(plan: Any, scene: Any, scene_dir: str | Path | None = None) -> dict[str, Any]:
    """Every metric of the module of a :class:`~layoutmvs.formats.plan.StoreyPlan` against ``scene``'s rooms.

    Returns:
        ``{"plan_iou", "room_iou", "room_ious", "area_error", "rooms": {"plan", "true"}, "overlap",
        "opening_recall", "opening_precision", "wall_thickness_error", "matched": {plan room id: true room id}}``.
    """
    polys = [r.polygon for r in plan.rooms]
    true_polys = {r.id: r.floor_polygon for r in scene.rooms}
    match = match_rooms([r.views for r in plan.rooms], {p.id: p.room for p in scene.panoramas})
    ious = room_ious(polys, true_polys, match)
    plan_to_true = {plan.rooms[i].id: t for i, t in match.items()}
    openings = [{"rooms": list(o.rooms), "center": list(o.center)} for o in plan.openings]
    true_openings = _truth(scene, "openings", scene_dir)
    walls = [{"rooms": list(w.rooms), "line": [list(p) for p in w.line], "thickness": w.thickness} for w in plan.walls]
    recall, precision = opening_scores(true_openings, openings, plan_to_true)
    return {
        "plan_iou": plan_iou(polys, list(true_polys.values())) if polys and true_polys else 0.0,
        "room_iou": float(np.mean(ious)) if ious else None,
        "room_ious": {plan.rooms[i].id: v for i, v in zip(sorted(match), ious, strict=True)},
        "area_error": area_error(polys, true_polys, match),
        "rooms": {"plan": len(plan.rooms), "true": len(scene.rooms)},
        "overlap": overlap_ratio(polys),
        "opening_recall": recall,
        "opening_precision": precision,
        "wall_thickness_error": wall_thickness_error(_truth(scene, "walls", scene_dir), walls, plan_to_true),
        "matched": plan_to_true,
    }
