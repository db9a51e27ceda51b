"""``layoutmvs report``: the page of a reconstruction, opened in a real browser (headless Chromium).

The browser tests load ``index.html`` through the DevTools protocol (tests/report/browser.py) and
require no console error, no uncaught exception, no failed load, every image shown, nothing asked of
the network, and a screenshot that is not blank. They skip when Chromium is not installed
(``apt-get install chromium``). ``LAYOUTMVS_SCREENSHOT_DIR=DIR`` keeps a copy of each screenshot.
"""

from __future__ import annotations

import io
import json
import os
import re
import shutil
from pathlib import Path

import numpy as np
import pytest
from browser import chromium, load_page
from support import write_pair_poses

from layoutmvs.cli.main import main
from layoutmvs.io.outdir import read_manifest

SHARED = Path(__file__).resolve().parents[2].parent / "shared" / "fixtures" / "real" / "zind_pair_1050"
needs_chromium = pytest.mark.skipif(
    chromium() is None, reason="Chromium is not installed (Debian: apt-get install chromium); browser test skipped"
)


@pytest.fixture(scope="module")
def demo(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A tiny demo (1 room, 2 panoramas at 128 x 256, two methods, photometric fused), with its reports."""
    from layoutmvs.pipeline.demo import compare_methods

    out = tmp_path_factory.mktemp("demo") / "out"
    compare_methods(
        out,
        rooms=1,
        views=(2, 2),
        height=128,
        methods=("mono-sp", "photometric"),
        fuse=("photometric",),
        progress=False,
    )
    return out


@pytest.fixture(scope="module")
def other_scene(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Another generated scene (not the demo's)."""
    other = tmp_path_factory.mktemp("other")
    argv = ["generate", "--out", str(other), "--scenes", "1", "--height", "128", "--seed", "5", "--no-progress"]
    assert main(argv + ["--views-min", "2", "--views-max", "2"]) == 0
    return next(p for p in other.iterdir() if (p / "scene.json").is_file())


def _resources(index: Path) -> list[str]:
    text = index.read_text(encoding="utf-8")
    return re.findall(r'(?:src|href)="([^"#][^"]*)"', text)


def _check_static(index: Path) -> None:
    """Every src / href is a relative file that exists inside the report folder; no script, no URL."""
    text = index.read_text(encoding="utf-8")
    assert "<script" not in text.lower()
    root = index.parent.resolve()
    for ref in _resources(index):
        if ref.startswith("data:"):
            continue
        assert "://" not in ref and not ref.startswith("/"), f"{index}: {ref!r} is not a relative path"
        target = (index.parent / ref).resolve()
        assert target.is_file(), f"{index}: {ref!r} is missing"
        assert root in target.parents, f"{index}: {ref!r} lies outside the report"


def _check_in_browser(index: Path, name: str) -> np.ndarray:
    from PIL import Image

    load = load_page(index)
    assert load.errors == [], load.errors
    root = index.parent.resolve().as_uri()
    outside = [u for u in load.requests if not u.startswith(root) and not u.startswith("data:")]
    assert outside == [], f"the page asked for {outside}"
    pictures = (".png", ".jpg")
    images = [u for u in load.requests if u.endswith(pictures)]
    assert len(images) == len([r for r in _resources(index) if r.endswith(pictures)]) > 0
    shot = np.asarray(Image.open(io.BytesIO(load.screenshot)).convert("RGB"))
    keep = os.environ.get("LAYOUTMVS_SCREENSHOT_DIR")
    if keep:
        Path(keep).mkdir(parents=True, exist_ok=True)
        Image.fromarray(shot).save(Path(keep) / f"{name}.png")
    assert shot.shape[0] > 2000 and shot.shape[1] >= 1000  # the whole page, not one screen
    grey = shot.mean(axis=-1)
    assert grey.std() > 20, "the screenshot is blank"
    assert (grey < 128).mean() > 0.02  # dark pixels: text, lines, photographs
    return shot


def test_demo_writes_a_report_of_each_scene(demo: Path):
    index = demo / "report" / "scene_00000" / "index.html"
    assert index.is_file() and (demo / "report" / "index.html").is_file()
    assert read_manifest(index.parent)["layoutmvs_output"] == "report"
    _check_static(index)
    _check_static(demo / "report" / "index.html")
    text = index.read_text(encoding="utf-8")
    for pid in ("p0", "p1"):
        assert f'src="img/view_{pid}_layout.jpg"' in text  # over the photograph: JPEG
        for kind in ("cost", "error"):  # photometric: cost curves; generated scene: the truth
            assert f'src="img/view_{pid}_{kind}.png"' in text
        assert f'src="img/compare_{pid}.jpg"' in text
    for fig in ("floor_plan", "mesh", "error_histogram", "compare_histogram", "compare_floor_plan"):
        assert f'src="img/{fig}.png"' in text
    assert "photometric+fusion" in text and "mono-sp" in text and "depth RMSE" in text


def test_element_distances_and_the_metrics_shown_match_the_records(demo: Path):
    from layoutmvs.eval.layout3d_eval import evaluate_reconstruction
    from layoutmvs.formats.reconstruction_io import read_reconstruction
    from layoutmvs.report.collect import cost_curves, element_camera_distances

    rec_dir = demo / "pred" / "photometric" / "scene_00000"
    for rec in read_reconstruction(rec_dir).views:
        d = element_camera_distances(rec)
        assert d[1] == pytest.approx(rec.camera_height, abs=1e-6)  # the floor's distance is the camera height
        cam_z = rec.T_world_cam[2, 3]
        assert d[0] == pytest.approx(rec.ceiling_z - cam_z, abs=1e-6)
        curves = cost_curves(rec)
        assert curves is not None and len(curves) == len(rec.elements)
        for k, c in enumerate(curves):  # a measured element's distance lies inside its curve's hypotheses
            if c is not None and rec.elements[k].measured:
                assert c[0].min() <= d[k] * 1.05 and d[k] <= c[0].max() * 1.05
    text = (demo / "report" / "scene_00000" / "index.html").read_text(encoding="utf-8")
    ev = evaluate_reconstruction(demo / "fused" / "photometric" / "scene_00000", demo / "scenes" / "scene_00000")
    assert f"{ev['mean']['depth_rmse']:.3f}" in text


@needs_chromium
def test_demo_report_opens_in_chromium(demo: Path):
    _check_in_browser(demo / "report" / "scene_00000" / "index.html", "demo_report")


def test_report_command_and_its_errors(
    demo: Path, other_scene: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
):
    rec = demo / "pred" / "photometric" / "scene_00000"
    scene = demo / "scenes" / "scene_00000"
    out = tmp_path / "rep"
    assert main(["report", str(rec), "--scene", str(scene), "--out", str(out)]) == 0
    assert (out / "index.html").is_file() and read_manifest(out)["layoutmvs_output"] == "report"
    _check_static(out / "index.html")
    capsys.readouterr()

    def one_line_error(argv: list[str], *words: str) -> None:
        assert main(argv) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1, err
        for w in words:
            assert w in err, err

    # an existing REPORT_DIR without --overwrite; with it, replaced
    one_line_error(["report", str(rec), "--out", str(out)], "--overwrite")
    assert main(["report", str(rec), "--scene", str(scene), "--out", str(out), "--overwrite"]) == 0
    # a folder that is not a reconstruction
    one_line_error(["report", str(scene), "--out", str(tmp_path / "r2")], "not a reconstruction")
    (tmp_path / "empty").mkdir()
    one_line_error(["report", str(tmp_path / "empty"), "--out", str(tmp_path / "r2")], "not a reconstruction")
    # a scene that does not match it
    capsys.readouterr()
    one_line_error(["report", str(rec), "--scene", str(other_scene), "--out", str(tmp_path / "r3")], "differs")
    assert not (tmp_path / "r2").exists() and not (tmp_path / "r3").exists()
    # --overwrite never replaces what is not a report, nor an input
    one_line_error(["report", str(rec), "--out", str(demo / "pred" / "mono-sp"), "--overwrite"], "demo")
    one_line_error(["report", str(rec), "--out", str(rec / "report")], "inside the input")


def test_compare_must_be_of_the_same_scene(demo: Path, other_scene: Path, tmp_path: Path):
    from layoutmvs.pipeline.config import ReconstructConfig
    from layoutmvs.pipeline.reconstruct import reconstruct_scene
    from layoutmvs.report.build import write_report

    reconstruct_scene(other_scene, tmp_path / "other_rec", ReconstructConfig(method="mono"), progress=False)
    with pytest.raises(ValueError, match="another scene|differs from scene"):
        write_report(
            demo / "pred" / "photometric" / "scene_00000",
            tmp_path / "rep",
            compare=[tmp_path / "other_rec"],
        )
    assert not (tmp_path / "rep").exists()


def test_without_a_scene_the_page_says_so_and_still_draws(demo: Path, tmp_path: Path):
    from layoutmvs.report.build import write_report

    src = demo / "pred" / "photometric" / "scene_00000"
    rec = tmp_path / "rec"
    shutil.copytree(src, rec)
    summary = json.loads((rec / "summary.json").read_text())
    summary["scene"] = str(tmp_path / "gone")
    (rec / "summary.json").write_text(json.dumps(summary))
    result = write_report(rec, tmp_path / "rep")
    assert not result.ground_truth and result.index == str(tmp_path / "rep" / "index.html")
    text = (tmp_path / "rep" / "index.html").read_text(encoding="utf-8")
    assert "pass --scene" in text and "view_p0_layout.jpg" in text and "view_p0_error.png" not in text
    assert result.panoramas == ["p0", "p1"] and "view_p0_layout.jpg" in " ".join(result.figures)


@pytest.mark.slow
@pytest.mark.skipif(not SHARED.is_dir(), reason="the real fixtures (../shared/fixtures/real) are absent")
@needs_chromium
def test_zind_pair_report_opens_in_chromium(tmp_path: Path):
    """zind_pair_1050 as the README does it: import poses, reconstruct (photometric), report."""
    write_pair_poses(tmp_path / "poses.json")
    scene, rec, rep = tmp_path / "scene", tmp_path / "rec", tmp_path / "report"
    assert main(["import", "poses", str(SHARED), str(tmp_path / "poses.json"), "--out", str(scene)]) == 0
    assert main(["reconstruct", str(scene), "--out", str(rec), "--no-progress"]) == 0
    assert main(["report", str(rec), "--out", str(rep)]) == 0  # the scene is found from the summary
    _check_static(rep / "index.html")
    text = (rep / "index.html").read_text(encoding="utf-8")
    for pid in ("floor_01_partial_room_08_pano_18", "floor_01_partial_room_05_pano_12"):
        assert f"img/view_{pid}_layout.jpg" in text and f"img/view_{pid}_cost.png" in text
    assert "camera-heights" in text or "camera heights" in text
    _check_in_browser(rep / "index.html", "zind_pair_1050_report")


def test_the_demo_reports_name_final_folders_and_link_the_results(demo: Path):
    """No page names the staging folder the demo was built in (its 3D-view line is relative to the page), and
    the index links the scenes, the metrics table and reconstruction.png (copied beside it)."""
    for index in (demo / "report").rglob("*.html"):
        assert ".tmp-" not in index.read_text(encoding="utf-8"), index
    text = (demo / "report" / "scene_00000" / "index.html").read_text(encoding="utf-8")
    assert "layoutmvs view ../../fused/photometric/scene_00000 --out DIR" in text
    top = (demo / "report" / "index.html").read_text(encoding="utf-8")
    for name in ("scene_00000/index.html", "table.md", "reconstruction.png"):
        assert f'href="{name}"' in top and (demo / "report" / name).is_file()
    assert (demo / "report" / "table.md").read_text() == (demo / "table.md").read_text()
