"""The storey plan of a fused reconstruction (``fused/plan.json``, docs/design.md's "Storey plan"): typed,
frozen records and the one reader / writer of the file.

:func:`plan_from_json` checks everything it reads (one ``ValueError`` ``"plan.json: <field>: <rule>"``):
the version (2 written; 1 read too: it has no ``opening_sources`` nor per-opening ``evidence`` / ``score``,
which read as ``("floor",)``, ``("floor",)``, ``None``: version 1 found openings from the floors only), the
units, the settings, the opening sources, rooms (ids ``R<n>``, simple counter-clockwise polygons, heights,
views, their walls' ids and confidences), walls (ids ``W<n>``, one or two rooms of the plan, a centre line
of two distinct points, a thickness in (0, 10], ``measured`` / ``pooled`` / ``assumed``) and openings (ids
``O<n>``, a wall of the plan and its rooms, a width > 0, ``door`` / ``passage``, evidence among the plan's
sources, a score in [-2, 2] or null), and that no two rooms overlap (within 1e-6 of the storey's area).
"""

from __future__ import annotations

import os
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np

from layoutmvs.formats.reconstruction_io import write_json
from layoutmvs.formats.scene import check_units
from layoutmvs.formats.validate import check_number, check_polygon, check_vector, id_list_problem, show
from layoutmvs.io.jsonfile import read_json_file

__all__ = [
    "PLAN_FILE",
    "WALL_CONFIDENCE",
    "THICKNESS_SOURCES",
    "OPENING_KINDS",
    "OPENING_EVIDENCE",
    "PlanSettings",
    "ManhattanSnap",
    "RoomWall",
    "PlanRoom",
    "PlanWall",
    "PlanOpening",
    "StoreyPlan",
    "plan_from_json",
    "read_plan",
    "write_plan",
]

PLAN_FILE = "plan.json"
WRITTEN_BY = "layoutmvs fuse"
WALL_CONFIDENCE = ("measured", "inferred", "assumed")
THICKNESS_SOURCES = ("measured", "pooled", "assumed")
OPENING_KINDS = ("door", "passage")
#: What an opening can be found from: a view's visible floor crossing the wall, or the panoramas' pixels.
OPENING_EVIDENCE = ("floor", "photometric")
#: The versions read: 1 (no opening evidence: every opening was a floor crossing), 2 (written).
VERSIONS = (1, 2)
_WHERE = PLAN_FILE
#: Settings a reader may find missing (they take their defaults): the contract's first plan.json had five.
OPTIONAL_SETTINGS = ("merge_overlap", "angle_tol_deg", "min_opening", "passage_width")


@dataclass(frozen=True)
class PlanSettings:
    """How the plan was built (``settings``; lengths in the scene's units, angles in degrees).

    Attributes:
        manhattan: walls snapped to the storey's two dominant directions.
        manhattan_tol_deg: a wall within this of a dominant direction is snapped.
        default_thickness: the thickness of a wall not seen from both sides (and of outer walls).
        max_thickness: two facing walls farther apart than this have no wall between them.
        merge_open_plan: merge rooms whose views' floors overlap with no wall between them.
        merge_overlap: the views' floor overlap (of the smaller floor) that merges two rooms.
        angle_tol_deg: two walls within this are parallel (facing walls, the angle histogram's window).
        min_opening: a crossing narrower than this is no opening.
        passage_width: an opening wider than this is a ``passage``, else a ``door``.
    """

    manhattan: bool = False
    manhattan_tol_deg: float = 5.0
    default_thickness: float = 0.15
    max_thickness: float = 0.5
    merge_open_plan: bool = True
    merge_overlap: float = 0.2
    angle_tol_deg: float = 5.0
    min_opening: float = 0.3
    passage_width: float = 1.2

    def __post_init__(self) -> None:
        check_settings(self.to_json(), f"{_WHERE}: settings")

    def to_json(self) -> dict[str, Any]:
        return {f.name: getattr(self, f.name) for f in fields(self)}


