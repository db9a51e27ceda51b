"""``layoutmvs.fusion.formats``: closed outward room solids, and GLB / PLY / DXF / GeoJSON read back by the
libraries that read them (trimesh, ezdxf, json + shapely).

The expected figures are computed here independently: areas by the shoelace formula, inside / outside by
matplotlib's point-in-polygon, the glTF axes by hand.
"""

from __future__ import annotations

import io
import json
import os
import sys
from pathlib import Path

import ezdxf
import numpy as np
import pytest
import trimesh
from ezdxf.tools.text import plain_text
from matplotlib.path import Path as MplPath
from shapely.geometry import Polygon, shape
from support import shoelace_area

from layoutmvs.fusion.formats import (
    WRITTEN_BY,
    dxf_writer,
    format_of,
    geojson_text,
    glb_bytes,
    ply_bytes,
    room_figures,
    room_solid,
    written_by_export,
)

ELL = [[0.0, 0.0], [5.0, 0.0], [5.0, 2.0], [2.0, 2.0], [2.0, 4.0], [0.0, 4.0]]  # 14 m2, counter-clockwise
BOX_CW = [[10.0, 0.0], [10.0, 3.0], [13.0, 3.0], [13.0, 0.0]]  # 9 m2, clockwise on purpose
ROOMS = [
    {"id": "room0", "views": ["p0", "p1"], "floor_z": -1.5, "ceiling_z": 1.1, "floor_polygon": ELL, "walls": []},
    {"id": "kitchen %%d\n<b>", "views": ["p2"], "floor_z": 0.2, "ceiling_z": 2.6, "floor_polygon": BOX_CW, "walls": []},
]
CAMERAS = {"p0": [1.0, 1.0, 0.0], "p1": [1.0, 3.0, 0.1], "p2": [11.0, 1.0, 1.7]}


def _volume(room) -> float:
    return shoelace_area(room["floor_polygon"]) * (room["ceiling_z"] - room["floor_z"])


def _inside(room, pts: np.ndarray) -> np.ndarray:
    path = MplPath(np.asarray(room["floor_polygon"], dtype=np.float64))
    in_xy = path.contains_points(pts[:, :2])
    return in_xy & (pts[:, 2] > room["floor_z"]) & (pts[:, 2] < room["ceiling_z"])


# ----------------------------------------------------------------------------------------------- the solid


@pytest.mark.parametrize("room", ROOMS, ids=["ell", "clockwise-box"])
def test_room_solid_is_closed_with_outward_normals(room) -> None:
    verts, tri, kinds = room_solid(room)
    mesh = trimesh.Trimesh(verts, tri, process=False)
    assert mesh.is_watertight and mesh.is_winding_consistent
    assert mesh.volume == pytest.approx(_volume(room), rel=1e-9)  # signed: positive only when wound outward
    # every face's normal points out: a step along it leaves the room, a step against it enters it
    a, b, c = verts[tri[:, 0]], verts[tri[:, 1]], verts[tri[:, 2]]
    n = np.cross(b - a, c - a)
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    centre = (a + b + c) / 3
    assert not _inside(room, centre + 1e-4 * n).any()
    assert _inside(room, centre - 1e-4 * n).all()
    # floor faces look down, ceiling faces up, walls sideways
    assert np.allclose(n[kinds == 0], [0, 0, -1]) and np.allclose(n[kinds == 1], [0, 0, 1])
    assert np.allclose(n[kinds == 2][:, 2], 0)


def test_a_repeated_corner_still_gives_a_closed_solid() -> None:
    room = {**ROOMS[0], "floor_polygon": [ELL[0], ELL[1], ELL[1], *ELL[2:]]}
    verts, tri, _ = room_solid(room)
    mesh = trimesh.Trimesh(verts, tri, process=False)
    assert mesh.is_watertight and mesh.volume == pytest.approx(_volume(ROOMS[0]), rel=1e-9)


def test_room_figures() -> None:
    fig = room_figures(ROOMS[1])
    assert fig.area == pytest.approx(9.0) and fig.perimeter == pytest.approx(12.0)
    assert fig.ceiling_height == pytest.approx(2.4)
    assert sorted(round(w.length, 9) for w in fig.walls) == [3.0] * 4
    ell = room_figures(ROOMS[0])
    assert [round(w.length, 9) for w in ell.walls] == [5.0, 2.0, 3.0, 2.0, 2.0, 4.0]
    # each wall runs from its start to its end, the next wall's start (a closed outline)
    for a, b in zip(ell.walls, ell.walls[1:] + ell.walls[:1], strict=True):
        assert a.end == b.start and a.length == pytest.approx(float(np.hypot(*np.subtract(a.end, a.start))))


# ----------------------------------------------------------------------------------------------- formats


