"""A fused scene in 3D, CAD and map formats: GLB and PLY (trimesh), DXF (ezdxf), GeoJSON (shapely / json).

The engine behind ``layoutmvs export`` (docs/design.md, "Exporting a fused scene"). Every format holds the
rooms of ``scene_layout.json`` (the output of ``layoutmvs fuse``):

* **GLB** (binary glTF 2.0): one closed mesh per room (a node named after the room), faces wound so their
  normals point **out** of the room (a solid: ``volume = area x height``). glTF is y-up, so the world
  ``(x, y, z)`` is written as ``(x, z, -y)`` (a rotation: handedness, winding and volume are kept). The
  scene's ``extras`` hold ``written_by``, ``units``, the frame, each room's figures and the cameras.
* **PLY** (binary): the rooms' meshes in one (world frame, z up, outward normals), a face property
  ``room`` (the room's index) and face colours by surface (floor, walls, ceiling); header comments say
  the units, the frame and each room's name.
* **DXF** (R2010): a floor plan in the world's xy at each room's floor height: layer ``ROOMS`` (a closed
  polyline per room), ``WALLS`` (a line per wall: the room outline's edges), ``LABELS`` (each room's name,
  area and ceiling height; each wall's length along it) and ``NOTES`` (what the drawing is, its units).
  ``$INSUNITS`` is 6 (metres), or 0 (unitless) for a capture whose lengths are not metres.
* **GeoJSON** (RFC 7946 layout): a ``FeatureCollection`` of the rooms (``Polygon``, exterior
  counter-clockwise, properties ``kind``, ``name``, ``area``, ``perimeter``, ``floor_z``, ``ceiling_z``,
  ``ceiling_height``, ``views``, ``units``) and the cameras (``Point``). Coordinates are the
  reconstruction's **local metric frame** (world x, y), not WGS 84 longitude / latitude: nothing is
  georeferenced.

``units`` is ``"m"`` or, for a capture whose poses were not in metres (``import poses --units
camera-heights``), the scene's unit (e.g. ``"camera-heights"``): then no file claims metres (DXF unitless
with a note, GeoJSON / GLB / PLY say the unit). The scene's ``scene_layout.obj`` (:mod:`.export`) is wound
the other way: its normals point **into** the room (to be looked at from inside).

:func:`read_fused` reads a ``fuse`` output (or a ``reconstruct`` output, fused here with ``fuse``'s
defaults) with its cameras and units; :func:`export_data` gives what ``write_output_file`` writes.
"""

from __future__ import annotations

import importlib
import json
import os
import re
import struct
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np

from layoutmvs.formats.reconstruction_io import read_reconstruction, read_scene_layout
from layoutmvs.formats.record_types import Reconstruction, ReconstructionSummary
from layoutmvs.formats.scene import is_metric
from layoutmvs.text import CAMERA_HEIGHTS, SHORT_UNIT_LEGEND, area, length

from .export import room_mesh

__all__ = [
    "FORMATS",
    "WRITTEN_BY",
    "FusedScene",
    "require",
    "format_of",
    "read_fused",
    "scene_units",
    "room_solid",
    "room_figures",
    "RoomFigures",
    "WallFigure",
    "glb_bytes",
    "ply_bytes",
    "dxf_writer",
    "dxf_text",
    "geojson_text",
    "export_data",
    "written_by_export",
]

#: Line spacing of a DXF room label, in text heights.
DXF_LINE_SPACING = 1.6

#: The formats of ``layoutmvs export``.
FORMATS = ("glb", "ply", "dxf", "geojson", "ifc")
#: File suffixes that name a format (``--format`` may be left out).
SUFFIXES = {".glb": "glb", ".ply": "ply", ".dxf": "dxf", ".geojson": "geojson", ".json": "geojson", ".ifc": "ifc"}
#: The mark every exported file carries (``--overwrite`` replaces only such a file).
WRITTEN_BY = "layoutmvs export"
#: The module each format needs, and the optional extra that installs it.
NEEDS = {
    "glb": ("trimesh", "export"),
    "ply": ("trimesh", "export"),
    "dxf": ("ezdxf", "export"),
    "ifc": ("ifcopenshell", "ifc"),
}
#: Face colours (RGBA) of the PLY by surface: floor, ceiling, wall.
_COLOURS = np.array([[170, 150, 120, 255], [235, 235, 240, 255], [200, 205, 215, 255]], dtype=np.uint8)
_MAX_OWNED_BYTES = 256 * 1024 * 1024
_CONTROL = re.compile("[\x00-\x1f\x7f-\x9f\ud800-\udfff]")