def check_settings(data: Any, where: str) -> None:
    """Refuse bad settings (one ``ValueError`` naming the field)."""
    if not isinstance(data, Mapping):
        raise ValueError(f"{where}: expected an object, got {show(data)}")
    names = [f.name for f in fields(PlanSettings)]
    unknown = sorted(set(data) - set(names))
    if unknown:
        raise ValueError(f"{where}: unknown key(s) {unknown}")
    for name in names:
        if name not in data:
            if name in OPTIONAL_SETTINGS:
                continue
            raise ValueError(f"{where}.{name}: missing")
        v = data[name]
        if name in ("manhattan", "merge_open_plan"):
            if not isinstance(v, bool):
                raise ValueError(f"{where}.{name}: expected true or false, got {show(v)}")
            continue
        hi = 45.0 if name.endswith("_deg") else 1e6
        lo = 0.0
        check_number(v, f"{where}.{name}", lo=lo, hi=hi)
        if name in ("default_thickness", "max_thickness", "passage_width") and not float(v) > 0:
            raise ValueError(f"{where}.{name}: expected a number > 0, got {show(v)}")
    if float(data["default_thickness"]) > float(data["max_thickness"]):
        raise ValueError(f"{where}.default_thickness: larger than max_thickness ({data['max_thickness']})")


@dataclass(frozen=True)
class ManhattanSnap:
    """One wall snapped to a dominant direction (its centre line's angle before and after, degrees)."""

    wall: str
    from_deg: float
    to_deg: float


@dataclass(frozen=True)
class RoomWall:
    """One wall of a room as the room sees it: the wall's id, the length of the room's face on it, and how
    the room knows it (``measured``: a measured element; ``inferred``: only inferred ones; ``assumed``:
    no element of the room's views, the plan made it)."""

    wall: str
    length: float
    confidence: str


@dataclass(frozen=True)
class PlanRoom:
    """A room of the plan (docs/design.md's "Storey plan"); ``polygon`` is counter-clockwise, its faces."""

    id: str
    name: str | None
    source_rooms: tuple[str, ...]
    polygon: tuple[tuple[float, float], ...]
    area: float
    perimeter: float
    floor_z: float
    ceiling_z: float
    ceiling_height: float
    views: tuple[str, ...]
    walls: tuple[RoomWall, ...]


@dataclass(frozen=True)
class PlanWall:
    """A wall: one room (an outer wall) or two sharing it; ``line`` its centre line."""

    id: str
    rooms: tuple[str, ...]
    line: tuple[tuple[float, float], tuple[float, float]]
    thickness: float
    thickness_source: str


@dataclass(frozen=True)
class PlanOpening:
    """A door or passage in a wall, where views see from one room into the next.

    ``evidence``: what found it (:data:`OPENING_EVIDENCE`); ``score``: the photometric evidence's mean margin
    (open NCC minus closed NCC, :mod:`layoutmvs.fusion.plan_openings`), ``None`` without it."""

    id: str
    wall: str
    rooms: tuple[str, str]
    center: tuple[float, float]
    width: float
    kind: str
    views: tuple[str, ...]
    evidence: tuple[str, ...] = ("floor",)
    score: float | None = None


@dataclass(frozen=True)
class StoreyPlan:
    """The contents of ``plan.json``."""

    units: str
    settings: PlanSettings
    directions_deg: tuple[float, float] | None
    snaps: tuple[ManhattanSnap, ...]
    rooms: tuple[PlanRoom, ...]
    walls: tuple[PlanWall, ...]
    openings: tuple[PlanOpening, ...]
    opening_sources: tuple[str, ...] = ("floor",)

    def room(self, room_id: str) -> PlanRoom:
        for r in self.rooms:
            if r.id == room_id:
                return r
        raise KeyError(f"plan: no room {room_id!r}")

    def to_json(self) -> dict[str, Any]:
        def pts(p: Sequence[Sequence[float]]) -> list[list[float]]:
            return [[float(x), float(y)] for x, y in p]

        return {
            "version": 2,
            "written_by": WRITTEN_BY,
            "units": self.units,
            "settings": self.settings.to_json(),
            "opening_sources": list(self.opening_sources),
            "manhattan": {
                "directions_deg": None if self.directions_deg is None else [float(a) for a in self.directions_deg],
                "snaps": [{"wall": s.wall, "from_deg": s.from_deg, "to_deg": s.to_deg} for s in self.snaps],
            },
            "rooms": [
                {
                    "id": r.id,
                    "name": r.name,
                    "source_rooms": list(r.source_rooms),
                    "polygon": pts(r.polygon),
                    "area": r.area,
                    "perimeter": r.perimeter,
                    "floor_z": r.floor_z,
                    "ceiling_z": r.ceiling_z,
                    "ceiling_height": r.ceiling_height,
                    "views": list(r.views),
                    "walls": [{"wall": w.wall, "length": w.length, "confidence": w.confidence} for w in r.walls],
                }
                for r in self.rooms
            ],
            "walls": [
                {
                    "id": w.id,
                    "rooms": list(w.rooms),
                    "line": pts(w.line),
                    "thickness": w.thickness,
                    "thickness_source": w.thickness_source,
                }
                for w in self.walls
            ],
            "openings": [
                {
                    "id": o.id,
                    "wall": o.wall,
                    "rooms": list(o.rooms),
                    "center": [float(o.center[0]), float(o.center[1])],
                    "width": o.width,
                    "kind": o.kind,
                    "views": list(o.views),
                    "evidence": list(o.evidence),
                    "score": o.score,
                }
                for o in self.openings
            ],
        }


