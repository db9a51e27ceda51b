"""A capture whose poses are in camera heights is reported in camera heights, never in metres (issue 21.6),
and the page names folders relative to itself (never a hidden staging folder)."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from layoutmvs.cli.main import main
from layoutmvs.formats.folder import write_scene
from layoutmvs.formats.layout_io import write_horizonnet_json
from layoutmvs.synthetic.generate import GeneratorConfig, generate_scene


@pytest.fixture(scope="module")
def capture(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    root = tmp_path_factory.mktemp("units")
    scene = generate_scene(0, 0, GeneratorConfig(preset="textured", height=64, views_min=3, views_max=3))
    scene_dir = write_scene(scene, root / "scene")
    layouts = root / "layouts"
    layouts.mkdir()
    for p in scene.panoramas:
        write_horizonnet_json(p.layout, layouts / f"{p.id}.json")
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


def _drawn_texts(monkeypatch) -> list[str]:
    """Every string handed to matplotlib in the pictures saved from now on (collected from each figure's Text
    objects as it is saved)."""
    from matplotlib.text import Text

    import layoutmvs.report.figures as F

    seen: list[str] = []
    save = F.save_figure

    def collect(fig, path, tight=False):
        seen.extend(t.get_text() for t in fig.findobj(Text) if t.get_text())
        return save(fig, path, tight)

    monkeypatch.setattr(F, "save_figure", collect)
    return seen


@pytest.mark.parametrize(
    ("where", "units", "word"),
    [("metadata", "camera-heights", "camera heights"), ("top", "camera-heights", "camera heights")],
)
def test_every_picture_length_has_the_scene_s_unit(
    capture: tuple[Path, Path], tmp_path: Path, monkeypatch, where: str, units: str, word: str
) -> None:
    """Titles (`camera height 0.982 camera heights`), floor-plan wall labels (`1.58 ch`, explained in the
    legend), axis labels: no picture of a capture in camera heights says m; the units read from scene.json's
    top-level `units` (format v2) or its metadata (older captures)."""
    scene_dir, rec = capture
    meta = json.loads((scene_dir / "scene.json").read_text())
    meta["metadata"].pop("units", None)
    if where == "metadata":  # format version 1: "m" at the top, the capture's units in metadata
        meta.update(version=1, units="m")
        meta["metadata"]["units"] = units
    else:  # format version 2: the one field at the top
        meta.update(version=2, units=units)
    other = tmp_path / "scene"
    import shutil

    shutil.copytree(scene_dir, other)
    (other / "scene.json").write_text(json.dumps(meta, indent=2))
    from layoutmvs.report.build import write_report
    from layoutmvs.text import SHORT_UNIT_LEGEND, units_of

    assert units_of(meta) == units
    texts = _drawn_texts(monkeypatch)
    write_report(rec, tmp_path / "report", scene_dir=other)
    assert texts, "no picture drawn"
    metres = [t for t in texts if re.search(r"\d m\b|\(m\)|\bm²", t)]
    assert metres == [], metres
    assert any(re.search(rf"camera height \d\.\d{{3}} {word}", t) for t in texts)
    assert any(re.fullmatch(r"\d+\.\d\d ch", t) for t in texts)  # wall labels, short
    assert any(SHORT_UNIT_LEGEND.split()[0] in t and "camera" in t for t in texts)  # ...explained in the legend
    text = re.sub(r"<[^>]+>", " ", (tmp_path / "report" / "index.html").read_text(encoding="utf-8"))
    assert "(m)" not in text and not re.search(r"\d m\b", text)


def test_metric_pictures_say_metres(capture: tuple[Path, Path], tmp_path: Path, monkeypatch) -> None:
    scene_dir, rec = capture
    from layoutmvs.report.build import write_report

    texts = _drawn_texts(monkeypatch)
    write_report(rec, tmp_path / "report", scene_dir=scene_dir)
    assert any(re.search(r"camera height \d\.\d{3} m$", t) for t in texts)
    assert any(re.fullmatch(r"\d+\.\d\d m", t) for t in texts) and not any("camera heights" in t for t in texts)