def require(module: str, extra: str, what: str) -> ModuleType:
    """``import module``, or one ``ValueError`` naming the optional extra that installs it."""
    try:
        return importlib.import_module(module)
    except ImportError:
        raise ValueError(
            f"{what} needs the optional extra '{extra}' ({module} is not installed): pip install 'layoutmvs[{extra}]'"
        ) from None


def format_of(fmt: str | None, out: str | os.PathLike[str]) -> str:
    """The format to write: ``fmt``, else the one ``out``'s suffix names; ``ValueError`` when neither says
    one, when ``fmt`` is unknown, or when ``out``'s suffix names another format."""
    suffix = SUFFIXES.get(Path(out).suffix.lower())
    if fmt is None:
        if suffix is None:
            raise ValueError(f"--format: not given and --out {str(out)!r} names none; pass one of {', '.join(FORMATS)}")
        return suffix
    if fmt not in FORMATS:
        raise ValueError(f"--format: unknown format {fmt!r}; expected one of {', '.join(FORMATS)}")
    if suffix is not None and suffix != fmt:
        raise ValueError(f"--out {str(out)!r}: the suffix names {suffix}, not --format {fmt}")
    return fmt


# ----------------------------------------------------------------------------------------------- input


@dataclass(frozen=True)
class FusedScene:
    """A fused scene read from a folder (:func:`read_fused`).

    Attributes:
        recon: the folder's reconstruction (summary and per-view records).
        rooms: ``scene_layout.json``'s rooms (``id``, ``views``, ``floor_z``, ``ceiling_z``,
            ``floor_polygon``, ``walls``).
        units: ``"m"``, or the capture's unit when its lengths are not metres (e.g. ``"camera-heights"``).
        units_note: where ``units`` comes from.
        fused_here: the folder is a ``reconstruct`` output whose views were fused here (``fuse``'s defaults).
        name: the scene's name.
        scene_dir: the scene folder that was read for the units (``--scene``, or the one the summary names),
            if any: an input, as the fused folder, that no output may be written into.
        plan: the folder's storey plan (``plan.json``'s mapping, its ``units`` the scene's), if it has one:
            then DXF, GeoJSON, GLB and IFC export the plan (:mod:`.plan_export`, :mod:`.plan_ifc`).
    """

    recon: Reconstruction
    rooms: list[dict[str, Any]]
    units: str
    units_note: str
    fused_here: bool
    name: str
    scene_dir: str | None = None
    plan: dict[str, Any] | None = None

    @property
    def inputs(self) -> list[str]:
        """The folders this fused scene was read from (the fused folder, the scene folder): an output must not
        be, contain or lie inside any (:func:`layoutmvs.io.outdir.check_inputs`)."""
        return [str(self.recon.folder)] + ([self.scene_dir] if self.scene_dir else [])

    @property
    def cameras(self) -> dict[str, list[float]]:
        """Each reconstructed panorama's camera position ``[x, y, z]`` (world)."""
        return {v.pano_id: [float(c) for c in v.position] for v in self.recon.views}


