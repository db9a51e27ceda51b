"""``layoutmvs export``: a real fused folder (generate -> reconstruct -> fuse, in-process) in every format, read
back with the library that reads it and compared with ``scene_layout.json``; bad input is exit 2, one line on
stderr, nothing written."""

from __future__ import annotations

import json
import shutil
import sys
from pathlib import Path

import ezdxf
import pytest
import trimesh
from shapely.geometry import Polygon, shape
from support import MonoFused, shoelace_area, write_pair_poses

from layoutmvs.cli.main import main


@pytest.fixture(scope="module")
def fused(mono_fused: MonoFused, tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """One generated room, 3 panoramas at 64 x 128, reconstructed with `mono` on its true 2D layouts, fused
    (the session's seed-3 room, tests/conftest.py's ``mono_fused``; its fused folder copied to be changed)."""
    root = tmp_path_factory.mktemp("export")
    scene, rec, shared = mono_fused(3)
    out = Path(shutil.copytree(shared, root / "fused"))
    # these tests export the fused rooms (scene_layout.json); a fused folder with its storey plan exports the plan
    # (tests/cli/test_export_plan_cli.py), so the plan fuse wrote is taken away here
    (out / "plan.json").unlink()
    return {"root": root, "scene": scene, "rec": rec, "fused": out}


def _rooms(folder: Path) -> list[dict]:
    return json.loads((folder / "scene_layout.json").read_text(encoding="utf-8"))["rooms"]


def _export(capsys, *argv: str) -> tuple[int, str, str]:
    code = main(["export", *argv])
    got = capsys.readouterr()
    return code, got.out, got.err


@pytest.mark.parametrize("fmt", ["glb", "ply", "dxf", "geojson"])
def test_each_format_holds_the_fused_rooms(fused, tmp_path: Path, capsys, fmt: str) -> None:
    out = tmp_path / f"plan.{fmt}"
    code, printed, err = _export(capsys, str(fused["fused"]), "--format", fmt, "--out", str(out), "--json")
    assert code == 0, err
    result = json.loads(printed)
    rooms = _rooms(fused["fused"])
    assert result["format"] == fmt and result["rooms"] == [r["id"] for r in rooms] and result["units"] == "m"
    assert result["floor_area"] == pytest.approx(sum(shoelace_area(r["floor_polygon"]) for r in rooms))
    assert result["fused_here"] is False and result["bytes"] == out.stat().st_size
    if fmt in ("glb", "ply"):
        loaded = trimesh.load(out, process=False)
        meshes = list(loaded.geometry.values()) if isinstance(loaded, trimesh.Scene) else [loaded]
        assert len(meshes) == len(rooms)
        for mesh, room in zip(meshes, rooms, strict=True):
            assert mesh.is_watertight and mesh.is_winding_consistent
            volume = shoelace_area(room["floor_polygon"]) * (room["ceiling_z"] - room["floor_z"])
            assert mesh.volume > 0 and mesh.volume == pytest.approx(volume, rel=1e-5)
    elif fmt == "dxf":
        doc = ezdxf.readfile(out)
        assert doc.header["$INSUNITS"] == 6
        outlines = doc.modelspace().query("LWPOLYLINE[layer=='ROOMS']")
        for pl, room in zip(outlines, rooms, strict=True):
            got = Polygon([tuple(p) for p in pl.get_points("xy")])
            assert got.symmetric_difference(Polygon(room["floor_polygon"])).area < 1e-9
        assert len(doc.modelspace().query("LINE[layer=='WALLS']")) == sum(len(r["floor_polygon"]) for r in rooms)
    else:
        data = json.loads(out.read_text(encoding="utf-8"))
        polys = [f for f in data["features"] if f["properties"]["kind"] == "room"]
        for f, room in zip(polys, rooms, strict=True):
            assert shape(f["geometry"]).symmetric_difference(Polygon(room["floor_polygon"])).area < 1e-9
            assert f["properties"]["ceiling_height"] == pytest.approx(room["ceiling_z"] - room["floor_z"])
        cams = {f["properties"]["name"] for f in data["features"] if f["properties"]["kind"] == "camera"}
        assert cams == {"p0", "p1", "p2"}
    # --overwrite replaces the file export wrote; without it, refused
    code, _, err = _export(capsys, str(fused["fused"]), "--out", str(out))
    assert code == 2 and "--overwrite" in err
    assert _export(capsys, str(fused["fused"]), "--out", str(out), "--overwrite")[0] == 0


def test_a_reconstruction_is_fused_with_fuses_defaults(fused, tmp_path: Path, capsys) -> None:
    # the fixture's fused folder was made with fuse's defaults: the rooms of both exports are the same
    a, b = tmp_path / "rec.geojson", tmp_path / "fused.geojson"
    code, printed, _ = _export(capsys, str(fused["rec"]), "--out", str(a))
    assert code == 0 and "fused here" in printed
    assert _export(capsys, str(fused["fused"]), "--out", str(b))[0] == 0
    feats = [json.loads(p.read_text())["features"] for p in (a, b)]
    assert [f["geometry"] for f in feats[0]] == [f["geometry"] for f in feats[1]]


def test_a_capture_in_camera_heights_claims_no_metres(fused, tmp_path: Path, capsys) -> None:
    scene = tmp_path / "scene_ch"
    shutil.copytree(fused["scene"], scene)
    meta = json.loads((scene / "scene.json").read_text())
    meta["units"] = "camera-heights"  # scene.json version 2: the units at the top
    meta["metadata"] = {**meta.get("metadata", {}), "units_note": "camera heights"}
    (scene / "scene.json").write_text(json.dumps(meta))
    dxf, geo = tmp_path / "plan.dxf", tmp_path / "plan.geojson"
    code, printed, err = _export(capsys, str(fused["fused"]), "--out", str(dxf), "--scene", str(scene))
    assert code == 0, err
    assert "camera-heights" in printed and "m\u00b2" not in printed
    doc = ezdxf.readfile(dxf)
    assert doc.header["$INSUNITS"] == 0
    assert any("not metres" in t.dxf.text for t in doc.modelspace().query("TEXT[layer=='NOTES']"))
    assert _export(capsys, str(fused["fused"]), "--out", str(geo), "--scene", str(scene))[0] == 0
    data = json.loads(geo.read_text())
    assert data["units"] == "camera-heights" and {f["properties"]["units"] for f in data["features"]} == {
        "camera-heights"
    }


def _refused(capsys, tmp_path: Path, argv: list[str], expect: str) -> None:
    before = sorted(p.name for p in tmp_path.iterdir())
    code, printed, err = _export(capsys, *argv)
    assert code == 2 and printed == ""
    assert len(err.strip().splitlines()) == 1 and expect in err, err
    assert "Traceback" not in err
    assert sorted(p.name for p in tmp_path.iterdir()) == before  # nothing written, no temporary file left


def test_bad_input_is_one_line_and_nothing_written(fused, tmp_path: Path, capsys, monkeypatch) -> None:
    out = str(tmp_path / "plan.glb")
    src = str(fused["fused"])
    _refused(capsys, tmp_path, [str(fused["scene"]), "--out", out], "not a fused scene")
    _refused(capsys, tmp_path, [str(tmp_path / "nowhere"), "--out", out], "no such folder")
    _refused(capsys, tmp_path, [src, "--format", "obj", "--out", str(tmp_path / "a.obj")], "unknown format 'obj'")
    _refused(capsys, tmp_path, [src, "--format", "glb", "--out", str(tmp_path / "a.ply")], "names ply")
    _refused(capsys, tmp_path, [src, "--out", str(tmp_path / "plan.txt")], "--format: not given")
    _refused(capsys, tmp_path, [src, "--out", str(fused["fused"] / "x.glb")], "inside the input")
    (tmp_path / "theirs.ply").write_bytes(b"ply\nformat ascii 1.0\nend_header\n")
    _refused(capsys, tmp_path, [src, "--out", str(tmp_path / "theirs.ply"), "--overwrite"], "is not a layoutmvs export")
    assert (tmp_path / "theirs.ply").read_bytes().startswith(b"ply\nformat ascii")
    (tmp_path / "link.glb").symlink_to(tmp_path / "theirs.ply")
    _refused(capsys, tmp_path, [src, "--out", str(tmp_path / "link.glb"), "--overwrite"], "is a symbolic link")
    (tmp_path / "dir.glb").mkdir()
    _refused(capsys, tmp_path, [src, "--out", str(tmp_path / "dir.glb"), "--overwrite"], "is a folder")
    (tmp_path / "notascene").mkdir()
    _refused(capsys, tmp_path, [src, "--out", out, "--scene", str(tmp_path / "notascene")], "not a scene folder")
    other = tmp_path / "other"
    assert (
        main(["generate", "--out", str(other), "--scenes", "1", "--height", "64", "--seed", "8", "--no-progress"]) == 0
    )
    capsys.readouterr()
    _refused(capsys, tmp_path, [src, "--out", out, "--scene", str(other / "scene_00000")], "--scene")
    broken = tmp_path / "broken"
    shutil.copytree(fused["fused"], broken)
    (broken / "scene_layout.json").write_text('{"rooms": [{"id": 3}]}')
    _refused(capsys, tmp_path, [str(broken), "--out", out], "rooms[0].id")
    monkeypatch.setitem(sys.modules, "trimesh", None)  # the extra is not installed
    _refused(capsys, tmp_path, [src, "--out", out], "needs the optional extra 'export'")
    # GeoJSON needs no extra
    assert _export(capsys, src, "--out", str(tmp_path / "plan.geojson"))[0] == 0


PAIR = Path(__file__).resolve().parents[2].parent / "shared" / "fixtures" / "real" / "zind_pair_1050"


@pytest.mark.slow  # about 15 s (the layout network on two panoramas); the default run keeps the synthetic one
@pytest.mark.skipif(not PAIR.is_dir(), reason="../shared/fixtures/real/zind_pair_1050 is not here")
def test_the_real_zind_pair_in_camera_heights(tmp_path: Path, capsys) -> None:
    """ZInD's lengths are camera heights: the exports of its pair say so and never claim metres."""
    write_pair_poses(tmp_path / "poses.json")
    scene, rec, fused = tmp_path / "scene", tmp_path / "rec", tmp_path / "fused"
    argv = ["import", "poses", str(PAIR), str(tmp_path / "poses.json"), "--out", str(scene), "--max-width", "512"]
    assert main(argv + ["-q"]) == 0
    assert main(["reconstruct", str(scene), "--out", str(rec), "--method", "mono", "-q"]) == 0
    assert main(["fuse", str(rec), "--out", str(fused)]) == 0
    capsys.readouterr()
    rooms = _rooms(fused)
    for fmt in ("dxf", "glb", "geojson"):
        code, printed, err = _export(capsys, str(fused), "--out", str(tmp_path / f"plan.{fmt}"), "--json")
        assert code == 0, err
        assert json.loads(printed)["units"] == "camera-heights"
    assert ezdxf.readfile(tmp_path / "plan.dxf").header["$INSUNITS"] == 0
    scene3d = trimesh.load(tmp_path / "plan.glb")
    assert scene3d.metadata["units"] == "camera-heights"
    for mesh, room in zip(scene3d.geometry.values(), rooms, strict=True):
        volume = shoelace_area(room["floor_polygon"]) * (room["ceiling_z"] - room["floor_z"])
        assert mesh.is_watertight and mesh.volume == pytest.approx(volume, rel=1e-5)
    geo = json.loads((tmp_path / "plan.geojson").read_text())
    assert {f["properties"]["units"] for f in geo["features"]} == {"camera-heights"}
