"""``layoutmvs export`` of a fused folder that holds a storey plan (plan.json): DXF, GeoJSON, GLB and IFC export
the plan, through the one-file output machinery (``--overwrite`` only of a file export wrote)."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
from plan_fixtures import three_rooms
from support import MonoFused

from layoutmvs.cli.main import main


@pytest.fixture(scope="module")
def planned(mono_fused: MonoFused, tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("export_plan")
    _, _, out = mono_fused(3)  # the session's seed-3 room (tests/conftest.py), read-only: copied below
    folder = root / "fused_with_plan"
    shutil.copytree(out, folder)
    plan = three_rooms()[0]
    for room in plan["rooms"]:  # plan.json's views are panorama ids, checked on read (formats.plan)
        room["views"] = [v if v != "p<4>" else "p4" for v in room["views"]]
    (folder / "plan.json").write_text(json.dumps(plan), encoding="utf-8")
    return folder


@pytest.mark.parametrize("fmt", ["dxf", "geojson", "glb", "ifc"])
def test_export_writes_the_plan_and_overwrites_only_its_own(planned: Path, tmp_path: Path, capsys, fmt: str) -> None:
    if fmt == "ifc":
        pytest.importorskip("ifcopenshell")
    out = tmp_path / f"plan.{fmt}"
    assert main(["export", str(planned), "--out", str(out)]) == 0, capsys.readouterr().err
    first = out.read_bytes()
    if fmt == "geojson":
        kinds = {f["properties"]["kind"] for f in json.loads(first)["features"]}
        assert kinds >= {"room", "wall", "opening"}
    if fmt == "ifc":
        import ifcopenshell

        assert len(ifcopenshell.open(str(out)).by_type("IfcWall")) == 10
    assert main(["export", str(planned), "--out", str(out)]) == 2  # exists: only with --overwrite
    capsys.readouterr()
    assert main(["export", str(planned), "--out", str(out), "--overwrite"]) == 0
    assert out.read_bytes() == first  # deterministic
    other = tmp_path / f"other.{fmt}"
    other.write_bytes(b"ISO-10303-21;\nHEADER;\nENDSEC;\n" if fmt == "ifc" else b"{}")
    assert main(["export", str(planned), "--out", str(other), "--overwrite"]) == 2  # not ours
