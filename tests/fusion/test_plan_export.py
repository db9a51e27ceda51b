"""Exports of the storey plan (fusion.plan_export, fusion.plan_ifc), read back with ezdxf, json + shapely,
trimesh and ifcopenshell."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from plan_fixtures import storey, three_rooms
from shapely.geometry import Polygon, shape

from layoutmvs.fusion.plan_export import plan_dxf_writer, plan_geojson_text, plan_glb_bytes
from layoutmvs.fusion.plan_geometry import bounds


def _outer(plan):
    return [w for w in plan["walls"] if len(w["rooms"]) == 1]


def test_dxf_layers_entities_and_dimensions(tmp_path: Path) -> None:
    ezdxf = pytest.importorskip("ezdxf")
    plan, _ = three_rooms()
    plan_dxf_writer(plan, "flat")(tmp_path / "p.dxf")
    doc = ezdxf.readfile(tmp_path / "p.dxf")
    assert doc.header.custom_vars.get("written_by") == "layoutmvs export"
    msp = doc.modelspace()
    by = lambda t, layer: [e for e in msp.query(t) if e.dxf.layer == layer]  # noqa: E731
    assert len(by("LWPOLYLINE", "ROOMS")) == 3
    walls = by("LWPOLYLINE", "WALLS")
    assert len(walls) >= len(plan["walls"]) and all(w.closed for w in walls)
    assert len(by("HATCH", "WALLS")) == len(walls)
    assert len(by("ARC", "OPENINGS")) == 2  # two doors
    assert len(by("LINE", "OPENINGS")) == 3 + 2  # a gap line per opening, a leaf per door
    texts = [e.dxf.text for e in by("TEXT", "ROOMS")]
    assert "kitchen" in texts and "R3" in texts and "6.65 m²" in texts
    dims = by("DIMENSION", "DIMENSIONS")
    assert len(dims) == len(_outer(plan))
    want = sorted(round(float(np.linalg.norm(np.subtract(*w["line"]))), 6) for w in _outer(plan))
    got = sorted(round(d.get_measurement(), 6) for d in dims)
    assert got == want


def test_geojson_rooms_walls_openings(tmp_path: Path) -> None:
    plan, cams = storey()
    data = json.loads(plan_geojson_text(plan, cams, "storey"))
    kinds = {}
    for f in data["features"]:
        kinds.setdefault(f["properties"]["kind"], []).append(f)
    assert len(kinds["room"]) == 20 and len(kinds["wall"]) == len(plan["walls"])
    assert len(kinds["opening"]) == len(plan["openings"]) and len(kinds["camera"]) == len(cams)
    rooms = [shape(f["geometry"]) for f in kinds["room"]]
    for i, a in enumerate(rooms):
        for b in rooms[i + 1 :]:
            assert a.intersection(b).area < 1e-9
    walls = {f["id"]: f for f in kinds["wall"]}
    for w in plan["walls"]:
        g = shape(walls[w["id"]]["geometry"])
        assert walls[w["id"]]["properties"]["thickness"] == w["thickness"]
        assert all(g.intersection(r).area < 1e-9 for r in rooms)
    for f in kinds["opening"]:
        line = shape(f["geometry"])
        assert line.length == pytest.approx(f["properties"]["width"])
        assert len(f["properties"]["rooms"]) == 2
    total = sum(r.area for r in rooms) + sum(shape(f["geometry"]).area for f in kinds["wall"])
    assert total == pytest.approx(Polygon.from_bounds(*bounds(plan)).area, rel=1e-6)  # walls and rooms tile it


def test_glb_walls_are_solids_with_openings_cut_and_floors(tmp_path: Path) -> None:
    trimesh = pytest.importorskip("trimesh")
    plan, cams = three_rooms()
    path = tmp_path / "p.glb"
    path.write_bytes(plan_glb_bytes(plan, cams))
    assert plan_glb_bytes(plan, cams) == path.read_bytes()  # deterministic
    scene = trimesh.load(path, force="scene")
    walls = {k: g for k, g in scene.geometry.items() if k.startswith("wall")}
    floors = {k: g for k, g in scene.geometry.items() if k.startswith("floor")}
    assert len(walls) == len(plan["walls"]) and len(floors) == 3
    for g in walls.values():
        assert g.volume > 0
    full = sum((Polygon(r["polygon"]).area for r in plan["rooms"]), 0.0)
    wall_area = 8.2 * 5.2 - full
    volume = sum(g.volume for g in walls.values())
    doors = (0.9 + 0.8) * 0.12 * 2.0
    passage = 1.4 * 0.12 * 2.6
    assert volume == pytest.approx(wall_area * 2.6 - doors - passage, rel=1e-6)
    lo, hi = scene.bounds  # glTF axes: (x, z, -y)
    assert np.allclose(lo, [-0.1, 0.0, -5.1]) and np.allclose(hi, [8.1, 2.6, 0.1])


def test_ifc_spaces_walls_openings_doors(tmp_path: Path) -> None:
    ifcopenshell = pytest.importorskip("ifcopenshell")
    from layoutmvs.fusion.plan_ifc import plan_ifc_writer

    plan, _ = three_rooms()
    plan_ifc_writer(plan, "flat")(tmp_path / "a.ifc")
    plan_ifc_writer(plan, "flat")(tmp_path / "b.ifc")
    assert (tmp_path / "a.ifc").read_bytes() == (tmp_path / "b.ifc").read_bytes()
    f = ifcopenshell.open(str(tmp_path / "a.ifc"))
    counts = {k: len(f.by_type(k)) for k in ("IfcProject", "IfcSite", "IfcBuilding", "IfcBuildingStorey")}
    assert counts == dict.fromkeys(counts, 1)
    assert len(f.by_type("IfcSpace")) == 3 and len(f.by_type("IfcWall")) == 10
    assert len(f.by_type("IfcOpeningElement")) == 3 and len(f.by_type("IfcRelVoidsElement")) == 3
    assert len(f.by_type("IfcDoor")) == 2 and len(f.by_type("IfcRelFillsElement")) == 2
    assert {s.LongName for s in f.by_type("IfcSpace")} >= {"kitchen", "R3"}
    thick = {w["id"]: w["thickness"] for w in plan["walls"]}
    for wall in f.by_type("IfcWall"):
        solid = wall.Representation.Representations[0].Items[0]
        assert solid.SweptArea.YDim == pytest.approx(thick[wall.Name])
        qto = [r.RelatingPropertyDefinition for r in wall.IsDefinedBy if r.is_a("IfcRelDefinesByProperties")]
        width = [q.LengthValue for d in qto if d.is_a("IfcElementQuantity") for q in d.Quantities if q.Name == "Width"]
        assert width == [pytest.approx(thick[wall.Name])]
    unit = f.by_type("IfcSIUnit")[0]
    assert (unit.UnitType, unit.Prefix, unit.Name) == ("LENGTHUNIT", None, "METRE")
