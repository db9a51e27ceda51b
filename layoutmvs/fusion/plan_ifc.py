"""The storey plan (``fused/plan.json``) as IFC4 (ifcopenshell; the optional extra ``ifc``): ``layoutmvs export
FUSED --out FILE.ifc`` (docs/design.md "Exporting a fused scene").

IfcProject / IfcSite / IfcBuilding / IfcBuildingStorey (aggregated), then

* per room an **IfcSpace** (``Name`` the room id, ``LongName`` its name) whose body is its footprint (the
  polygon) extruded from ``floor_z`` to ``ceiling_z``;
* per wall an **IfcWall** whose body is the band: a rectangle ``length + thickness`` by ``thickness`` about the
  centre line (square ends that close the corners) extruded over the rooms' height, and the quantity set
  ``Qto_WallBaseQuantities`` (``Length``, ``Width`` = the thickness, ``Height``);
* per opening an **IfcOpeningElement** (``width`` by the wall's thickness, up to the door height for a door, the
  full height for a passage) voiding its wall (**IfcRelVoidsElement**), and per door an **IfcDoor** filling it
  (**IfcRelFillsElement**, ``OverallWidth`` / ``OverallHeight``).

Coordinates are the world's (metres unless the plan's ``units`` say otherwise: the project's description says
the unit then). The file is deterministic: GlobalIds are hashed from the plan and each entity's place, the
header's time stamp is fixed, and the header names ``layoutmvs export`` (how ``--overwrite`` knows it).
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from .formats import WRITTEN_BY, require
from .plan_export import wall_heights
from .plan_geometry import DOOR_HEIGHT, opening_frame, plan_dict

__all__ = ["plan_ifc_file", "plan_ifc_writer"]


def plan_ifc_file(plan: Any, name: str = "") -> Any:
    """The storey plan as an ``ifcopenshell.file`` (IFC4; see the module docstring)."""
    require("ifcopenshell", "ifc", "IFC export")
    import ifcopenshell
    import ifcopenshell.api.aggregate
    import ifcopenshell.api.context
    import ifcopenshell.api.feature
    import ifcopenshell.api.pset
    import ifcopenshell.api.root
    import ifcopenshell.api.spatial
    import ifcopenshell.guid

    api = ifcopenshell.api
    plan = plan_dict(plan)
    units = str(plan.get("units", "m"))
    f = ifcopenshell.file(schema="IFC4")
    project = api.root.create_entity(f, ifc_class="IfcProject", name=name or "layoutmvs storey plan")
    if units != "m":
        project.Description = f"lengths in {units.replace('-', ' ')}, not metres (written as metres)"
    si = [
        f.createIfcSIUnit(None, kind, None, unit)
        for kind, unit in (
            ("LENGTHUNIT", "METRE"),
            ("AREAUNIT", "SQUARE_METRE"),
            ("VOLUMEUNIT", "CUBIC_METRE"),
            ("PLANEANGLEUNIT", "RADIAN"),
        )
    ]
    project.UnitsInContext = f.createIfcUnitAssignment(si)
    model = api.context.add_context(f, context_type="Model")
    body = api.context.add_context(
        f, context_type="Model", context_identifier="Body", target_view="MODEL_VIEW", parent=model
    )
    site = api.root.create_entity(f, ifc_class="IfcSite", name="site")
    building = api.root.create_entity(f, ifc_class="IfcBuilding", name="building")
    storey = api.root.create_entity(f, ifc_class="IfcBuildingStorey", name="storey")
    api.aggregate.assign_object(f, products=[site], relating_object=project)
    api.aggregate.assign_object(f, products=[building], relating_object=site)
    api.aggregate.assign_object(f, products=[storey], relating_object=building)

    def point(*c: float) -> Any:
        return f.createIfcCartesianPoint(tuple(float(x) for x in c))

    def place(x: float, y: float, z: float, u: Any = (1.0, 0.0)) -> Any:
        axes = f.createIfcAxis2Placement3D(
            point(x, y, z), f.createIfcDirection((0.0, 0.0, 1.0)), f.createIfcDirection((float(u[0]), float(u[1]), 0.0))
        )
        return f.createIfcLocalPlacement(None, axes)

    def solid(profile: Any, depth: float) -> Any:
        ex = f.createIfcExtrudedAreaSolid(
            profile,
            f.createIfcAxis2Placement3D(point(0, 0, 0), None, None),
            f.createIfcDirection((0.0, 0.0, 1.0)),
            depth,
        )
        rep = f.createIfcShapeRepresentation(body, "Body", "SweptSolid", [ex])
        return f.createIfcProductDefinitionShape(None, None, [rep])

    def rect(xdim: float, ydim: float) -> Any:
        at = f.createIfcAxis2Placement2D(point(0.0, 0.0), None)
        return f.createIfcRectangleProfileDef("AREA", None, at, float(xdim), float(ydim))

    for r in plan["rooms"]:
        z0, z1 = float(r["floor_z"]), float(r["ceiling_z"])
        space = api.root.create_entity(f, ifc_class="IfcSpace", name=str(r["id"]))
        space.LongName = str(r.get("name") or r["id"])
        ring = [point(float(x), float(y)) for x, y in r["polygon"]]
        profile = f.createIfcArbitraryClosedProfileDef("AREA", None, f.createIfcPolyline(ring + ring[:1]))
        space.ObjectPlacement = place(0.0, 0.0, z0)
        space.Representation = solid(profile, z1 - z0)
        api.aggregate.assign_object(f, products=[space], relating_object=storey)
    walls = {str(w["id"]): w for w in plan["walls"]}
    ifc_walls = {}
    for w in plan["walls"]:
        a, b = (np.asarray(p, dtype=np.float64) for p in w["line"])
        ln = float(np.linalg.norm(b - a))
        if ln < 1e-9:
            continue
        t = float(w["thickness"])
        z0, z1 = wall_heights(plan, [str(x) for x in w.get("rooms", [])])
        wall = api.root.create_entity(f, ifc_class="IfcWall", name=str(w["id"]))
        wall.PredefinedType = "STANDARD"
        mid = (a + b) / 2
        wall.ObjectPlacement = place(mid[0], mid[1], z0, (b - a) / ln)
        wall.Representation = solid(rect(ln + t, t), z1 - z0)
        api.spatial.assign_container(f, products=[wall], relating_structure=storey)
        qto = api.pset.add_qto(f, product=wall, name="Qto_WallBaseQuantities")
        api.pset.edit_qto(f, qto=qto, properties={"Length": ln, "Width": t, "Height": z1 - z0})
        pset = api.pset.add_pset(f, product=wall, name="Pset_WallCommon")
        api.pset.edit_pset(f, pset=pset, properties={"IsExternal": len(w.get("rooms", [])) == 1})
        ifc_walls[str(w["id"])] = (wall, z0, z1)
    for o in plan.get("openings", []):
        if str(o["wall"]) not in ifc_walls:
            continue
        fr = opening_frame(o, walls)
        wall, z0, z1 = ifc_walls[str(o["wall"])]
        height = min(DOOR_HEIGHT, z1 - z0) if fr.kind == "door" else z1 - z0
        opening = api.root.create_entity(f, ifc_class="IfcOpeningElement", name=str(o["id"]))
        opening.ObjectPlacement = place(fr.center[0], fr.center[1], z0, fr.u)
        opening.Representation = solid(rect(fr.width, fr.thickness + 0.02), height)
        api.feature.add_feature(f, feature=opening, element=wall)
        if fr.kind == "door":
            door = api.root.create_entity(f, ifc_class="IfcDoor", name=f"{o['id']} door")
            door.OverallWidth, door.OverallHeight = fr.width, height
            door.ObjectPlacement = place(fr.center[0], fr.center[1], z0, fr.u)
            door.Representation = solid(rect(fr.width, min(0.05, fr.thickness)), height)
            api.spatial.assign_container(f, products=[door], relating_structure=storey)
            api.feature.add_filling(f, opening=opening, element=door)
    # deterministic: the relations' members in file order (the API keeps sets), GlobalIds from the plan and
    # each entity's place in the file, a fixed time stamp
    for rel in f.by_type("IfcRelAggregates"):
        rel.RelatedObjects = tuple(sorted(rel.RelatedObjects, key=lambda e: e.id()))
    for rel in f.by_type("IfcRelContainedInSpatialStructure"):
        rel.RelatedElements = tuple(sorted(rel.RelatedElements, key=lambda e: e.id()))
    for rel in f.by_type("IfcRelDefinesByProperties"):
        rel.RelatedObjects = tuple(sorted(rel.RelatedObjects, key=lambda e: e.id()))
    # GlobalIds from the plan and each entity's place in the file, a fixed time stamp
    seed = hashlib.sha256(json.dumps(plan, sort_keys=True, default=str).encode()).hexdigest()
    for k, e in enumerate(sorted(f.by_type("IfcRoot"), key=lambda e: e.id())):
        digest = hashlib.md5(f"{seed}:{k}:{e.is_a()}".encode()).hexdigest()  # type: ignore[no-untyped-call]  # ifcopenshell is untyped
        e.GlobalId = ifcopenshell.guid.compress(digest)
    for e in f.by_type("IfcOwnerHistory"):
        e.CreationDate = 0
    f.header.file_name.name = "storey plan"
    f.header.file_name.time_stamp = "1970-01-01T00:00:00"
    f.header.file_name.author = (WRITTEN_BY,)
    f.header.file_name.organization = ("layoutmvs",)
    f.header.file_name.preprocessor_version = WRITTEN_BY
    f.header.file_name.originating_system = WRITTEN_BY
    f.header.file_name.authorization = WRITTEN_BY
    return f


def plan_ifc_writer(plan: Any, name: str = "") -> Callable[[Path], None]:
    """``write(path)`` that saves the storey plan as IFC4 (see the module docstring)."""
    f = plan_ifc_file(plan, name)

    def write(path: Path) -> None:
        f.write(str(path))

    return write