def scene_units(summary: ReconstructionSummary, scene_dir: str | Path | None = None) -> tuple[str, str]:
    """``(units, note)`` of a reconstruction's lengths, from its scene folder's ``units`` (:attr:`Scene.units`).

    ``scene_dir`` must match the reconstruction (else ``ValueError``); without it the folder the summary
    names is read when it still exists and matches. Lengths are metres unless the scene says otherwise
    (``camera-heights``: the pose file's numbers were kept); with no scene to ask, metres (the note says so).
    """
    # lazy: keeps this module free of kornia, shapely, torch, tqdm until it is needed
    from layoutmvs.formats.folder import read_scene
    from layoutmvs.formats.reconstruction_io import check_scene_identity

    if scene_dir is not None:
        root = Path(scene_dir)
        if not (root / "scene.json").is_file():
            raise FileNotFoundError(f"--scene {str(root)!r}: not a scene folder (no scene.json)")
        scene = read_scene(root, load_images=False)
        check_scene_identity(summary, scene, f"--scene {str(root)!r}")
        how = f"scene {str(root)!r}"
    else:
        named = summary.scene
        if not isinstance(named, str) or not (Path(named) / "scene.json").is_file():
            return "m", "metres (assumed: no scene folder to say otherwise; pass --scene SCENE_DIR)"
        try:
            scene = read_scene(named, load_images=False)
            check_scene_identity(summary, scene, "reconstruction")
        except ValueError:
            return "m", f"metres (assumed: the scene the summary names, {named!r}, no longer matches; pass --scene)"
        how = f"scene {named!r}"
    unit = scene.units  # scene.json's one truth (version 1's metadata.units mapped by read_scene)
    if is_metric(unit):
        return "m", f"metres ({how})"
    return unit, f"{unit}, not metres ({how})"


def read_fused(folder: str | Path, scene_dir: str | Path | None = None, allow_unfused: bool = True) -> FusedScene:
    """The fused scene of ``folder``: a ``layoutmvs fuse`` output, or (``allow_unfused``) a ``reconstruct``
    output whose per-view layouts are fused here with ``fuse``'s defaults. Its units: :func:`scene_units`.

    Raises:
        FileNotFoundError, ValueError: not such a folder, or a file in it that breaks its format (one line).
    """
    # lazy: keeps this module free of kornia, shapely, torch, tqdm until it is needed
    from .fuse import fuse_records

    folder = Path(folder)
    if not folder.is_dir():
        raise FileNotFoundError(f"{str(folder)!r}: no such folder (expected the output of `layoutmvs fuse`)")
    if not (folder / "summary.json").is_file():
        raise ValueError(
            f"{str(folder)!r}: not a fused scene (no summary.json; expected the output of `layoutmvs fuse`)"
        )
    recon = read_reconstruction(folder)
    scene_layout = read_scene_layout(folder, set(recon.ids))
    fused_here = scene_layout is None
    if scene_layout is None:
        if not allow_unfused:
            raise ValueError(f"{str(folder)!r}: not a fused scene (no scene_layout.json); run `layoutmvs fuse` first")
        if not recon.views:
            raise ValueError(f"{str(folder)!r}: the reconstruction holds no panorama (all failed)")
        scene_layout = fuse_records(recon.views).scene
    if not scene_layout["rooms"]:
        raise ValueError(f"{str(folder)!r}: the fused scene holds no room")
    units, note = scene_units(recon.summary, scene_dir)
    said = scene_layout.get("units", "m")  # checked by read_scene_layout; a non-metric fused scene stays so
    if is_metric(units) and not is_metric(said):
        units, note = said, f"{said}, not metres (scene_layout.json)"
    name = recon.summary.scene_name or recon.summary.scene_identity.get("name") or folder.name
    named = recon.summary.scene
    found = scene_dir if scene_dir is not None else (named if isinstance(named, str) and Path(named).is_dir() else None)
    plan = None
    if not fused_here and (folder / "plan.json").is_file():
        plan = _read_plan(folder / "plan.json")
        plan["units"] = units  # the scene's, as the rooms'
    rooms = list(scene_layout["rooms"])
    return FusedScene(recon, rooms, units, note, fused_here, str(name), None if found is None else str(found), plan)


def _read_plan(path: Path) -> dict[str, Any]:
    """plan.json's mapping, checked by its one reader (:func:`layoutmvs.formats.plan.read_plan`)."""
    # lazy: keeps this module free of kornia, shapely, torch, tqdm until it is needed
    from layoutmvs.formats.plan import read_plan

    from .plan_geometry import plan_dict

    plan = read_plan(path)
    if plan is None:
        raise FileNotFoundError(f"plan.json: no file {str(path)!r}")
    return dict(plan_dict(plan))


