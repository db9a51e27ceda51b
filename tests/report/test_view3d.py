"""``layoutmvs view``: the interactive 3D page of a real fused folder (generate -> reconstruct -> fuse, in-process).

Default run: the page is one self-contained file (no external src / href, every script inline, a CSP that
forbids fetching), and the data it embeds and the figure it draws match the folder's rooms and records
(checked against ``scene_layout.json`` and the records, the room meshes closed with trimesh). The browser
test (slow: about 5 s) opens it in headless Chromium through tests/report/browser.py: no console error, no
request but the page itself, a screenshot that is not blank; it skips when Chromium is not installed.
"""

from __future__ import annotations

import dataclasses
import io
import json
import os
import sys
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pytest
import trimesh
from browser import chromium, load_page
from support import MonoFused, shoelace_area

from layoutmvs.cli.main import main
from layoutmvs.formats.reconstruction_io import read_reconstruction
from layoutmvs.io.outdir import read_manifest


@pytest.fixture(scope="module")
def folders(mono_fused: MonoFused, tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """One generated room, 3 panoramas at 64 x 128, `mono` on its true 2D layouts, fused (tests/conftest.py's
    ``mono_fused``, read-only); and its view page."""
    root = tmp_path_factory.mktemp("view")
    scene, rec, fused = mono_fused(4, "--tol", "0.3")
    assert main(["view", str(fused), "--out", str(root / "page")]) == 0
    return {"scene": scene, "rec": rec, "fused": fused, "page": root / "page"}


class _Tags(HTMLParser):
    """Every start tag with its attributes, and each script's text."""

    def __init__(self) -> None:
        super().__init__(convert_charrefs=True)
        self.tags: list[tuple[str, dict[str, str | None]]] = []
        self.scripts: list[tuple[dict[str, str | None], str]] = []
        self._in_script: dict[str, str | None] | None = None

    def handle_starttag(self, tag, attrs):
        self.tags.append((tag, dict(attrs)))
        if tag == "script":
            self._in_script = dict(attrs)
            self.scripts.append((self._in_script, ""))

    def handle_data(self, data):
        if self._in_script is not None:
            attrs, text = self.scripts[-1]
            self.scripts[-1] = (attrs, text + data)

    def handle_endtag(self, tag):
        if tag == "script":
            self._in_script = None


def _parse(index: Path) -> _Tags:
    parser = _Tags()
    parser.feed(index.read_text(encoding="utf-8"))
    parser.close()
    return parser


def _embedded(parser: _Tags) -> dict:
    (text,) = [t for a, t in parser.scripts if a.get("id") == "layoutmvs-view-data"]
    return json.loads(text)


def test_the_page_is_one_self_contained_file(folders) -> None:
    page = folders["page"]
    assert read_manifest(page)["layoutmvs_output"] == "view"
    assert sorted(p.name for p in page.iterdir()) == [".layoutmvs-output.json", "index.html"]
    parser = _parse(page / "index.html")
    links = [(tag, k, v) for tag, attrs in parser.tags for k, v in attrs.items() if k in ("src", "href", "srcset")]
    assert links == []  # nothing to load: no src, no href, no stylesheet link
    assert not [tag for tag, _ in parser.tags if tag in ("link", "iframe", "img", "object", "embed", "base")]
    csp = [a["content"] for tag, a in parser.tags if tag == "meta" and a.get("http-equiv") == "Content-Security-Policy"]
    assert csp and "default-src 'none'" in csp[0] and "connect-src" not in csp[0]
    bundle = [t for a, t in parser.scripts if not a]
    assert len(parser.scripts) == 3 and len(bundle) == 2
    assert len(bundle[0]) > 3_000_000 and "plotly.js" in bundle[0][:2000]  # plotly.js itself, inline
    assert "Plotly.newPlot" in bundle[1]


def test_the_embedded_data_and_the_figure_match_the_rooms_and_records(folders) -> None:
    data = _embedded(_parse(folders["page"] / "index.html"))
    rooms = json.loads((folders["fused"] / "scene_layout.json").read_text())["rooms"]
    assert data["written_by"] == "layoutmvs view" and data["units"] == "m" and data["fused_here"] is False
    assert [r["id"] for r in data["rooms"]] == [r["id"] for r in rooms]
    for got, room in zip(data["rooms"], rooms, strict=True):
        assert got["floor_polygon"] == room["floor_polygon"]
        assert (got["floor_z"], got["ceiling_z"]) == (room["floor_z"], room["ceiling_z"])
        assert got["area"] == pytest.approx(shoelace_area(room["floor_polygon"]))
    recon = read_reconstruction(folders["fused"])
    assert [v["id"] for v in data["views"]] == recon.ids == ["p0", "p1", "p2"]
    for got, rec in zip(data["views"], recon.views, strict=True):
        assert got["position"] == pytest.approx(rec.T_world_cam[:3, 3].tolist())
        assert got["heading"] == pytest.approx(rec.T_world_cam[:3, 0].tolist())
        assert np.allclose(got["floor_polygon"], np.asarray(rec.floor_polygon), rtol=0, atol=1e-12)
        assert got["camera_height"] == pytest.approx(rec.camera_height)
    traces = data["figure"]["data"]
    meshes = [t for t in traces if t["type"] == "mesh3d" and t["meta"]["layer"] == "rooms"]
    assert len(meshes) == len(rooms)
    for t, room in zip(meshes, rooms, strict=True):
        mesh = trimesh.Trimesh(np.c_[t["x"], t["y"], t["z"]], np.c_[t["i"], t["j"], t["k"]], process=False)
        assert mesh.is_watertight and mesh.is_winding_consistent
        height = room["ceiling_z"] - room["floor_z"]
        assert mesh.volume == pytest.approx(shoelace_area(room["floor_polygon"]) * height, rel=1e-9)
    cams = [t for t in traces if t.get("name") == "cameras"]
    assert len(cams) == 1 and cams[0]["text"] == ["1", "2", "3"]  # short labels; the page's table names them
    hovers = cams[0]["hovertext"]
    assert all(f"camera {k + 1}: {pid}<br>" in h for k, (pid, h) in enumerate(zip(recon.ids, hovers, strict=True)))
    assert np.allclose(np.c_[cams[0]["x"], cams[0]["y"], cams[0]["z"]], [v.position for v in recon.views])
    per_view = {t["meta"]["id"] for t in traces if t["meta"]["layer"] == "views"}
    assert per_view == set(recon.ids)
    # the layer buttons: "all" plus one per layer, each showing exactly that layer's traces
    buttons = data["figure"]["layout"]["updatemenus"][0]["buttons"]
    assert [b["label"] for b in buttons] == ["all", "rooms", "views", "cameras"]
    for b in buttons[1:]:
        assert b["args"][0]["visible"] == [t["meta"]["layer"] == b["label"] for t in traces]


def test_a_reconstruction_is_fused_for_the_page_and_names_are_escaped(folders, tmp_path: Path) -> None:
    from layoutmvs.fusion.formats import read_fused
    from layoutmvs.report.view3d import view_page

    assert main(["view", str(folders["rec"]), "--out", str(tmp_path / "v")]) == 0
    text = (tmp_path / "v" / "index.html").read_text(encoding="utf-8")
    assert "fused for this page" in text and _embedded(_parse(tmp_path / "v" / "index.html"))["fused_here"] is True
    evil = "</script><script>alert(1)</script><b>&"
    fused = read_fused(folders["fused"])
    fused = dataclasses.replace(fused, name=evil, rooms=[{**fused.rooms[0], "id": evil}])
    page = tmp_path / "evil.html"
    page.write_text(view_page(fused, plotly_js="/* plotly */"), encoding="utf-8")
    parser = _parse(page)
    assert len(parser.scripts) == 3 and "alert(1)" not in "".join(t for a, t in parser.scripts if not a)
    data = _embedded(parser)
    assert data["name"] == evil and data["rooms"][0]["id"] == evil  # the data keeps the name as it is
    room_trace = next(t for t in data["figure"]["data"] if t["type"] == "mesh3d")
    hover = room_trace["hovertext"]  # the legend numbers a long name; the hover text names it, escaped
    assert "<script>" not in hover and "&lt;/script&gt;" in hover and "<script>" not in room_trace["name"]


def _refused(capsys, where: Path, argv: list[str], expect: str) -> None:
    before = sorted(p.name for p in where.iterdir())
    code = main(["view", *argv])
    got = capsys.readouterr()
    assert code == 2 and got.out == ""
    assert len(got.err.strip().splitlines()) == 1 and expect in got.err, got.err
    assert sorted(p.name for p in where.iterdir()) == before


def test_bad_input_is_one_line_and_nothing_written(folders, tmp_path: Path, capsys, monkeypatch) -> None:
    out = str(tmp_path / "page")
    _refused(capsys, tmp_path, [str(folders["scene"]), "--out", out], "not a fused scene (no summary.json")
    _refused(capsys, tmp_path, [str(tmp_path / "nowhere"), "--out", out], "no such folder")
    _refused(capsys, tmp_path, [str(folders["fused"]), "--out", str(folders["fused"] / "v")], "inside")
    _refused(capsys, folders["page"].parent, [str(folders["fused"]), "--out", str(folders["page"])], "--overwrite")
    (tmp_path / "mine").mkdir()
    (tmp_path / "mine" / "notes.txt").write_text("keep me")
    _refused(capsys, tmp_path, [str(folders["fused"]), "--out", str(tmp_path / "mine"), "--overwrite"], "--out")
    assert (tmp_path / "mine" / "notes.txt").read_text() == "keep me"
    monkeypatch.setitem(sys.modules, "plotly", None)
    _refused(capsys, tmp_path, [str(folders["fused"]), "--out", out], "needs the optional extra 'view'")


def test_overwrite_replaces_a_page_view_wrote(folders, tmp_path: Path, capsys) -> None:
    out = tmp_path / "page"
    assert main(["view", str(folders["fused"]), "--out", str(out), "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["rooms"] == ["room0"] and result["views"] == ["p0", "p1", "p2"] and result["bytes"] > 3_000_000
    assert main(["view", str(folders["fused"]), "--out", str(out), "--overwrite"]) == 0


@pytest.mark.slow
@pytest.mark.skipif(chromium() is None, reason="Chromium is not installed (Debian: apt-get install chromium)")
def test_the_page_renders_in_chromium_without_errors(folders) -> None:
    from PIL import Image

    index = folders["page"] / "index.html"
    load = load_page(index, width=1200, max_height=1000)
    assert load.errors == [], load.errors
    assert load.requests == [index.resolve().as_uri()]  # nothing but the page itself
    shot = np.asarray(Image.open(io.BytesIO(load.screenshot)).convert("RGB")).astype(np.float64)
    keep = os.environ.get("LAYOUTMVS_SCREENSHOT_DIR")
    if keep:
        Path(keep).mkdir(parents=True, exist_ok=True)
        Image.fromarray(shot.astype(np.uint8)).save(Path(keep) / "view3d.png")
    assert shot.shape[0] >= 600 and shot.shape[1] >= 1000
    plot = shot[200:, 200:1000]  # the 3D scene (below the header, left of the legend)
    grey = plot.mean(axis=-1)
    assert grey.std() > 10, "the 3D view is blank"
    assert (grey < 100).mean() > 0.002  # dark pixels: the rooms' outlines and the cameras
    blue = (plot[..., 2] - plot[..., 0] > 15).mean()  # the translucent room meshes, the grid's blue-grey
    assert blue > 0.05
