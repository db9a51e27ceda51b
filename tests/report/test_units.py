"""A capture whose poses are in camera heights is reported in camera heights, never in metres (issue 21.6),
and the page names folders relative to itself (never a hidden staging folder)."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from layoutmvs.cli.main import main


@pytest.fixture()
def capture(scene_dir: Path, mono_rec: Path) -> tuple[Path, Path]:
    """The tiny scene and its ``reconstruct --method mono --layouts`` (tests/conftest.py; read-only)."""
    return scene_dir, mono_rec


def _page(rec: Path, scene_dir: Path, out: Path) -> str:
    assert main(["report", str(rec), "--scene", str(scene_dir), "--out", str(out)]) == 0
    return (out / "index.html").read_text(encoding="utf-8")


@pytest.fixture(scope="module")
def metric_report(scene_dir: Path, mono_rec: Path, tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, list[str]]:
    """``report REC --scene SCENE --out <tmp>/report`` of the metric tiny scene, once for the two tests that read
    it: the folder it was written in, and every string its pictures drew (see :func:`_drawn_texts`)."""
    root = tmp_path_factory.mktemp("metric_report")
    with pytest.MonkeyPatch.context() as mp:
        texts = _drawn_texts(mp)
        _page(mono_rec, scene_dir, root / "report")
    return root, texts


def test_metres_by_default(metric_report: tuple[Path, list[str]]) -> None:
    root, _ = metric_report
    html = (root / "report" / "index.html").read_text(encoding="utf-8")
    assert "lengths in m" in html and "camera height (m)" in html and "camera heights" not in html
    # folders are named relative to the page
    assert "reconstruction: ../" in html and str(root) not in re.sub(r"<[^>]+>", "", html).split("scene:")[0]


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
    from layoutmvs.formats.folder import read_scene
    from layoutmvs.report.build import write_report
    from layoutmvs.text import SHORT_UNIT_LEGEND

    assert read_scene(other, load_images=False).units == units  # both formats read as the capture's unit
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


def test_metric_pictures_say_metres(metric_report: tuple[Path, list[str]]) -> None:
    _, texts = metric_report  # write_report(rec, <tmp>/report, scene_dir=scene_dir), drawn once for the module
    assert any(re.search(r"camera height \d\.\d{3} m$", t) for t in texts)
    assert any(re.fullmatch(r"\d+\.\d\d m", t) for t in texts) and not any("camera heights" in t for t in texts)