# --------------------------------------------------------------------------------------------------- reading


def _obj(x: Any, where: str, keys: Sequence[str]) -> Mapping[str, Any]:
    if not isinstance(x, Mapping):
        raise ValueError(f"{where}: expected an object, got {show(x)}")
    sep = ": " if where.endswith(".json") else "."  # the file's own keys: "plan.json: walls: missing"
    for k in keys:
        if k not in x:
            raise ValueError(f"{where}{sep}{k}: missing")
    return x


def _list(x: Any, where: str) -> list[Any]:
    if not isinstance(x, list):
        raise ValueError(f"{where}: expected a list, got {show(x)}")
    return x


def _id(x: Any, where: str, prefix: str, seen: set[str]) -> str:
    if not (isinstance(x, str) and re.fullmatch(prefix + r"[1-9][0-9]{0,8}", x)):
        raise ValueError(f"{where}: expected an id {prefix}1, {prefix}2, ..., got {show(x)}")
    if x in seen:
        raise ValueError(f"{where}: {x!r} is not unique")
    seen.add(x)
    return x


def _enum(x: Any, where: str, allowed: Sequence[str]) -> str:
    if x not in allowed:
        raise ValueError(f"{where}: expected one of {', '.join(allowed)}, got {show(x)}")
    return str(x)


def _views(x: Any, where: str) -> tuple[str, ...]:
    problem = id_list_problem(x)
    if problem is not None:
        raise ValueError(f"{where}: {problem}")
    return tuple(x)


def _evidence(x: Any, where: str) -> tuple[str, ...]:
    items = _list(x, where)
    if len(set(map(str, items))) != len(items) or not all(i in OPENING_EVIDENCE for i in items):
        raise ValueError(f"{where}: expected distinct items of {', '.join(OPENING_EVIDENCE)}, got {show(x)}")
    return tuple(sorted(items, key=OPENING_EVIDENCE.index))


def _refs(x: Any, where: str, known: Mapping[str, Any], lo: int, hi: int) -> tuple[str, ...]:
    ids = _list(x, where)
    if not (lo <= len(ids) <= hi) or len(set(map(str, ids))) != len(ids):
        raise ValueError(f"{where}: expected {lo} to {hi} distinct ids, got {show(x)}")
    for i in ids:
        if not isinstance(i, str) or i not in known:
            raise ValueError(f"{where}: {show(i)} is not an id of the plan")
    return tuple(ids)


def _room(x: Any, where: str, seen: set[str]) -> tuple[PlanRoom, list[Mapping[str, Any]]]:
    keys: tuple[str, ...] = ("id", "name", "source_rooms", "polygon", "area", "perimeter", "floor_z", "ceiling_z")
    keys += ("ceiling_height", "views", "walls")
    r = _obj(x, where, keys)
    rid = _id(r["id"], f"{where}.id", "R", seen)
    name = r["name"]
    if name is not None and not (isinstance(name, str) and 0 < len(name) <= 200):
        raise ValueError(f"{where}.name: expected null or a string of 1 to 200 characters, got {show(name)}")
    src = _list(r["source_rooms"], f"{where}.source_rooms")
    if not src or not all(isinstance(s, str) and 0 < len(s) <= 200 for s in src):
        raise ValueError(f"{where}.source_rooms: expected a non-empty list of room ids")
    poly = check_polygon(r["polygon"], f"{where}.polygon", distinct=True)
    x_, y_ = poly[:, 0], poly[:, 1]
    signed = 0.5 * float((x_ * np.roll(y_, -1) - np.roll(x_, -1) * y_).sum())
    if signed <= 0:
        raise ValueError(f"{where}.polygon: expected counter-clockwise corners")
    area = check_number(r["area"], f"{where}.area", lo=0.0, hi=1e12, bound=None)
    if abs(area - signed) > 1e-6 * max(1.0, signed):
        raise ValueError(f"{where}.area: {area:g} is not the polygon's area {signed:g}")
    perimeter = check_number(r["perimeter"], f"{where}.perimeter", lo=0.0, hi=1e12, bound=None)
    fz = check_number(r["floor_z"], f"{where}.floor_z")
    cz = check_number(r["ceiling_z"], f"{where}.ceiling_z")
    if not cz > fz:
        raise ValueError(f"{where}.ceiling_z: expected above floor_z ({fz:g}), got {cz:g}")
    ch = check_number(r["ceiling_height"], f"{where}.ceiling_height", lo=0.0, hi=1e6)
    if abs(ch - (cz - fz)) > 1e-6:
        raise ValueError(f"{where}.ceiling_height: expected ceiling_z - floor_z = {cz - fz:g}, got {ch:g}")
    views = _views(r["views"], f"{where}.views")
    walls = _list(r["walls"], f"{where}.walls")
    room = PlanRoom(
        rid, name, tuple(src), tuple((float(a), float(b)) for a, b in poly), area, perimeter, fz, cz, ch, views, ()
    )
    return room, walls


