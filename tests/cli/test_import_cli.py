"""``layoutmvs import``: exit codes, one-line errors, --overwrite and the hand-off to ``reconstruct``."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from layoutmvs.cli.main import main
from layoutmvs.formats.folder import read_scene
from layoutmvs.formats.layout_io import write_horizonnet_json
from layoutmvs.synthetic.generate import GeneratorConfig, generate_scene

SHARED = Path(__file__).resolve().parents[2] / ".." / "shared" / "fixtures"
ZIND_JSON = SHARED / "zind" / "zind_data.json"


def _pano(path: Path, h: int = 32, w: int | None = None) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(np.full((h, w or 2 * h, 3), 90, np.uint8)).save(path)


def _err_line(capsys: pytest.CaptureFixture) -> str:
    err = capsys.readouterr().err.strip()
    assert "\n" not in err
    return err


@pytest.fixture()
def captures(tmp_path: Path) -> Path:
    for name in ("a.png", "b.png"):
        _pano(tmp_path / "panos" / name)
    (tmp_path / "poses.csv").write_text("image,x,y,z,yaw_deg\na.png,0,0,150,0\nb.png,200,0,150,10\n")
    return tmp_path


def test_import_poses(captures: Path, capsys: pytest.CaptureFixture) -> None:
    out = captures / "scene"
    args = ["import", "poses", str(captures / "panos"), str(captures / "poses.csv"), "--out", str(out)]
    assert main([*args, "--units", "cm", "--name", "mine"]) == 0
    scene = read_scene(out)
    assert scene.name == "mine" and [p.id for p in scene.panoramas] == ["a", "b"]
    np.testing.assert_allclose(scene.panoramas[1].position, [2.0, 0, 1.5])
    # the same folder again: refused without --overwrite, replaced with it, unless a user file is there
    assert main(args) == 2
    assert "pass --overwrite" in _err_line(capsys)
    assert main([*args, "--overwrite"]) == 0
    (out / "notes.txt").write_text("mine")
    assert main([*args, "--overwrite"]) == 2
    assert "notes.txt" in _err_line(capsys)
    assert (out / "notes.txt").read_text() == "mine"
    # an output inside an input
    assert main([*args[:-1], str(captures / "panos" / "scene")]) == 2
    assert "inside the input" in _err_line(capsys)


def test_import_poses_bad_row_and_bad_image(captures: Path, capsys: pytest.CaptureFixture) -> None:
    (captures / "poses.csv").write_text("image,x,y,z,yaw_deg\na.png,0,0,1,0\nb.png,1,0,1,north\n")
    args = ["import", "poses", str(captures / "panos"), str(captures / "poses.csv"), "--out", str(captures / "o")]
    assert main(args) == 2
    err = _err_line(capsys)
    assert "poses.csv: row 3: yaw_deg: expected a number, got 'north'" in err
    _pano(captures / "panos" / "b.png", 32, 96)
    (captures / "poses.csv").write_text("image,x,y,z,yaw_deg\na.png,0,0,1,0\nb.png,1,0,1,0\n")
    assert main(args) == 2
    assert "b.png: an equirectangular panorama must be 2:1, got 96x32" in _err_line(capsys)
    (captures / "poses.csv").write_text("image,x,y,z,yaw_deg\nnone.png,0,0,1,0\n")
    assert main(args) == 2
    assert "row 2: image: not found" in _err_line(capsys)
    assert not (captures / "o").exists()


@pytest.mark.parametrize(("group", "count"), [("room", 10), ("floor", 1)])
def test_import_zind(tmp_path: Path, capsys: pytest.CaptureFixture, group: str, count: int) -> None:
    if not ZIND_JSON.is_file():
        pytest.skip(f"ZInD sample tour not found at {ZIND_JSON}")
    data = json.loads(ZIND_JSON.read_text())
    tour = tmp_path / "tour"
    tour.mkdir()
    (tour / "zind_data.json").write_text(json.dumps(data))
    for floor in data["merger"].values():
        for complete in floor.values():
            for partial in complete.values():
                for pano in partial.values():
                    _pano(tour / pano["image_path"], 32)
    out = tmp_path / "out"
    args = ["import", "zind", str(tour), "--out", str(out), "--group", group]
    assert main(args) == 0
    captured = capsys.readouterr()
    assert f"wrote {count} scene folder(s)" in captured.out and "warning" in captured.err
    assert len([p for p in out.iterdir() if (p / "scene.json").is_file()]) == count
    assert main(args) == 2
    assert "pass --overwrite" in _err_line(capsys)
    assert main([*args, "--overwrite"]) == 0


def test_import_layouts_then_reconstruct(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    cfg = GeneratorConfig(preset="textured", height=64, views_min=2, views_max=2, supersample=1)
    scene = generate_scene(1, 0, cfg)
    from layoutmvs.formats.folder import write_scene

    scene_dir = write_scene(scene, tmp_path / "scene")
    src = tmp_path / "horizonnet"
    src.mkdir()
    for p in scene.panoramas:
        write_horizonnet_json(p.layout, src / f"{p.id}.json")
    layouts = tmp_path / "layouts"
    assert main(["import", "layouts", "horizonnet", str(src), "--out", str(layouts)]) == 0
    assert (layouts / ".layoutmvs-output.json").is_file()
    out = tmp_path / "rec"
    args = ["reconstruct", str(scene_dir), "--out", str(out), "--layouts", str(layouts), "--method", "mono"]
    assert main([*args, "-o", "camera_height=1.5", "--no-progress"]) == 0
    views = json.loads((out / "summary.json").read_text())["panoramas"]
    assert len(views) == 2
    missing = str(tmp_path / "missing.json")
    assert main(["import", "layouts", "panoannotator", missing, "--out", str(tmp_path / "x")]) == 2
    assert "not found" in _err_line(capsys)
