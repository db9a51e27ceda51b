"""scene.json's storey truth: ``walls`` and ``openings`` (docs/design.md "Scene folder", "Storey plan").

Read, checked and written by :mod:`layoutmvs.formats.folder`; both are optional (older scenes have
neither). Each broken rule is one :class:`SceneFormatError` naming the field
(``scene.json: walls[2].thickness: ...``). The rules:

- ``walls``: a list of objects ``{"id"?, "rooms", "line", "thickness"}``: ``rooms`` one or two distinct
  ids of the scene's rooms (one: an outer wall); ``line`` two distinct points ``[[x0, y0], [x1, y1]]``
  within 1e6 m of the origin; ``thickness`` a number in ``(0, MAX_THICKNESS]``; ids unique strings.
- ``openings``: a list of objects ``{"id"?, "wall"?, "rooms", "center", "width", "kind"}``: ``rooms`` two
  distinct room ids; ``center`` ``[x, y]``; ``width`` in ``(0, MAX_OPENING_WIDTH]``; ``kind`` ``door`` or
  ``passage``; ``wall``, when given, the id of a wall between the same two rooms.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from layoutmvs.formats.scene import OPENING_KINDS, Opening, Scene, SceneFormatError, Wall
from layoutmvs.formats.validate import MAX_COORD, MAX_ID_LENGTH, check_number, is_number, show

__all__ = [
    "MAX_THICKNESS",
    "MAX_OPENING_WIDTH",
    "walls_from_json",
    "openings_from_json",
    "check_storey_truth",
    "storey_truth_json",
]

#: The thickest wall a scene may record (m).
MAX_THICKNESS = 1.0
#: The widest opening a scene may record (m).
MAX_OPENING_WIDTH = 50.0


def _err(field: str, msg: str) -> SceneFormatError:
    return SceneFormatError(f"scene.json: {field}: {msg}")


def _number(x: object, field: str, lo_open: float, hi: float) -> float:
    try:
        v = check_number(x, field)
    except ValueError as e:
        raise _err(field, str(e).removeprefix(f"{field}: ")) from None
    if not lo_open < v <= hi:
        raise _err(field, f"{v:g} must be > {lo_open:g} and <= {hi:g} m")
    return v


def _points(x: object, n: int | None, field: str) -> np.ndarray:
    arr = np.asarray(x, dtype=object) if isinstance(x, list | tuple | np.ndarray) else None
    ok = arr is not None and (
        (n is None and arr.shape == (2,)) or (n is not None and arr.ndim == 2 and arr.shape == (n, 2))
    )
    if not ok or not all(is_number(v) for v in np.ravel(arr)):  # type: ignore[arg-type]
        want = "[x, y]" if n is None else f"{n} points [[x, y], ...]"
        raise _err(field, f"expected {want} (numbers), got {show(x)}")
    try:
        out = np.asarray(arr, dtype=np.float64)
    except OverflowError:
        raise _err(field, "contains a number beyond the float range") from None
    if not np.isfinite(out).all():
        raise _err(field, "contains NaN or Inf")
    if np.abs(out).max() > MAX_COORD:
        raise _err(field, f"a coordinate is beyond {MAX_COORD:g} m (not a room)")
    return out


def _room_ids(x: object, counts: tuple[int, ...], known: set[str], field: str) -> list[str]:
    if not isinstance(x, list | tuple) or len(x) not in counts or not all(isinstance(r, str) for r in x):
        what = " or ".join(str(c) for c in counts)
        raise _err(field, f"expected a list of {what} room id strings, got {show(x)}")
    if len(set(x)) != len(x):
        raise _err(field, f"the room ids must differ, got {show(list(x))}")
    for r in x:
        if r not in known:
            raise _err(field, f"unknown room {show(r)} (rooms: {show(sorted(known))})")
    return list(x)


def _id(x: object, seen: set[str], field: str) -> str | None:
    if x is None:
        return None
    if not isinstance(x, str) or not x or len(x) > MAX_ID_LENGTH:
        raise _err(field, f"expected a string of 1 to {MAX_ID_LENGTH} characters, got {show(x)}")
    if x in seen:
        raise _err(field, f"duplicate id {x!r}")
    seen.add(x)
    return x


def _objects(data: dict[str, Any], key: str, required: tuple[str, ...]) -> list[dict[str, Any]]:
    items = data.get(key, [])
    if not isinstance(items, list):
        raise _err(key, "expected a list")
    for i, item in enumerate(items):
        if not isinstance(item, dict):
            raise _err(f"{key}[{i}]", "expected an object")
        for k in required:
            if k not in item:
                raise _err(f"{key}[{i}]", f"missing key {k!r}")
    return items


def walls_from_json(data: dict[str, Any], room_ids: set[str]) -> list[Wall]:
    """The checked ``walls`` of a parsed scene.json (``[]`` when absent)."""
    walls = []
    for i, w in enumerate(_objects(data, "walls", ("rooms", "line", "thickness"))):
        walls.append(Wall(w["rooms"], _points(w["line"], 2, f"walls[{i}].line"), 0.0, id=w.get("id")))
        walls[-1].thickness = w["thickness"]  # checked below, with the rest
    _check_walls(walls, room_ids)
    return walls


def openings_from_json(data: dict[str, Any], room_ids: set[str], walls: list[Wall]) -> list[Opening]:
    """The checked ``openings`` of a parsed scene.json (``[]`` when absent)."""
    out = []
    for i, o in enumerate(_objects(data, "openings", ("rooms", "center", "width", "kind"))):
        op = Opening(o["rooms"], _points(o["center"], None, f"openings[{i}].center"), 0.0, o["kind"])
        op.width, op.id, op.wall = o["width"], o.get("id"), o.get("wall")
        out.append(op)
    _check_openings(out, room_ids, walls)
    return out


def _check_walls(walls: list[Wall], room_ids: set[str]) -> None:
    seen: set[str] = set()
    for i, w in enumerate(walls):
        f = f"walls[{i}]"
        _id(w.id, seen, f"{f}.id")
        w.rooms = _room_ids(w.rooms, (1, 2), room_ids, f"{f}.rooms")
        line = _points(np.asarray(w.line).tolist(), 2, f"{f}.line")
        if np.linalg.norm(line[1] - line[0]) <= 1e-9:
            raise _err(f"{f}.line", "the two points must differ (a wall has a length)")
        w.line = line
        w.thickness = _number(w.thickness, f"{f}.thickness", 0.0, MAX_THICKNESS)


def _check_openings(openings: list[Opening], room_ids: set[str], walls: list[Wall]) -> None:
    seen: set[str] = set()
    wall_rooms = {w.id: set(w.rooms) for w in walls if w.id is not None}
    for i, o in enumerate(openings):
        f = f"openings[{i}]"
        _id(o.id, seen, f"{f}.id")
        o.rooms = _room_ids(o.rooms, (2,), room_ids, f"{f}.rooms")
        o.center = _points(np.asarray(o.center).tolist(), None, f"{f}.center")
        o.width = _number(o.width, f"{f}.width", 0.0, MAX_OPENING_WIDTH)
        if not isinstance(o.kind, str) or o.kind not in OPENING_KINDS:
            raise _err(f"{f}.kind", f"expected one of {', '.join(OPENING_KINDS)}, got {show(o.kind)}")
        if o.wall is not None:
            if not isinstance(o.wall, str) or o.wall not in wall_rooms:
                raise _err(f"{f}.wall", f"unknown wall {show(o.wall)} (walls: {show(sorted(wall_rooms))})")
            if wall_rooms[o.wall] != set(o.rooms):
                raise _err(f"{f}.wall", f"wall {o.wall!r} is not between rooms {show(o.rooms)}")


def check_storey_truth(scene: Scene) -> None:
    """Check an in-memory scene's ``walls`` and ``openings`` (the rules above; values are normalised)."""
    room_ids = {r.id for r in scene.rooms}
    _check_walls(scene.walls, room_ids)
    _check_openings(scene.openings, room_ids, scene.walls)


def storey_truth_json(scene: Scene) -> dict[str, Any]:
    """``{"walls": [...], "openings": [...]}`` for scene.json, each key only when the list is non-empty."""
    out: dict[str, Any] = {}
    if scene.walls:
        out["walls"] = [
            {
                **({"id": w.id} if w.id is not None else {}),
                "rooms": list(w.rooms),
                "line": [[float(x), float(y)] for x, y in np.asarray(w.line)],
                "thickness": float(w.thickness),
            }
            for w in scene.walls
        ]
    if scene.openings:
        out["openings"] = [
            {
                **({"id": o.id} if o.id is not None else {}),
                **({"wall": o.wall} if o.wall is not None else {}),
                "rooms": list(o.rooms),
                "center": [float(v) for v in np.asarray(o.center)],
                "width": float(o.width),
                "kind": o.kind,
            }
            for o in scene.openings
        ]
    return out