def test_glb_reads_back_in_trimesh_as_closed_rooms_in_gltf_axes(tmp_path: Path) -> None:
    path = tmp_path / "a.glb"
    path.write_bytes(glb_bytes(ROOMS, "m", CAMERAS))
    scene = trimesh.load(path)
    assert set(scene.geometry) == {r["id"] for r in ROOMS}
    for room in ROOMS:
        mesh = scene.geometry[room["id"]]
        assert mesh.is_watertight and mesh.is_winding_consistent
        assert mesh.volume == pytest.approx(_volume(room), rel=1e-5)  # float32 vertices
        # glTF is y up: (x, y, z) = (world x, world z, -world y)
        world = np.c_[mesh.vertices[:, 0], -mesh.vertices[:, 2], mesh.vertices[:, 1]]
        floor = {tuple(np.round(p[:2], 4)) for p in world if abs(p[2] - room["floor_z"]) < 1e-5}
        assert floor == {tuple(np.round(p, 4)) for p in np.asarray(room["floor_polygon"])}
        assert world[:, 2].max() == pytest.approx(room["ceiling_z"], abs=1e-5)
    meta = scene.metadata
    assert meta["written_by"] == WRITTEN_BY and meta["units"] == "m"
    assert [r["area"] for r in meta["rooms"]] == pytest.approx([14.0, 9.0])
    assert meta["cameras"]["p2"] == [11.0, 1.0, 1.7]


def test_ply_reads_back_in_trimesh_one_closed_body_per_room(tmp_path: Path) -> None:
    path = tmp_path / "a.ply"
    path.write_bytes(ply_bytes(ROOMS, "camera-heights"))
    mesh = trimesh.load(path, process=False)
    assert mesh.is_watertight and mesh.is_winding_consistent
    assert mesh.volume == pytest.approx(sum(_volume(r) for r in ROOMS), rel=1e-5)
    room_of = mesh.metadata["_ply_raw"]["face"]["data"]["room"]
    for r, room in enumerate(ROOMS):
        part = trimesh.Trimesh(mesh.vertices, mesh.faces[room_of == r], process=True)
        assert part.is_watertight and part.volume == pytest.approx(_volume(room), rel=1e-5)
    header = path.read_bytes().split(b"end_header")[0].decode("ascii").splitlines()
    assert f"comment written_by {WRITTEN_BY}" in header and "comment units camera-heights" in header
    names = [json.loads(line.split(" ", 3)[3]) for line in header if line.startswith("comment room ")]
    assert names == [r["id"] for r in ROOMS]  # the odd name comes back whole (JSON in an ASCII comment)


def test_dxf_reads_back_in_ezdxf_with_layers_lengths_and_names(tmp_path: Path) -> None:
    path = tmp_path / "a.dxf"
    dxf_writer(ROOMS, "m", "flat")(path)
    doc = ezdxf.readfile(path)
    assert doc.header["$INSUNITS"] == 6 and doc.header.custom_vars.get("written_by") == WRITTEN_BY
    assert {"ROOMS", "WALLS", "LABELS", "NOTES"} <= {layer.dxf.name for layer in doc.layers}
    msp = doc.modelspace()
    outlines = msp.query("LWPOLYLINE[layer=='ROOMS']")
    assert len(outlines) == 2
    for pl, room in zip(outlines, ROOMS, strict=True):
        pts = [tuple(p) for p in pl.get_points("xy")]
        assert pl.closed and pl.dxf.elevation == pytest.approx(room["floor_z"])
        assert Polygon(pts).symmetric_difference(Polygon(room["floor_polygon"])).area < 1e-9
    walls = msp.query("LINE[layer=='WALLS']")
    lengths = sorted(round(float(np.linalg.norm(np.subtract(w.dxf.end, w.dxf.start))), 6) for w in walls)
    assert lengths == sorted([5.0, 2.0, 3.0, 2.0, 2.0, 4.0] + [3.0] * 4)
    labels = [plain_text(t.dxf.text) for t in msp.query("TEXT[layer=='LABELS']")]
    assert "room0" in labels and "kitchen %%d <b>" in labels  # the name as written, control removed
    assert "14.00 m\u00b2, ceiling 2.60 m" in labels
    assert labels.count("2.00 m") == 3 and labels.count("3.00 m") == 5 and labels.count("5.00 m") == 1
    notes = [plain_text(t.dxf.text) for t in msp.query("TEXT[layer=='NOTES']")]
    assert notes and "metres" in notes[0]


def test_dxf_of_a_capture_in_camera_heights_claims_no_unit(tmp_path: Path) -> None:
    path = tmp_path / "a.dxf"
    dxf_writer(ROOMS, "camera-heights")(path)
    doc = ezdxf.readfile(path)
    assert doc.header["$INSUNITS"] == 0  # unitless
    texts = [plain_text(t.dxf.text) for t in doc.modelspace().query("TEXT")]
    assert not any(t.endswith(" m") or " m\u00b2" in t for t in texts)
    assert "14.00 ch\u00b2, ceiling 2.60 ch" in texts and "5.00 ch" in texts  # layoutmvs.text.length, short
    assert any("camera heights" in t and "not metres" in t and "ch = camera heights" in t for t in texts)


