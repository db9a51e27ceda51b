"""The storey plan (``fused/plan.json``) as DXF, GeoJSON and GLB: what ``layoutmvs export`` writes when the
fused folder holds a plan (docs/design.md "Exporting a fused scene"); IFC is :mod:`.plan_ifc`.

* **DXF** (R2010, ezdxf): layer ``WALLS`` (per wall band piece, openings cut, a closed LWPOLYLINE outline and a
  SOLID HATCH), ``OPENINGS`` (per opening a LINE across the gap on the wall's centre line; a door adds its leaf
  LINE and its swing ARC), ``ROOMS`` (a closed LWPOLYLINE per room at its floor height, its name and area as
  TEXT at its pole of inaccessibility), ``DIMENSIONS`` (an aligned DIMENSION per outer wall, outside the
  storey, measuring its centre line; rendered) and ``NOTES``.
* **GeoJSON**: ``kind`` ``room`` (Polygon; ``id``, ``name``, ``area``, ``perimeter``, ``floor_z``,
  ``ceiling_z``, ``ceiling_height``, ``views``), ``wall`` (the band, a Polygon / MultiPolygon without its
  openings cut; ``rooms``, ``thickness``, ``thickness_source``, ``length``), ``opening`` (a LineString across
  the gap; ``wall``, ``rooms``, ``width``, ``opening_kind``, ``views``) and ``camera`` (Point) features.
* **GLB**: per wall a closed mesh of its band pieces from the floor to the ceiling with its openings cut (a
  door up to :data:`.plan_geometry.DOOR_HEIGHT`, a lintel above it; a passage the full height), per room its
  floor (the polygon at ``floor_z``); y up, ``(x, y, z) -> (x, z, -y)``, as the rooms' GLB.

Every writer is deterministic: the same plan gives the same bytes.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from layoutmvs.text import CAMERA_HEIGHTS, SHORT_UNIT_LEGEND, area

from .formats import WRITTEN_BY, dxf_text, feature_collection, require, room_solid
from .plan_geometry import DOOR_HEIGHT, opening_frame, plan_dict, polygons, wall_bands

__all__ = ["wall_heights", "wall_pieces", "plan_dxf_writer", "plan_geojson_text", "plan_glb_bytes"]


def wall_heights(plan: Mapping[str, Any], rooms: Sequence[str]) -> tuple[float, float]:
    by = {str(r["id"]): r for r in plan["rooms"]}
    rs = [by[r] for r in rooms if r in by] or list(plan["rooms"])
    return min(float(r["floor_z"]) for r in rs), max(float(r["ceiling_z"]) for r in rs)


def wall_pieces(plan: Any) -> list[dict[str, Any]]:
    """Per wall ``{"wall", "z0", "z1", "full": [polygons], "lintels": [(polygon, z_from)], "band"}``: the band
    (:func:`.plan_geometry.wall_bands`) with its openings cut, full height, and above each door its lintel."""
    from shapely.ops import unary_union

    plan = plan_dict(plan)
    bands = wall_bands(plan)
    walls = {str(w["id"]): w for w in plan["walls"]}
    out = []
    for w in plan["walls"]:
        wid = str(w["id"])
        band = bands[wid]
        z0, z1 = wall_heights(plan, [str(r) for r in w.get("rooms", [])])
        frames = [opening_frame(o, walls) for o in plan.get("openings", []) if str(o["wall"]) == wid]
        cuts = unary_union([f.cut for f in frames]) if frames else None
        full = polygons(band.difference(cuts)) if cuts is not None else polygons(band)
        lintels = []
        for f in frames:
            if f.kind == "door" and z0 + DOOR_HEIGHT < z1:
                lintels += [(p, z0 + DOOR_HEIGHT) for p in polygons(band.intersection(f.cut)) if p.area > 1e-9]
        out.append(
            {
                "wall": wid,
                "z0": z0,
                "z1": z1,
                "full": [p for p in full if p.area > 1e-9],
                "lintels": lintels,
                "band": band,
            }
        )
    return out


def _outer_dims(plan: Mapping[str, Any]) -> list[tuple[np.ndarray, np.ndarray, np.ndarray, float]]:
    """Per outer wall ``(start, end, outward unit normal, thickness)``."""
    from shapely.geometry import Point, Polygon

    rooms = {str(r["id"]): Polygon(r["polygon"]) for r in plan["rooms"]}
    out = []
    for w in plan["walls"]:
        rs = [str(r) for r in w.get("rooms", [])]
        a, b = (np.asarray(p, dtype=np.float64) for p in w["line"])
        if len(rs) != 1 or rs[0] not in rooms or np.linalg.norm(b - a) < 1e-9:
            continue
        u = (b - a) / np.linalg.norm(b - a)
        n = np.array([-u[1], u[0]])
        t = float(w["thickness"])
        probe = (a + b) / 2 + n * (t / 2 + 0.05)
        out.append((a, b, -n if rooms[rs[0]].contains(Point(*probe)) else n, t))
    return out


def plan_dxf_writer(plan: Any, name: str = "") -> Callable[[Path], None]:
    """``write(path)`` that saves the storey plan as DXF R2010 (see the module docstring)."""
    ezdxf = require("ezdxf", "export", "DXF export")
    from ezdxf.enums import TextEntityAlignment
    from shapely.geometry import Polygon
    from shapely.ops import polylabel

    plan = plan_dict(plan)
    units = str(plan.get("units", "m"))
    doc = ezdxf.new("R2010", setup=True)
    doc.ezdxf_metadata()["CREATED_BY_EZDXF"] = f"ezdxf {ezdxf.__version__}"  # no creation time: deterministic
    doc.header["$INSUNITS"] = 6 if units == "m" else 0
    doc.header["$MEASUREMENT"] = 1
    doc.header.custom_vars.append("written_by", WRITTEN_BY)
    doc.header.custom_vars.append("units", units)
    for layer, colour in (("WALLS", 7), ("OPENINGS", 3), ("ROOMS", 5), ("DIMENSIONS", 1), ("NOTES", 8)):
        doc.layers.add(layer, color=colour)
    msp = doc.modelspace()
    pts = np.asarray([p for r in plan["rooms"] for p in r["polygon"]], dtype=np.float64)
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    size = float(np.clip(0.015 * np.linalg.norm(hi - lo), 0.08, 0.3))
    for piece in wall_pieces(plan):
        for poly in piece["full"]:
            ring = [tuple(map(float, p)) for p in poly.exterior.coords[:-1]]
            msp.add_lwpolyline(ring, close=True, dxfattribs={"layer": "WALLS"})
            hatch = msp.add_hatch(color=7, dxfattribs={"layer": "WALLS"})
            hatch.paths.add_polyline_path(ring, is_closed=True)
    walls = {str(w["id"]): w for w in plan["walls"]}
    rooms = {str(r["id"]): Polygon(r["polygon"]) for r in plan["rooms"]}
    for o in plan.get("openings", []):
        if str(o["wall"]) not in walls:
            continue
        f = opening_frame(o, walls)
        msp.add_line(f.corner(-f.width / 2, 0), f.corner(f.width / 2, 0), dxfattribs={"layer": "OPENINGS"})
        if f.kind == "door":
            from shapely.geometry import Point

            into = rooms.get(str((o.get("rooms") or [""])[0]))
            side = 1.0 if into is None or into.contains(Point(f.corner(0, f.thickness))) else -1.0
            hinge = f.corner(-f.width / 2, side * f.thickness / 2)
            leaf = f.corner(-f.width / 2, side * (f.thickness / 2 + f.width))
            msp.add_line(hinge, leaf, dxfattribs={"layer": "OPENINGS"})
            a_u = math.degrees(math.atan2(f.u[1], f.u[0]))
            a_n = math.degrees(math.atan2(side * f.n[1], side * f.n[0]))
            start, end = (a_u, a_n) if (a_n - a_u) % 360 < 180 else (a_n, a_u)
            msp.add_arc(hinge, f.width, start, end, dxfattribs={"layer": "OPENINGS"})
    for room in plan["rooms"]:
        poly = rooms[str(room["id"])]
        z = float(room["floor_z"])
        msp.add_lwpolyline(
            [tuple(map(float, p)) for p in room["polygon"]], close=True, dxfattribs={"layer": "ROOMS", "elevation": z}
        )
        at = polylabel(poly, tolerance=size / 4)
        lines = [str(room.get("name") or room["id"]), area(room.get("area", poly.area), units, short=True)]
        for k, line in enumerate(lines):
            t = msp.add_text(dxf_text(line), height=size * (1.2 if k == 0 else 0.9), dxfattribs={"layer": "ROOMS"})
            t.set_placement((at.x, at.y - k * size * 1.8, z), align=TextEntityAlignment.MIDDLE_CENTER)
    style = "EZDXF"
    for a, b, n, t in _outer_dims(plan):
        u = (b - a) / np.linalg.norm(b - a)
        left = np.array([-u[1], u[0]])
        dist = (t / 2 + 4 * size) * (1.0 if float(np.dot(left, n)) > 0 else -1.0)
        dim = msp.add_aligned_dim(
            p1=tuple(map(float, a)),
            p2=tuple(map(float, b)),
            distance=dist,
            dimstyle=style,
            override={"dimtxt": size, "dimasz": size * 0.8, "dimdec": 2, "dimexo": t / 2 + size * 0.3},
            dxfattribs={"layer": "DIMENSIONS"},
        )
        dim.render()
    note = f"layoutmvs storey plan{' of ' + name if name else ''}: world frame, lengths in "
    note += "metres" if units == "m" else f"{units.replace('-', ' ')} (not metres: the drawing is unitless)"
    if units == CAMERA_HEIGHTS:
        note += f"; {SHORT_UNIT_LEGEND}"
    msp.add_text(dxf_text(note), height=size, dxfattribs={"layer": "NOTES"}).set_placement(
        (float(lo[0]), float(lo[1]) - 8 * size), align=TextEntityAlignment.LEFT
    )

    def write(path: Path) -> None:
        fixed = ezdxf.options.write_fixed_meta_data_for_testing
        ezdxf.options.write_fixed_meta_data_for_testing = True  # no time stamps or random GUIDs: deterministic
        try:
            doc.saveas(path)
        finally:
            ezdxf.options.write_fixed_meta_data_for_testing = fixed

    return write


def plan_geojson_text(plan: Any, cameras: Mapping[str, Sequence[float]] | None = None, name: str = "") -> str:
    """The storey plan as a GeoJSON FeatureCollection in the local metric frame (see the module docstring)."""
    from shapely.geometry import LineString, Polygon, mapping
    from shapely.geometry.polygon import orient

    plan = plan_dict(plan)
    units = str(plan.get("units", "m"))
    features = []
    for r in plan["rooms"]:
        poly = orient(Polygon(r["polygon"]), sign=1.0)
        props = {k: r.get(k) for k in ("name", "area", "perimeter", "floor_z", "ceiling_z", "ceiling_height")}
        props.update({"kind": "room", "id": str(r["id"]), "views": list(r.get("views", [])), "units": units})
        features.append({"type": "Feature", "id": str(r["id"]), "geometry": mapping(poly), "properties": props})
    bands = wall_bands(plan)
    walls = {str(w["id"]): w for w in plan["walls"]}
    for w in plan["walls"]:
        band = bands[str(w["id"])]
        geom = mapping(orient(band, sign=1.0)) if band.geom_type == "Polygon" else mapping(band)
        line = np.asarray(w["line"], dtype=np.float64)
        props = {
            "kind": "wall",
            "id": str(w["id"]),
            "rooms": [str(x) for x in w.get("rooms", [])],
            "thickness": float(w["thickness"]),
            "thickness_source": w.get("thickness_source"),
            "length": float(np.linalg.norm(line[1] - line[0])),
            "line": line.tolist(),
            "units": units,
        }
        features.append({"type": "Feature", "id": str(w["id"]), "geometry": geom, "properties": props})
    for o in plan.get("openings", []):
        if str(o["wall"]) not in walls:
            continue
        f = opening_frame(o, walls)
        geom = mapping(LineString([f.corner(-f.width / 2, 0), f.corner(f.width / 2, 0)]))
        props = {
            "kind": "opening",
            "id": str(o["id"]),
            "opening_kind": str(o["kind"]),
            "wall": str(o["wall"]),
            "rooms": [str(x) for x in o.get("rooms", [])],
            "width": float(o["width"]),
            "views": list(o.get("views", [])),
            "units": units,
        }
        features.append({"type": "Feature", "id": str(o["id"]), "geometry": geom, "properties": props})
    return feature_collection(name, units, features, cameras)


def _prism(poly: Any, z0: float, z1: float) -> tuple[np.ndarray, np.ndarray]:
    verts, tri, _ = room_solid(
        {"id": "wall", "floor_polygon": list(poly.exterior.coords)[:-1], "floor_z": z0, "ceiling_z": z1}
    )
    return verts, tri


def plan_glb_bytes(plan: Any, cameras: Mapping[str, Sequence[float]] | None = None) -> bytes:
    """The storey plan as a binary glTF (see the module docstring): walls as closed solids, floors per room."""
    trimesh = require("trimesh", "export", "GLB export")
    from shapely.geometry import Polygon

    plan = plan_dict(plan)
    units = str(plan.get("units", "m"))
    scene = trimesh.Scene()

    def add(verts: np.ndarray, tri: np.ndarray, node: str) -> None:
        mesh = trimesh.Trimesh(verts[:, [0, 2, 1]] * [1.0, 1.0, -1.0], tri, process=False)
        scene.add_geometry(mesh, node_name=node, geom_name=node)

    for piece in wall_pieces(plan):
        parts = [_prism(p, piece["z0"], piece["z1"]) for p in piece["full"]]
        parts += [_prism(p, z, piece["z1"]) for p, z in piece["lintels"]]
        if not parts:
            continue
        base, vs, ts = 0, [], []
        for v, t in parts:
            vs.append(v)
            ts.append(t + base)
            base += len(v)
        add(np.concatenate(vs), np.concatenate(ts), f"wall {piece['wall']}")
    for r in plan["rooms"]:
        v, t, kinds = room_solid(
            {"id": r["id"], "floor_polygon": r["polygon"], "floor_z": r["floor_z"], "ceiling_z": r["ceiling_z"]}
        )
        floor = t[kinds == 0][:, [0, 2, 1]]  # the floor seen from above (normal +z)
        add(v, floor, f"floor {r['id']}")
    rooms_meta = [
        {k: r.get(k) for k in ("id", "name", "area", "perimeter", "floor_z", "ceiling_z", "ceiling_height", "views")}
        for r in plan["rooms"]
    ]
    scene.metadata.update(
        {
            "written_by": WRITTEN_BY,
            "units": units,
            "frame": "glTF, y up: (x, y, z) = (world x, world z, -world y)",
            "normals": "outward (walls are closed solids); floors face up",
            "door_height": DOOR_HEIGHT,
            "rooms": rooms_meta,
            "walls": [
                {"id": str(w["id"]), "rooms": list(w.get("rooms", [])), "thickness": float(w["thickness"])}
                for w in plan["walls"]
            ],
            "openings": [
                {k: o.get(k) for k in ("id", "wall", "rooms", "kind", "width", "center")}
                for o in plan.get("openings", [])
            ],
            "cameras": {k: [float(c) for c in v] for k, v in (cameras or {}).items()},
            "storey_area": float(sum(Polygon(r["polygon"]).area for r in plan["rooms"])),
        }
    )
    return bytes(scene.export(file_type="glb"))