def plan_from_json(data: Any, where: str = _WHERE) -> StoreyPlan:
    """The :class:`StoreyPlan` of parsed ``plan.json`` content, checked (module docstring)."""
    import shapely
    from shapely.geometry import Polygon

    d = _obj(data, where, ("version", "written_by", "units", "settings", "manhattan", "rooms", "walls", "openings"))
    if d["version"] not in VERSIONS or isinstance(d["version"], bool):
        raise ValueError(f"{where}: version: expected 1 or 2, got {show(d['version'])}")
    v2 = d["version"] == 2
    sources: tuple[str, ...] = ("floor",)
    if v2:
        sources = _evidence(_obj(d, where, ("opening_sources",))["opening_sources"], f"{where}: opening_sources")
    if not isinstance(d["written_by"], str):
        raise ValueError(f"{where}: written_by: expected a string, got {show(d['written_by'])}")
    units = check_units(d["units"], f"{where}: units")
    check_settings(d["settings"], f"{where}: settings")
    settings = PlanSettings(**{k: d["settings"][k] for k in d["settings"]})
    man = _obj(d["manhattan"], f"{where}: manhattan", ("directions_deg", "snaps"))
    dirs = None
    if man["directions_deg"] is not None:
        v = check_vector(man["directions_deg"], 2, f"{where}: manhattan.directions_deg", bound=360.0)
        dirs = (float(v[0]), float(v[1]))
    rooms_raw, room_walls, seen_r = [], [], set[str]()
    for i, x in enumerate(_list(d["rooms"], f"{where}: rooms")):
        room, walls = _room(x, f"{where}: rooms[{i}]", seen_r)
        rooms_raw.append(room)
        room_walls.append(walls)
    by_room = {r.id: r for r in rooms_raw}
    walls_out, seen_w = [], set[str]()
    for i, x in enumerate(_list(d["walls"], f"{where}: walls")):
        w = _obj(x, f"{where}: walls[{i}]", ("id", "rooms", "line", "thickness", "thickness_source"))
        at = f"{where}: walls[{i}]"
        wid = _id(w["id"], f"{at}.id", "W", seen_w)
        rooms = _refs(w["rooms"], f"{at}.rooms", by_room, 1, 2)
        line = _list(w["line"], f"{at}.line")
        if len(line) != 2:
            raise ValueError(f"{at}.line: expected two points, got {show(line)}")
        p0, p1 = (check_vector(p, 2, f"{at}.line") for p in line)
        if float(((p1 - p0) ** 2).sum()) == 0.0:
            raise ValueError(f"{at}.line: the two points are the same")
        th = check_number(w["thickness"], f"{at}.thickness", lo=0.0, hi=10.0)
        if not th > 0:
            raise ValueError(f"{at}.thickness: expected a number > 0, got {show(w['thickness'])}")
        src = _enum(w["thickness_source"], f"{at}.thickness_source", THICKNESS_SOURCES)
        walls_out.append(PlanWall(wid, rooms, ((float(p0[0]), float(p0[1])), (float(p1[0]), float(p1[1]))), th, src))
    by_wall = {w.id: w for w in walls_out}
    rooms_out = []
    for i, (room, walls) in enumerate(zip(rooms_raw, room_walls, strict=True)):
        rw = []
        for j, x in enumerate(walls):
            at = f"{where}: rooms[{i}].walls[{j}]"
            w = _obj(x, at, ("wall", "length", "confidence"))
            if w["wall"] not in by_wall or room.id not in by_wall[w["wall"]].rooms:
                raise ValueError(f"{at}.wall: {show(w['wall'])} is not a wall of room {room.id}")
            length = check_number(w["length"], f"{at}.length", lo=0.0, hi=1e12, bound=None)
            rw.append(RoomWall(w["wall"], length, _enum(w["confidence"], f"{at}.confidence", WALL_CONFIDENCE)))
        rooms_out.append(PlanRoom(**{**{f.name: getattr(room, f.name) for f in fields(room)}, "walls": tuple(rw)}))
    snaps = []
    for i, x in enumerate(_list(man["snaps"], f"{where}: manhattan.snaps")):
        s = _obj(x, f"{where}: manhattan.snaps[{i}]", ("wall", "from_deg", "to_deg"))
        if s["wall"] not in by_wall:
            raise ValueError(f"{where}: manhattan.snaps[{i}].wall: {show(s['wall'])} is not a wall of the plan")
        a = check_number(s["from_deg"], f"{where}: manhattan.snaps[{i}].from_deg", bound=360.0)
        b = check_number(s["to_deg"], f"{where}: manhattan.snaps[{i}].to_deg", bound=360.0)
        snaps.append(ManhattanSnap(s["wall"], a, b))
    openings, seen_o = [], set[str]()
    for i, x in enumerate(_list(d["openings"], f"{where}: openings")):
        at = f"{where}: openings[{i}]"
        o = _obj(
            x, at, ("id", "wall", "rooms", "center", "width", "kind", "views") + (("evidence", "score") if v2 else ())
        )
        oid = _id(o["id"], f"{at}.id", "O", seen_o)
        if o["wall"] not in by_wall:
            raise ValueError(f"{at}.wall: {show(o['wall'])} is not a wall of the plan")
        rooms = _refs(o["rooms"], f"{at}.rooms", by_room, 2, 2)
        if set(rooms) != set(by_wall[o["wall"]].rooms):
            raise ValueError(f"{at}.rooms: expected the rooms of wall {o['wall']}, got {show(o['rooms'])}")
        c = check_vector(o["center"], 2, f"{at}.center")
        width = check_number(o["width"], f"{at}.width", lo=0.0, hi=1e6)
        if not width > 0:
            raise ValueError(f"{at}.width: expected a number > 0, got {show(o['width'])}")
        kind = _enum(o["kind"], f"{at}.kind", OPENING_KINDS)
        views = _views(o["views"], f"{at}.views")
        evidence: tuple[str, ...] = ("floor",)
        score: float | None = None
        if v2:
            evidence = _evidence(o["evidence"], f"{at}.evidence")
            if not evidence or not set(evidence) <= set(sources):
                raise ValueError(
                    f"{at}.evidence: expected some of opening_sources {list(sources)}, got {show(evidence)}"
                )
            if o["score"] is not None:
                score = check_number(o["score"], f"{at}.score", lo=-2.0, hi=2.0)
        openings.append(
            PlanOpening(
                oid, o["wall"], (rooms[0], rooms[1]), (float(c[0]), float(c[1])), width, kind, views, evidence, score
            )
        )
    polys = [Polygon(r.polygon) for r in rooms_out]
    total = sum(p.area for p in polys)
    tree = shapely.STRtree(polys)
    for a, b in zip(*tree.query(polys, predicate="intersects"), strict=True):
        if a < b and polys[a].intersection(polys[b]).area > 1e-6 * total:
            raise ValueError(f"{where}: rooms: {rooms_out[a].id} and {rooms_out[b].id} overlap (rooms partition)")
    return StoreyPlan(units, settings, dirs, tuple(snaps), tuple(rooms_out), tuple(walls_out), tuple(openings), sources)


def read_plan(folder: str | os.PathLike[str]) -> StoreyPlan | None:
    """``folder/plan.json`` (or ``folder`` itself when it is a file) checked (:func:`plan_from_json`); ``None`` when
    there is none."""

    path = Path(folder) if Path(folder).is_file() else Path(folder) / PLAN_FILE
    if not path.is_file():
        return None
    return plan_from_json(read_json_file(path, "storey plan", dict))


def write_plan(path: str | os.PathLike[str], plan: StoreyPlan) -> None:
    """Write ``plan`` to ``path`` (checked first: what is written reads back)."""

    data = plan.to_json()
    plan_from_json(data)
    write_json(path, data)