def test_geojson_reads_back_with_shapely_in_the_local_frame() -> None:
    data = json.loads(geojson_text(ROOMS, "m", CAMERAS, "flat"))
    assert data["type"] == "FeatureCollection" and data["written_by"] == WRITTEN_BY
    assert "local" in data["frame"] and "not WGS 84" in data["frame"]
    rooms = [f for f in data["features"] if f["properties"]["kind"] == "room"]
    cams = [f for f in data["features"] if f["properties"]["kind"] == "camera"]
    assert [f["properties"]["name"] for f in rooms] == [r["id"] for r in ROOMS]
    for f, room in zip(rooms, ROOMS, strict=True):
        geom = shape(f["geometry"])
        ring = f["geometry"]["coordinates"][0]
        assert f["geometry"]["type"] == "Polygon" and ring[0] == ring[-1]
        assert geom.exterior.is_ccw  # RFC 7946: exterior rings counter-clockwise
        assert geom.symmetric_difference(Polygon(room["floor_polygon"])).area < 1e-9
        props = f["properties"]
        assert props["area"] == pytest.approx(shoelace_area(room["floor_polygon"]))
        assert props["ceiling_height"] == pytest.approx(room["ceiling_z"] - room["floor_z"])
        assert props["units"] == "m" and props["views"] == room["views"]
    assert {f["properties"]["name"]: f["geometry"]["coordinates"] for f in cams} == {
        k: v[:2] for k, v in CAMERAS.items()
    }
    assert json.loads(geojson_text(ROOMS, "camera-heights"))["features"][0]["properties"]["units"] == "camera-heights"


# ----------------------------------------------------------------------------------------------- ownership, extras


def test_only_files_export_wrote_count_as_its_own(tmp_path: Path) -> None:
    ours = {
        "a.glb": glb_bytes(ROOMS),
        "a.ply": ply_bytes(ROOMS),
        "a.geojson": geojson_text(ROOMS).encode(),
    }
    for name, data in ours.items():
        (tmp_path / name).write_bytes(data)
    dxf_writer(ROOMS)(tmp_path / "a.dxf")
    for name in [*ours, "a.dxf"]:
        assert written_by_export(tmp_path / name), name
    box = trimesh.creation.box()
    theirs = {
        "b.glb": trimesh.Scene(box).export(file_type="glb"),
        "b.ply": box.export(file_type="ply"),
        "b.geojson": json.dumps({"type": "FeatureCollection", "features": []}).encode(),
        "b.txt": b"notes\n",
        "b.bin": b"glTF\x02\x00\x00\x00garbage",
    }
    for name, data in theirs.items():
        (tmp_path / name).write_bytes(data)
    ezdxf.new().saveas(tmp_path / "b.dxf")
    for name in [*theirs, "b.dxf"]:
        assert not written_by_export(tmp_path / name), name
    os.symlink(tmp_path / "a.glb", tmp_path / "link.glb")
    assert not written_by_export(tmp_path / "link.glb") and not written_by_export(tmp_path)


def test_a_missing_extra_is_one_line_naming_it(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "trimesh", None)  # import trimesh -> ImportError
    with pytest.raises(ValueError, match=r"GLB export needs the optional extra 'export'.*layoutmvs\[export\]"):
        glb_bytes(ROOMS)
    monkeypatch.setitem(sys.modules, "ezdxf", None)
    with pytest.raises(ValueError, match="DXF export needs the optional extra 'export'"):
        dxf_writer(ROOMS)
    assert json.loads(geojson_text(ROOMS))["features"]  # GeoJSON needs no extra


def test_the_format_comes_from_the_option_or_the_suffix() -> None:
    assert format_of(None, "x/plan.DXF") == "dxf" and format_of(None, "a.json") == "geojson"
    assert format_of("glb", "scene.bin") == "glb"
    with pytest.raises(ValueError, match="unknown format 'obj'"):
        format_of("obj", "a.obj")
    with pytest.raises(ValueError, match="names none"):
        format_of(None, "a.txt")
    with pytest.raises(ValueError, match="names ply, not --format glb"):
        format_of("glb", "a.ply")


def test_writers_read_only_what_they_are_given() -> None:
    # the GLB holds the rooms only; a second export of the same rooms is the same bytes (no clock, no randomness)
    assert glb_bytes(ROOMS, "m", CAMERAS) == glb_bytes(ROOMS, "m", CAMERAS)
    assert ply_bytes(ROOMS) == ply_bytes(ROOMS)
    buf = io.BytesIO(glb_bytes(ROOMS[:1]))
    assert list(trimesh.load(buf, file_type="glb").geometry) == ["room0"]