# ----------------------------------------------------------------------------------------------- geometry


def _ccw_ring(polygon: Any) -> np.ndarray:
    """``(N, 2)`` the polygon counter-clockwise, without repeated consecutive corners (to 1e-9)."""
    from shapely.geometry import Polygon
    from shapely.geometry.polygon import orient

    pts = np.asarray(orient(Polygon(np.asarray(polygon, dtype=np.float64)), sign=1.0).exterior.coords)[:-1]
    keys = [(round(float(x), 9), round(float(y), 9)) for x, y in pts]
    keep = [i for i in range(len(pts)) if keys[i] != keys[i - 1]]
    return pts[keep]


def room_solid(room: Mapping[str, Any]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A room as a closed triangle mesh with outward normals: ``(vertices (2N, 3), triangles (M, 3), kinds (M,))``.

    The faces of :func:`.export.room_mesh` (floor and ceiling triangles, one quad per wall, wound inward),
    turned outward (floor normal -z, ceiling +z, walls away from the room) and the quads split in two.
    ``kinds``: 0 floor, 1 ceiling, 2 wall. Every edge is shared by exactly two triangles.

    Raises:
        ValueError: a floor polygon the triangulation does not cover (the mesh would not be closed).
    """
    from shapely.geometry import Polygon

    ring = _ccw_ring(room["floor_polygon"])
    verts, faces = room_mesh({**room, "floor_polygon": ring.tolist()})
    tris: list[tuple[int, int, int]] = []
    kinds: list[int] = []
    n = len(ring)
    for face in faces:
        if len(face) == 3:  # floor (all < n) or ceiling: reversed
            a, b, c = face
            tris.append((a, c, b))
            kinds.append(0 if a < n else 1)
        else:
            i, ni, nj, j = face
            tris += [(j, nj, ni), (j, ni, i)]
            kinds += [2, 2]
    tri = np.asarray(tris, dtype=np.int64)
    floor = tri[np.asarray(kinds) == 0]
    if len(floor):
        p = verts[floor][:, :, :2]
        u, v = p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]
        covered = 0.5 * np.abs(u[:, 0] * v[:, 1] - u[:, 1] * v[:, 0]).sum()
    else:
        covered = 0.0
    area = Polygon(ring).area
    if not abs(covered - area) <= 1e-6 * max(area, 1.0):
        raise ValueError(f"room {room.get('id')!r}: its floor polygon could not be triangulated into a closed mesh")
    return verts, tri, np.asarray(kinds, dtype=np.int64)


@dataclass(frozen=True)
class WallFigure:
    """One outline edge of a room: ``start`` and ``end`` ``(x, y)``, ``length``, in the scene's units."""

    start: tuple[float, float]
    end: tuple[float, float]
    length: float


@dataclass(frozen=True)
class RoomFigures:
    """A room's ``area``, ``perimeter``, ``floor_z``, ``ceiling_z``, ``ceiling_height`` and ``walls`` (per outline
    edge, counter-clockwise), in the scene's units."""

    area: float
    perimeter: float
    floor_z: float
    ceiling_z: float
    ceiling_height: float
    walls: tuple[WallFigure, ...]


def room_figures(room: Mapping[str, Any]) -> RoomFigures:
    """A room's :class:`RoomFigures` from its ``scene_layout.json`` entry."""
    from shapely.geometry import Polygon

    ring = _ccw_ring(room["floor_polygon"])
    nxt = np.roll(ring, -1, axis=0)
    lengths = np.linalg.norm(nxt - ring, axis=1)
    z0, z1 = float(room["floor_z"]), float(room["ceiling_z"])
    walls = tuple(
        WallFigure((float(ring[k][0]), float(ring[k][1])), (float(nxt[k][0]), float(nxt[k][1])), float(lengths[k]))
        for k in range(len(ring))
    )
    return RoomFigures(float(Polygon(ring).area), float(lengths.sum()), z0, z1, z1 - z0, walls)


def _unit_words(units: str) -> str:
    return "metres" if units == "m" else units.replace("-", " ")


def _length(x: float, units: str) -> str:
    return length(x, units, short=True)  # layoutmvs.text: the one length format ("1.58 ch" explained in NOTES)


def _room_meta(rooms: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """Per room its name, figures (:func:`room_figures` but the walls) and views."""
    out = []
    for room in rooms:
        f = room_figures(room)
        fig = {"area": f.area, "perimeter": f.perimeter, "floor_z": f.floor_z, "ceiling_z": f.ceiling_z}
        out.append(
            {"name": str(room["id"]), **fig, "ceiling_height": f.ceiling_height, "views": list(room.get("views", []))}
        )
    return out


# ----------------------------------------------------------------------------------------------- writers


def glb_bytes(
    rooms: Sequence[Mapping[str, Any]], units: str = "m", cameras: Mapping[str, Sequence[float]] | None = None
) -> bytes:
    """The rooms as a binary glTF (see the module docstring): one closed, outward mesh per room, y up."""
    trimesh = require("trimesh", "export", "GLB export")
    scene = trimesh.Scene()
    names: set[str] = set()
    for room in rooms:
        verts, tri, _ = room_solid(room)
        mesh = trimesh.Trimesh(verts[:, [0, 2, 1]] * [1.0, 1.0, -1.0], tri, process=False)
        name, k = str(room["id"]), 1
        while name in names:
            k += 1
            name = f"{room['id']} ({k})"
        names.add(name)
        scene.add_geometry(mesh, node_name=name, geom_name=name)
    scene.metadata.update(
        {
            "written_by": WRITTEN_BY,
            "units": units,
            "frame": "glTF, y up: (x, y, z) = (world x, world z, -world y)",
            "normals": "outward (closed solids)",
            "rooms": _room_meta(rooms),
            "cameras": {k: [float(c) for c in v] for k, v in (cameras or {}).items()},
        }
    )
    return bytes(scene.export(file_type="glb"))


def ply_bytes(rooms: Sequence[Mapping[str, Any]], units: str = "m") -> bytes:
    """The rooms as one binary PLY (see the module docstring): world frame, z up, outward normals."""
    trimesh = require("trimesh", "export", "PLY export")
    verts, tris, kinds, room_of, base = [], [], [], [], 0
    for r, room in enumerate(rooms):
        v, t, k = room_solid(room)
        verts.append(v)
        tris.append(t + base)
        kinds.append(k)
        room_of.append(np.full(len(t), r, dtype=np.int32))
        base += len(v)
    mesh = trimesh.Trimesh(np.concatenate(verts), np.concatenate(tris), process=False)
    mesh.visual.face_colors = _COLOURS[np.concatenate(kinds)]
    mesh.face_attributes["room"] = np.concatenate(room_of)
    data = bytes(mesh.export(file_type="ply", encoding="binary"))
    comments = [
        f"written_by {WRITTEN_BY}",
        f"units {units}",
        "frame world (z up); normals outward (closed solids); face property room: the index below (JSON name)",
        *(f"room {r} {json.dumps(str(room['id']))}" for r, room in enumerate(rooms)),  # ASCII, one line
    ]
    head_end = data.index(b"\nend_header\n")
    header = data[:head_end].decode("ascii").split("\n")
    at = 2  # after "ply" and "format ..."
    header[at:at] = [f"comment {c}" for c in comments]
    return "\n".join(header).encode("ascii") + data[head_end:]


def dxf_text(text: str) -> str:
    """One line of DXF TEXT that shows ``text`` as it is: controls dropped, ``%`` escaped (``%%%``)."""
    return " ".join(_CONTROL.sub(" ", str(text)).split())[:250].replace("%", "%%%") or "_"


def dxf_writer(rooms: Sequence[Mapping[str, Any]], units: str = "m", name: str = "") -> Callable[[Path], None]:
    """``write(path)`` that saves the rooms' floor plan as DXF R2010 (see the module docstring)."""
    ezdxf = require("ezdxf", "export", "DXF export")
    from ezdxf.enums import TextEntityAlignment
    from shapely.geometry import Polygon
    from shapely.ops import polylabel

    doc = ezdxf.new("R2010")
    doc.header["$INSUNITS"] = 6 if units == "m" else 0  # 6 metres, 0 unitless
    doc.header["$MEASUREMENT"] = 1  # metric
    doc.header.custom_vars.append("written_by", WRITTEN_BY)
    doc.header.custom_vars.append("units", units)
    for layer, colour in (("ROOMS", 5), ("WALLS", 1), ("LABELS", 7), ("NOTES", 8)):
        doc.layers.add(layer, color=colour)
    msp = doc.modelspace()
    lo = np.min([np.min(np.asarray(r["floor_polygon"], dtype=np.float64), axis=0) for r in rooms], axis=0)
    hi = np.max([np.max(np.asarray(r["floor_polygon"], dtype=np.float64), axis=0) for r in rooms], axis=0)
    size = float(np.clip(0.02 * np.linalg.norm(hi - lo), 0.05, 0.3))
    for room in rooms:
        fig = room_figures(room)
        ring = _ccw_ring(room["floor_polygon"])
        z = fig.floor_z
        msp.add_lwpolyline(ring.tolist(), close=True, dxfattribs={"layer": "ROOMS", "elevation": z})
        for wall in fig.walls:
            (x0, y0), (x1, y1) = wall.start, wall.end
            msp.add_line((x0, y0, z), (x1, y1, z), dxfattribs={"layer": "WALLS"})
            angle = float(np.degrees(np.arctan2(y1 - y0, x1 - x0)))
            inward = np.array([-(y1 - y0), x1 - x0]) / max(wall.length, 1e-12)  # left of a ccw edge
            mid = (np.array([x0, y0]) + [x1, y1]) / 2 + inward * size
            upright = angle - 180.0 if angle > 90.0 else angle + 180.0 if angle <= -90.0 else angle  # readable
            text = msp.add_text(
                dxf_text(_length(wall.length, units)),
                height=size * 0.8,
                rotation=upright,
                dxfattribs={"layer": "LABELS"},
            )
            text.set_placement((float(mid[0]), float(mid[1]), z), align=TextEntityAlignment.MIDDLE_CENTER)
        at = polylabel(Polygon(ring), tolerance=size / 4)
        figures = f"{area(fig.area, units, short=True)}, ceiling {length(fig.ceiling_height, units, short=True)}"
        lines = [str(room["id"]), figures]
        for k, line in enumerate(lines):
            t = msp.add_text(dxf_text(line), height=size * (1.2 if k == 0 else 0.8), dxfattribs={"layer": "LABELS"})
            t.set_placement((at.x, at.y - k * size * DXF_LINE_SPACING, z), align=TextEntityAlignment.MIDDLE_CENTER)
    note = f"layoutmvs fused floor plan{' of ' + name if name else ''}: world frame, lengths in {_unit_words(units)}"
    if units != "m":
        note += " (not metres: the drawing is unitless)"
    if units == CAMERA_HEIGHTS:
        note += f"; {SHORT_UNIT_LEGEND}"
    msp.add_text(dxf_text(note), height=size, dxfattribs={"layer": "NOTES"}).set_placement(
        (float(lo[0]), float(lo[1]) - 3 * size), align=TextEntityAlignment.LEFT
    )

    def write(path: Path) -> None:
        doc.saveas(path)

    return write


def geojson_text(
    rooms: Sequence[Mapping[str, Any]],
    units: str = "m",
    cameras: Mapping[str, Sequence[float]] | None = None,
    name: str = "",
) -> str:
    """The rooms (Polygons) and cameras (Points) as a GeoJSON FeatureCollection in the local metric frame."""
    from shapely.geometry import Polygon, mapping

    features = []
    for room, meta in zip(rooms, _room_meta(rooms), strict=True):
        props = {**meta, "kind": "room", "units": units}
        geom = mapping(Polygon(_ccw_ring(room["floor_polygon"])))
        features.append({"type": "Feature", "id": str(room["id"]), "geometry": geom, "properties": props})
    return feature_collection(name, units, features, cameras)


def feature_collection(
    name: str, units: str, features: list[dict[str, Any]], cameras: Mapping[str, Sequence[float]] | None
) -> str:
    """GeoJSON text of ``features`` plus one point feature per camera (``z`` in its properties), in the
    reconstruction's local frame (the one GeoJSON writer of the rooms' and the plan's exports)."""
    from shapely.geometry import Point, mapping

    features = list(features)
    for pid, pos in (cameras or {}).items():
        props: dict[str, Any] = {"kind": "camera", "name": str(pid), "units": units}
        if len(pos) > 2:
            props["z"] = float(pos[2])
        geom = mapping(Point(float(pos[0]), float(pos[1])))
        features.append({"type": "Feature", "id": f"camera:{pid}", "geometry": geom, "properties": props})
    data = {
        "type": "FeatureCollection",
        "name": str(name),
        "written_by": WRITTEN_BY,
        "frame": "local: the reconstruction's world frame (x, y), not WGS 84 longitude / latitude",
        "units": units,
        "features": features,
    }
    return json.dumps(data, indent=1, allow_nan=False, ensure_ascii=False) + "\n"


def export_data(fused: FusedScene, fmt: str) -> bytes | str | Callable[[Path], None]:
    """What ``io.outdir.write_output_file`` writes for ``fmt`` (bytes, text or a writer): the storey plan when
    the folder has one (but PLY: the rooms), else the rooms; IFC needs the plan."""
    if fused.plan is not None and fmt in ("dxf", "geojson", "glb", "ifc"):
        from . import plan_export, plan_ifc

        if fmt == "dxf":
            return plan_export.plan_dxf_writer(fused.plan, fused.name)
        if fmt == "geojson":
            return plan_export.plan_geojson_text(fused.plan, fused.cameras, fused.name)
        if fmt == "glb":
            return plan_export.plan_glb_bytes(fused.plan, fused.cameras)
        return plan_ifc.plan_ifc_writer(fused.plan, fused.name)
    if fmt == "ifc":
        raise ValueError("--format ifc: the fused folder holds no storey plan (plan.json); run `layoutmvs fuse` again")
    if fmt == "glb":
        return glb_bytes(fused.rooms, fused.units, fused.cameras)
    if fmt == "ply":
        return ply_bytes(fused.rooms, fused.units)
    if fmt == "dxf":
        return dxf_writer(fused.rooms, fused.units, fused.name)
    if fmt == "geojson":
        return geojson_text(fused.rooms, fused.units, fused.cameras, fused.name)
    raise ValueError(f"--format: unknown format {fmt!r}; expected one of {', '.join(FORMATS)}")


# ----------------------------------------------------------------------------------------------- ownership


def written_by_export(path: str | Path) -> bool:
    """Whether ``path`` is a plain file ``layoutmvs export`` wrote, in any of its formats (never raises on a
    file it cannot read: ``False``)."""
    p = Path(path)
    try:
        if p.is_symlink() or not p.is_file() or p.stat().st_size > _MAX_OWNED_BYTES:
            return False
        with open(p, "rb") as f:
            head = f.read(1 << 16)
        if head[:4] == b"glTF" and len(head) >= 20:
            n = struct.unpack("<I", head[12:16])[0]
            with open(p, "rb") as f:
                f.seek(20)
                meta = json.loads(f.read(n).decode("utf-8"))
            return any(s.get("extras", {}).get("written_by") == WRITTEN_BY for s in meta.get("scenes", []))
        if head[:4] == b"ply\n":
            header = head.split(b"\nend_header\n", 1)[0]
            return f"comment written_by {WRITTEN_BY}".encode() in header.split(b"\n")
        if head.lstrip()[:1] == b"{":
            data = json.loads(p.read_text(encoding="utf-8"))
            return isinstance(data, dict) and data.get("written_by") == WRITTEN_BY
        if head.startswith(b"ISO-10303-21;"):
            return f"'{WRITTEN_BY}'".encode() in head.split(b"ENDSEC;", 1)[0]
        if b"SECTION" in head and b"HEADER" in head:
            ezdxf = importlib.import_module("ezdxf")
            return bool(ezdxf.readfile(p).header.custom_vars.get("written_by") == WRITTEN_BY)
    except Exception:  # not ours, whatever went wrong reading it
        return False
    return False
