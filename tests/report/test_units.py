"""A capture whose poses are in camera heights is reported in camera heights, never in metres (issue 21.6),
and the page names folders relative to itself (never a hidden staging folder)."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from layoutmvs.cli.main import main
from layoutmvs.data.folder import write_scene
from layoutmvs.data.layout_io import write_horizonnet_json
from layoutmvs.data.synthetic.generate import GeneratorConfig, generate_scene


@pytest.fixture(scope="module")
def capture(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    root = tmp_path_factory.mktemp("units")
    scene = generate_scene(0, 0, GeneratorConfig(preset="textured", height=64, views_min=3, views_max=3))
    scene_dir = write_scene(scene, root / "scene")
    layouts = root / "layouts"
    layouts.mkdir()
    for p in scene.panoramas:
        write_horizonnet_json(p.extras["layout"], layouts / f"{p.id}.json")
    rec = root / "rec"
    args = ["reconstruct", str(scene_dir), "--out", str(rec), "--layouts", str(layouts), "--method", "mono"]
    assert main([*args, "--no-progress"]) == 0
    return scene_dir, rec


def _page(rec: Path, scene_dir: Path, out: Path) -> str:
    assert main(["report", str(rec), "--scene", str(scene_dir), "--out", str(out)]) == 0
    return (out / "index.html").read_text(encoding="utf-8")


def test_metres_by_default(capture: tuple[Path, Path], tmp_path: Path) -> None:
    scene_dir, rec = capture
    html = _page(rec, scene_dir, tmp_path / "report")
    assert "lengths in m" in html and "camera height (m)" in html and "camera heights" not in html
    # folders are named relative to the page
    assert "reconstruction: ../" in html and str(tmp_path) not in re.sub(r"<[^>]+>", "", html).split("scene:")[0]


def test_camera_heights_never_say_metres(capture: tuple[Path, Path], tmp_path: Path) -> None:
    scene_dir, rec = capture
    meta = json.loads((scene_dir / "scene.json").read_text())
    meta["units"] = "camera-heights"  # what `import poses --units camera-heights` records (scene.json v2)
    meta["metadata"]["units_note"] = "lengths are in camera heights"
    other = tmp_path / "scene"
    import shutil

    shutil.copytree(scene_dir, other)
    (other / "scene.json").write_text(json.dumps(meta, indent=2))
    html = _page(rec, other, tmp_path / "report")
    text = re.sub(r"<[^>]+>", " ", html)
    assert "lengths in camera heights" in text and "camera height (camera heights)" in text
    assert "(m)" not in text and "m²" not in text
