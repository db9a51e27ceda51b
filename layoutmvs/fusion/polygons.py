"""Polygon and graph helpers of fusion: floor polygons on a fine grid, their union or vote, rooms as components, a
layout wall's stretch in the world."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from layoutmvs.geometry import column_to_longitude

__all__ = ["components", "as_polygon", "largest_part", "voted_polygon", "at_most_corners", "layout_wall_segment"]


def components(n: int, pairs: Sequence[tuple[int, int]]) -> list[int]:
    """Connected-component label of each of ``n`` nodes (labels in order of each component's first node)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    rows = [a for a, _ in pairs]
    cols = [b for _, b in pairs]
    graph = coo_matrix((np.ones(len(pairs)), (rows, cols)), shape=(n, n))
    _, labels = connected_components(graph, directed=False)
    return [int(x) for x in labels]


def as_polygon(xy: Any) -> Any:
    """A valid shapely polygon of ``xy``, snapped to a 1 micrometre grid (GEOS overlays of nearly
    coincident edges, which fused views produce, are robust on a fixed grid)."""
    import shapely
    from shapely.errors import GEOSException
    from shapely.geometry import Polygon

    raw = Polygon(np.asarray(xy, dtype=np.float64))
    try:
        poly = shapely.set_precision(raw, 1e-6)
    except GEOSException:  # a self-crossing outline whose snapped rings leave a hole outside every shell
        try:  # repaired first, then snapped
            poly = shapely.set_precision(shapely.make_valid(raw), 1e-6)
        except GEOSException:  # the vertices rounded alone (cannot fail), then repaired below
            poly = shapely.set_precision(raw, 1e-6, mode="pointwise")
    if not poly.is_valid:
        poly = shapely.make_valid(poly)
    return largest_part(poly)


def largest_part(geom: Any) -> Any:
    """``geom`` if it is a polygon, else its largest polygon part (an empty polygon when it has none)."""
    from shapely.geometry import Polygon

    if geom.geom_type == "Polygon":
        return geom
    parts = _polygon_parts(geom)
    return max(parts, key=lambda g: g.area) if parts else Polygon()


def _polygon_parts(geom: Any) -> list[Any]:
    """The polygons of a geometry, through nested collections (``make_valid`` may give a collection holding a
    MultiPolygon beside lines)."""
    if geom.geom_type == "Polygon":
        return [geom]
    return [p for g in getattr(geom, "geoms", []) for p in _polygon_parts(g)]


def voted_polygon(polys: Sequence[Any], weights: Sequence[float], vote: float) -> Any:
    """The region inside more than ``vote`` of ``polys`` (by count): faces of their arrangement, voted.

    ``vote = 0`` is the union. The faces come from polygonising the noded boundaries, so the result is
    exact (no raster).
    """
    import shapely
    from shapely.errors import GEOSException
    from shapely.ops import polygonize

    good = [p for p in polys if p.area > 0]
    if not good:
        raise ValueError("fusion: every view of the room has an empty floor polygon")
    heaviest = good[int(np.argmax([w for p, w in zip(polys, weights, strict=True) if p.area > 0]))]
    try:
        if vote <= 0 or len(good) <= 1:
            return shapely.union_all(good, grid_size=1e-6)
        need = math.floor(vote * len(good)) + 1
        lines = shapely.union_all([p.exterior for p in good], grid_size=1e-6)
        faces = [f for f in polygonize(lines) if f.area > 1e-9]
        keep = [f for f in faces if sum(p.contains(f.representative_point()) for p in good) >= need]
        if not keep:  # no point is inside enough polygons: fall back to the heaviest view's own
            return heaviest
        return shapely.union_all(keep, grid_size=1e-6)
    except GEOSException:  # a degenerate overlay even on the grid: the heaviest view's polygon
        return heaviest


def at_most_corners(poly: Any, max_corners: int, tolerance: float = 0.01) -> Any:
    """``poly`` simplified (topology kept, tolerance doubling from ``tolerance`` m) until its exterior has
    at most ``max_corners`` corners, so a fused room reads back under the readers' corner bound."""
    out = largest_part(poly.simplify(tolerance, preserve_topology=True))
    while len(out.exterior.coords) - 1 > max_corners and tolerance < 1e3:
        tolerance *= 2.0
        out = largest_part(poly.simplify(tolerance, preserve_topology=True))
    return out


def layout_wall_segment(
    layout: Any, wall: int, T: np.ndarray, n: np.ndarray, d: float, corners: np.ndarray
) -> np.ndarray:
    """World xy endpoints of layout wall ``wall``: the corner columns' rays cut by the wall's plane.

    Where a ray grazes the wall (``n . ray < 0.05``) or meets it behind the camera, the corner from
    the consecutive walls' intersection (``corners``, world xy) is used instead.
    """
    N = layout.num_corners
    c = T[:2, 3]
    out = np.empty((2, 2))
    for j, k in enumerate((wall, (wall + 1) % N)):
        theta = column_to_longitude(float(layout.corners[k, 0]), layout.width)
        ray = T[:2, :2] @ np.array([math.cos(theta), math.sin(theta)])  # gravity-aligned pose: yaw only
        den = float(n[:2] @ ray)
        t = (d - float(n[:2] @ c)) / den if den > 0.05 else -1.0
        out[j] = c + t * ray if t > 0 else corners[k]
    return out
