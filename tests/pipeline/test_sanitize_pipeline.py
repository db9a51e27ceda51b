"""Messy layout files: ``reconstruct`` sanitizes them, says so, and fails only the view it cannot fix."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest

from layoutmvs.formats.layout_io import write_horizonnet_json
from layoutmvs.formats.reconstruction_io import record_path
from layoutmvs.formats.scene import Scene
from layoutmvs.layout.layout2d import Layout2D
from layoutmvs.pipeline.config import ReconstructConfig
from layoutmvs.pipeline.reconstruct import reconstruct_scene

HAS_PHOTOMETRIC = importlib.util.find_spec("layoutmvs.models.photometric") is not None


def _messy(layout: Layout2D) -> Layout2D:
    """``layout`` with a near-duplicate of corner 1 (0.0001 apart in normalised u), listed the other way round,
    and corner 0's floor row at the bottom pole (as tools that clip rows write them)."""
    c = layout.corners.copy()
    c[0, 2] = layout.height
    dup = c[1] + [0.0001 * layout.width, 0.1, -0.1]
    c = np.insert(c, 2, dup, axis=0)[::-1]
    return Layout2D(c, layout.height, layout.width)


@pytest.fixture(scope="module")
def messy_layouts(scene_mem: Scene, tmp_path_factory: pytest.TempPathFactory) -> Path:
    d = tmp_path_factory.mktemp("layouts")
    for p in scene_mem.panoramas:
        lay = p.layout
        write_horizonnet_json(_messy(lay) if p.id == "p1" else lay, d / f"{p.id}.json")
    return d


def _check(out: Path, summary: dict, scene_mem: Scene) -> None:
    assert summary["failed"] == []
    assert [p["id"] for p in summary["panoramas"]] == [p.id for p in scene_mem.panoramas]
    # the reader restores the order, and the layout then lifts at every working size: it is used as it is
    # (sanitizing repairs only what does not work; a network's valid layout is never rewritten)
    assert {p["id"]: p["layout_sanitized"] for p in summary["panoramas"]} == {"p0": False, "p1": False, "p2": False}
    for p in scene_mem.panoramas:
        rec = json.loads(record_path(out, p.id).read_text())
        n = p.layout.num_corners + (1 if p.id == "p1" else 0)
        assert len(rec["layout"]["uv"]) == 2 * n and len(rec["elements"]) == 2 + n
        assert "layout_sanitized" not in rec


def test_a_layout_that_does_not_lift_is_sanitized_by_the_pipeline(scene_mem: Scene) -> None:
    """A network or tool layout in the reverse order with a near-duplicate corner does not lift as it is."""
    from layoutmvs.pipeline.reconstruct import _sanitized

    lay = scene_mem.panoramas[1].layout
    c = lay.corners
    messy = Layout2D(np.insert(c, 2, c[1] + [0.0001 * lay.width, 0, 0], axis=0)[::-1].copy(), lay.height, lay.width)
    clean, report, error = _sanitized(messy, "p1", "the network", 64)
    assert error is None and report["changed"] and report["reordered"] and len(report["merged_corners"]) == 1
    assert clean.num_corners == lay.num_corners
    same, none, _ = _sanitized(lay, "p1", "the network", 64)
    assert same is lay and none is None


@pytest.mark.parametrize(
    "method, options",
    [
        ("mono", {}),
        pytest.param(
            "photometric",
            {"height": 32, "num_hypotheses": 16, "refine_hypotheses": 4},
            marks=pytest.mark.skipif(not HAS_PHOTOMETRIC, reason="no photometric model"),
        ),
    ],
)
def test_messy_layout_file_reconstructs_every_view(
    scene_dir: Path, scene_mem: Scene, messy_layouts: Path, tmp_path: Path, method: str, options: dict
) -> None:
    out = tmp_path / method
    config = ReconstructConfig(method=method, layouts_dir=messy_layouts, options=options)
    summary = reconstruct_scene(scene_dir, out, config, progress=False).summary.to_json()
    _check(out, summary, scene_mem)


def test_a_self_crossing_layout_is_repaired_not_lost(scene_dir: Path, scene_mem: Scene, tmp_path: Path) -> None:
    """Occluded corners keep their order; one that makes the floor polygon cross itself used to fail its view:
    it is now repaired as the star-shaped room through its corners, and the record and summary say so."""
    d = tmp_path / "layouts"
    d.mkdir()
    for p in scene_mem.panoramas:
        lay = p.layout
        if p.id == "p1":
            c = lay.corners.copy()
            c[[1, 2]] = c[[2, 1]]
            lay = Layout2D(c, lay.height, lay.width, occluded=np.eye(len(c), dtype=bool)[1])
        write_horizonnet_json(lay, d / f"{p.id}.json")
    out = tmp_path / "out"
    summary = reconstruct_scene(
        scene_dir, out, ReconstructConfig(method="mono", layouts_dir=d), progress=False
    ).summary.to_json()
    assert [p["id"] for p in summary["panoramas"]] == ["p0", "p1", "p2"] and summary["failed"] == []
    assert {p["id"]: p["layout_repaired"] for p in summary["panoramas"]} == {"p0": False, "p1": True, "p2": False}
    rec = json.loads(record_path(out, "p1").read_text())
    assert rec["layout_repaired"]["method"] == "star" and rec["layout_sanitized"]["repaired"] == rec["layout_repaired"]
    assert any("'p1'" in w and "star-shaped" in w for w in summary["warnings"])
    # the repaired room has the true layout's corners (same longitudes), only their order was wrong
    true_u = np.sort(scene_mem.panoramas[1].layout.corners[:, 0] / 128.0)
    got_u = np.sort(np.asarray(rec["layout"]["uv"])[0::2, 0])
    np.testing.assert_allclose(got_u, true_u, atol=1e-4)


def test_unusable_layout_fails_that_view_only(scene_dir: Path, scene_mem: Scene, tmp_path: Path) -> None:
    """Three corners of which two are one (0.01 % of the width apart) are no room: that view fails, the others are
    written."""
    d = tmp_path / "layouts"
    d.mkdir()
    for p in scene_mem.panoramas:
        lay = p.layout
        if p.id == "p1":
            c = lay.corners[:3].copy()
            c[2] = c[1] + [0.0001 * lay.width, 0.0, 0.0]
            lay = Layout2D(c, lay.height, lay.width)
        write_horizonnet_json(lay, d / f"{p.id}.json")
    out = tmp_path / "out"
    summary = reconstruct_scene(
        scene_dir, out, ReconstructConfig(method="mono", layouts_dir=d), progress=False
    ).summary.to_json()
    assert [p["id"] for p in summary["panoramas"]] == ["p0", "p2"]
    assert [f["id"] for f in summary["failed"]] == ["p1"]
    err = summary["failed"][0]["error"]
    assert err.startswith("panorama 'p1': unusable 2D layout (from the layout file): layout: ") and "\n" not in err
    assert json.loads(record_path(out, "p1").read_text())["status"] == "failed"
