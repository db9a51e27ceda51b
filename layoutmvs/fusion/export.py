"""Export of a fused scene (``scene_layout.json``'s rooms): a Wavefront OBJ mesh, and XML-safe text.

The OBJ's object names are cut to one line of safe characters, whatever the names hold; :func:`xml_text`
escapes any string for the SVGs the project writes (the storey plan, the report's figures), so they are
always well-formed XML.
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from typing import Any, cast
from xml.sax.saxutils import escape

import numpy as np

__all__ = ["room_mesh", "scene_mesh_obj", "xml_text"]

# Characters XML 1.0 does not allow at all (not even escaped): C0 controls but tab / newline / return,
# lone surrogates, U+FFFE / U+FFFF.
_NOT_XML = re.compile("[^\t\n\r\u0020-\ud7ff\ue000-\ufffd\U00010000-\U0010ffff]")


def xml_text(x: Any) -> str:
    """``str(x)`` as XML character data: ``&``, ``<``, ``>`` and quotes escaped, characters XML cannot
    hold replaced by U+FFFD."""
    return escape(_NOT_XML.sub("\ufffd", str(x)), {'"': "&quot;", "'": "&apos;"})


def _obj_name(x: Any) -> str:
    """An OBJ object name: one line, no spaces or controls (they would end the name or the statement)."""
    return re.sub(r"[^A-Za-z0-9_.-]", "_", str(x))[:200] or "_"


def room_mesh(room: Mapping[str, Any]) -> tuple[np.ndarray, list[tuple[int, ...]]]:
    """The mesh of one fused room: ``(vertices (2N, 3), faces)``, the mesh ``scene_mesh_obj`` writes.

    Vertices ``0..N-1`` are the floor polygon at ``floor_z``, ``N..2N-1`` the same points at ``ceiling_z``;
    faces (0-based vertex indices) are the floor triangles (normal +z), the ceiling triangles (normal -z)
    and one quad per polygon edge, all wound so their normals point into the room.
    """
    import shapely
    from shapely.geometry import Polygon

    poly = np.asarray(room["floor_polygon"], dtype=np.float64)
    z0, z1 = float(room["floor_z"]), float(room["ceiling_z"])
    n = len(poly)
    verts = np.concatenate([np.c_[poly, np.full(n, z0)], np.c_[poly, np.full(n, z1)]])
    faces: list[tuple[int, ...]] = []
    index = {(round(float(x), 9), round(float(y), 9)): i for i, (x, y) in enumerate(poly)}
    tris = shapely.constrained_delaunay_triangles(Polygon(poly))
    for tri in getattr(tris, "geoms", []):
        pts = np.asarray(tri.exterior.coords)[:3]
        ids = [index.get((round(float(x), 9), round(float(y), 9))) for x, y in pts]
        if any(i is None for i in ids):
            continue
        a, b, c = cast("list[int]", ids)  # none is None (skipped above)
        (ux, uy), (vx, vy) = poly[b] - poly[a], poly[c] - poly[a]
        if ux * vy - uy * vx < 0:
            b, c = c, b
        faces.append((a, b, c))  # floor, normal +z (into the room)
        faces.append((n + a, n + c, n + b))  # ceiling, normal -z
    for i in range(n):
        j = (i + 1) % n
        # the polygon is counter-clockwise: the inside is to the left of edge i -> j
        faces.append((i, n + i, n + j, j))
    return verts, faces


def scene_mesh_obj(scene: Mapping[str, Any]) -> str:
    """Wavefront OBJ text of the fused rooms (:func:`room_mesh`): floor and ceiling (triangulated), one quad
    per polygon edge.

    Faces are wound so their normals point into the room (seen from inside, as a viewer should).
    """
    lines = ["# layoutmvs fused scene layout (metres, world frame, z up)"]
    base = 1
    for room in scene["rooms"]:
        verts, faces = room_mesh(room)
        lines.append(f"o {_obj_name(room['id'])}")
        for x, y, z in verts:
            lines.append(f"v {x:.6f} {y:.6f} {z:.6f}")
        for face in faces:
            lines.append("f " + " ".join(str(base + i) for i in face))
        base += len(verts)
    return "\n".join(lines) + "\n"
