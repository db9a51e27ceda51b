"""The storey plan's solids in plan view: wall bands with their thickness, openings cut into them.

Shared by the drawing (:mod:`.plan_draw`) and the exports (:mod:`.plan_export`, :mod:`.plan_ifc`) of a storey
plan (``fused/plan.json``, docs/design.md "Storey plan"). Everything here works on the plan as a plain mapping
(:func:`plan_dict` turns the typed plan, or any object with ``to_dict()`` / a dataclass, into one), so the
drawing does not depend on how the plan was read.

* A wall's **band** is its centre line buffered by half its thickness with square ends (so two walls meeting
  at a corner close it), less the rooms (a room polygon is the room's inner wall faces) and less the bands of
  the walls before it: the bands are disjoint, a shared wall is one band.
* An opening's **cut** is the rectangle ``width`` long along its wall, across the whole band.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from shapely.geometry.base import BaseGeometry

__all__ = ["DOOR_HEIGHT", "OpeningFrame", "plan_dict", "polygons", "wall_bands", "opening_frame", "wall_mass", "bounds"]

#: The height of a door opening (a lintel above it); a passage is full height.
DOOR_HEIGHT = 2.0
_SLIVER = 1e-5  # band pieces smaller than this (square units) are rounding, dropped


def plan_dict(plan: Any) -> dict[str, Any]:
    """The plan as plan.json's mapping: a mapping as it is, an object's ``to_dict()`` / ``to_json()``, or a
    dataclass's fields (``dataclasses.asdict``)."""
    if isinstance(plan, Mapping):
        return dict(plan)
    for name in ("to_dict", "to_json", "as_dict"):
        f = getattr(plan, name, None)
        if callable(f):
            out = f()
            if isinstance(out, Mapping):
                return dict(out)
    if dataclasses.is_dataclass(plan) and not isinstance(plan, type):
        return dataclasses.asdict(plan)
    raise TypeError(f"not a storey plan: {type(plan).__name__}")


def polygons(geom: Any) -> list[Any]:
    """The polygons of a shapely geometry (a Polygon, a MultiPolygon, a collection), empty ones dropped."""
    if geom is None or geom.is_empty:
        return []
    if geom.geom_type == "Polygon":
        return [geom]
    if hasattr(geom, "geoms"):
        return [p for g in geom.geoms for p in polygons(g)]
    return []


def _rooms_union(plan: Mapping[str, Any]) -> Any:
    from shapely.geometry import Polygon
    from shapely.ops import unary_union

    return unary_union([Polygon(r["polygon"]).buffer(0) for r in plan["rooms"]])


def wall_bands(plan: Mapping[str, Any]) -> dict[str, BaseGeometry]:
    """Per wall id its band (a shapely Polygon / MultiPolygon, possibly empty), disjoint from the rooms and
    from every other band (see the module docstring); openings not cut."""
    from shapely.geometry import LineString, MultiPolygon
    from shapely.ops import unary_union

    rooms = _rooms_union(plan)
    taken = None
    out: dict[str, BaseGeometry] = {}
    for wall in plan["walls"]:
        t = float(wall["thickness"])
        line = LineString([tuple(map(float, p)) for p in wall["line"]])
        band = line.buffer(t / 2, cap_style="square", join_style="mitre").difference(rooms)
        if taken is not None:
            band = band.difference(taken)
        parts = [p for p in polygons(band) if p.area > _SLIVER]
        band = MultiPolygon(parts) if len(parts) > 1 else (parts[0] if parts else MultiPolygon())
        out[str(wall["id"])] = band
        taken = band if taken is None else unary_union([taken, band])
    return out


@dataclass(frozen=True)
class OpeningFrame:
    """An opening on its wall: ``center``, ``u`` (unit, along the wall), ``n`` (unit, across it), ``width``,
    ``thickness`` (the wall's), ``kind``; :attr:`cut` the rectangle taken out of the band."""

    center: np.ndarray
    u: np.ndarray
    n: np.ndarray
    width: float
    thickness: float
    kind: str

    def corner(self, s: float, t: float) -> tuple[float, float]:
        p = self.center + s * self.u + t * self.n
        return float(p[0]), float(p[1])

    @property
    def cut(self) -> Any:
        from shapely.geometry import Polygon

        a, b = self.width / 2, self.thickness  # across: the whole band and a margin
        return Polygon([self.corner(-a, -b), self.corner(a, -b), self.corner(a, b), self.corner(-a, b)])


def opening_frame(opening: Mapping[str, Any], walls: Mapping[str, Mapping[str, Any]]) -> OpeningFrame:
    """The frame of ``opening`` on its wall (``walls``: by id); the centre is put on the wall's centre line."""
    wall = walls[str(opening["wall"])]
    (x0, y0), (x1, y1) = [tuple(map(float, p)) for p in wall["line"]]
    d = np.array([x1 - x0, y1 - y0])
    u = d / max(float(np.linalg.norm(d)), 1e-12)
    c = np.asarray(opening["center"], dtype=np.float64)
    c = np.array([x0, y0]) + float(np.dot(c - [x0, y0], u)) * u
    return OpeningFrame(
        c, u, np.array([-u[1], u[0]]), float(opening["width"]), float(wall["thickness"]), str(opening["kind"])
    )


def wall_mass(plan: Mapping[str, Any], bands: Mapping[str, Any] | None = None) -> Any:
    """All walls as one shapely geometry, the openings cut out (what a plan draws filled)."""
    from shapely.ops import unary_union

    bands = wall_bands(plan) if bands is None else bands
    walls = {str(w["id"]): w for w in plan["walls"]}
    mass = unary_union(list(bands.values()))
    cuts = [opening_frame(o, walls).cut for o in plan.get("openings", []) if str(o["wall"]) in walls]
    return mass.difference(unary_union(cuts)) if cuts else mass


def bounds(plan: Mapping[str, Any]) -> tuple[float, float, float, float]:
    """``(xmin, ymin, xmax, ymax)`` of the rooms and the walls (their thickness included)."""
    pts = [p for r in plan["rooms"] for p in r["polygon"]]
    lo, hi = np.min(pts, axis=0), np.max(pts, axis=0)
    for w in plan["walls"]:
        t = float(w["thickness"]) / 2
        a = np.asarray(w["line"], dtype=np.float64)
        lo, hi = np.minimum(lo, a.min(axis=0) - t), np.maximum(hi, a.max(axis=0) + t)
    return float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1])


def angle_deg(u: np.ndarray) -> float:
    return math.degrees(math.atan2(float(u[1]), float(u[0])))
