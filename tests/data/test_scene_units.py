"""A scene's units: one field, one truth (scene.json version 2), validated wherever they are read.

scene.json's (and scene_layout.json's) ``units`` must be one of ``SCENE_UNITS``; anything else is one line
naming the file and the field, exit 2. Version 1 is still read, its ``metadata.units`` mapped. A scene in
unknown units or camera heights never gets metres downstream (fuse, export).
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from support import MonoFused

from layoutmvs.cli.main import main
from layoutmvs.formats.folder import SceneFormatError, read_scene, write_scene
from layoutmvs.formats.scene import SCENE_UNITS, Panorama, Scene, check_units

BAD_UNITS = [5, 1.6, None, True, {"m": 1}, ["m"], "", "metres", "M", "m<script>alert(1)</script>", "m\x1b[31m", "m\n"]


def _scene(units: str = "m", metadata: dict | None = None) -> Scene:
    rng = np.random.default_rng(0)
    T = np.eye(4)
    T[2, 3] = 1.5
    pano = Panorama(id="p0", T_world_cam=T, image=rng.integers(0, 256, (32, 64, 3), dtype=np.uint8))
    return Scene(name="s", panoramas=[pano], metadata=dict(metadata or {}), units=units)


def _edit(folder: Path, edit) -> None:
    data = json.loads((folder / "scene.json").read_text())
    edit(data)
    (folder / "scene.json").write_text(json.dumps(data))


@pytest.fixture
def folder(tmp_path: Path) -> Path:
    return write_scene(_scene(), tmp_path / "scene")


def test_the_units_are_one_of_the_documented_three() -> None:
    assert SCENE_UNITS == ("m", "camera-heights", "unknown")
    for u in SCENE_UNITS:
        assert check_units(u, "x") == u
    for bad in BAD_UNITS:
        with pytest.raises(ValueError, match=r"^x: expected one of m, camera-heights, unknown, got ") as e:
            check_units(bad, "x")
        assert "\n" not in str(e.value) and "\x1b" not in str(e.value)
    with pytest.raises(ValueError, match="units"):
        Scene(name="s", units="ft")


@pytest.mark.parametrize("bad", BAD_UNITS, ids=repr)
def test_bad_units_in_scene_json_are_refused_naming_the_field(folder: Path, bad) -> None:
    _edit(folder, lambda d: d.__setitem__("units", bad))
    with pytest.raises(SceneFormatError, match=r"^scene\.json: units: expected one of") as e:
        read_scene(folder, load_images=False)
    assert "\n" not in str(e.value) and "\x1b" not in str(e.value)  # escaped: control characters never printed


@pytest.mark.parametrize("bad", [5, {"m": 1}, "m<b>", "m\x00"], ids=repr)
def test_bad_units_are_exit_2_in_one_line_and_nothing_written(folder: Path, tmp_path: Path, capsys, bad) -> None:
    _edit(folder, lambda d: d.__setitem__("units", bad))
    out = tmp_path / "rec"
    assert main(["reconstruct", str(folder), "--out", str(out), "--method", "mono", "-q"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "scene.json: units: expected one of" in err, err
    assert not out.exists()


@pytest.mark.parametrize("units", SCENE_UNITS)
def test_version_2_is_written_and_read_back(tmp_path: Path, units: str) -> None:
    path = write_scene(_scene(units, {"units_note": "n"}), tmp_path / "s")
    data = json.loads((path / "scene.json").read_text())
    assert data["version"] == 2 and data["units"] == units and "units" not in data["metadata"]
    assert read_scene(path).units == units


@pytest.mark.parametrize(
    "legacy,units,source",
    [(None, "m", None), ("m", "m", None), ("cm", "m", "cm"), ("ft", "m", "ft"), ("unknown", "unknown", None)]
    + [("camera-heights", "camera-heights", None)],
)
def test_version_1_is_read_with_its_metadata_units_mapped(folder: Path, legacy, units, source) -> None:
    def v1(d: dict) -> None:
        d["version"], d["units"] = 1, "m"
        d["metadata"] = {} if legacy is None else {"units": legacy}

    _edit(folder, v1)
    scene = read_scene(folder, load_images=False)
    assert scene.units == units and "units" not in scene.metadata
    assert scene.metadata.get("source_units") == source


@pytest.mark.parametrize(
    "edit,match",
    [
        (lambda d: d.update(version=1, metadata={"units": "yards"}), r"scene\.json: metadata\.units: expected one of"),
        (lambda d: d.update(version=1, metadata={"units": 5}), r"scene\.json: metadata\.units: expected one of"),
        (lambda d: d.update(version=1, units="unknown"), r'scene\.json: units: version 1 says "m" here'),
        (lambda d: d.update(metadata={"units": "m"}), r"scene\.json: metadata\.units: version 2 keeps the units"),
        (lambda d: d.update(version=3), r"scene\.json: version: unsupported version 3"),
    ],
)
def test_contradicting_or_unknown_unit_fields_are_refused(folder: Path, edit, match: str) -> None:
    _edit(folder, edit)
    with pytest.raises(SceneFormatError, match=match):
        read_scene(folder, load_images=False)


def test_a_legacy_metadata_units_is_folded_into_the_one_field_on_write(tmp_path: Path) -> None:
    path = write_scene(_scene("m", {"units": "cm"}), tmp_path / "a")
    data = json.loads((path / "scene.json").read_text())
    assert data["units"] == "m" and data["metadata"] == {"source_units": "cm"}
    with pytest.raises(SceneFormatError, match=r"metadata\.units: 'unknown' contradicts the scene's units 'm'"):
        write_scene(_scene("m", {"units": "unknown"}), tmp_path / "b")
    scene = _scene()
    scene.units = "feet"  # an in-memory edit past __post_init__
    with pytest.raises(SceneFormatError, match=r"scene\.json: units: expected one of"):
        write_scene(scene, tmp_path / "c")
    assert not (tmp_path / "b").exists() and not (tmp_path / "c").exists()


@pytest.fixture(scope="module")
def fused(mono_fused: MonoFused) -> dict[str, Path]:
    """The session's seed-3 room (tests/conftest.py's ``mono_fused``), read-only."""
    scene, rec, fused = mono_fused(3)
    return {"root": scene.parents[1], "scene": scene, "rec": rec, "fused": fused}


@pytest.mark.parametrize("bad", [5, {"m": 1}, "m<b>x</b>", "metres", "m\x1b[2J"], ids=repr)
def test_bad_units_in_scene_layout_json_are_refused(fused, tmp_path: Path, capsys, bad) -> None:
    folder = tmp_path / "fused"
    shutil.copytree(fused["fused"], folder)
    data = json.loads((folder / "scene_layout.json").read_text())
    data["units"] = bad
    (folder / "scene_layout.json").write_text(json.dumps(data))
    out = tmp_path / "plan.geojson"
    assert main(["export", str(folder), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "scene_layout.json: units: expected one of" in err, err
    assert "\x1b" not in err and not out.exists()


def test_a_scene_in_unknown_units_never_gets_metres_downstream(fused, tmp_path: Path, capsys) -> None:
    scene = tmp_path / "scene"
    shutil.copytree(fused["scene"], scene)
    _edit(scene, lambda d: d.__setitem__("units", "unknown"))
    rec, out = tmp_path / "rec", tmp_path / "fused"
    args = ["reconstruct", str(scene), "--out", str(rec), "--method", "mono", "--layouts", str(scene / "layout")]
    assert main([*args, "-q"]) == 0
    assert main(["fuse", str(rec), "--out", str(out)]) == 0
    assert json.loads((out / "scene_layout.json").read_text())["units"] == "unknown"
    capsys.readouterr()
    for folder in (rec, out):
        assert main(["export", str(folder), "--out", str(tmp_path / f"{folder.name}.geojson"), "--json"]) == 0
        printed = json.loads(capsys.readouterr().out)
        assert printed["units"] == "unknown" and "not metres" in printed["units_note"]
    # the scene folder gone: the fused scene's own units still say so
    shutil.rmtree(scene)
    assert main(["export", str(out), "--out", str(tmp_path / "late.geojson"), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["units"] == "unknown"
