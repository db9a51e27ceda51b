"""Safety of what is read back (issue 20, part 5): records, scene files and layouts are validated when read,
and every string is escaped where it reaches SVG, HTML or Markdown.

Each case reproduces a failure found on main 7356a96 (a hostile panorama id in ``floor_plan.svg``; ``x/../p0``
accepted by report; JSON nested 100,000 deep; a bow-tie ``floor_polygon`` giving exit 1 in fuse and report
and scored by evaluate; a 10,000-corner layout making report take 70 s and 5 GB) through the command line:
exit 2 with one line naming the file, the field and the rule, never exit 1, never a traceback.

One reconstruction (and its fusion) is built per module; each test corrupts a copy.
"""

from __future__ import annotations

import contextlib
import io
import json
import math
import shutil
import time
import warnings
import xml.etree.ElementTree as ET
from collections.abc import Callable
from html.parser import HTMLParser
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from layoutmvs.cli.main import main
from layoutmvs.eval.layout3d_eval import summarise
from layoutmvs.eval.markdown import md_cell
from layoutmvs.formats.folder import write_scene
from layoutmvs.formats.layout_io import write_horizonnet_json
from layoutmvs.formats.scene import Scene
from layoutmvs.formats.validate import MAX_CORNERS, check_polygon
from layoutmvs.fusion.polygons import at_most_corners

HOSTILE = "<img src=x onerror=alert(1)>"
DEEP = "[" * 100_000 + "]" * 100_000
BOWTIE = [[0.0, 0.0], [2.0, 2.0], [2.0, 0.0], [0.0, 2.0]]


# ---------------------------------------------------------------------------------------------- fixtures


@pytest.fixture(scope="module")
def base(scene_mem: Scene, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """``scene/``, ``layouts/``, ``pred/`` (reconstruct --method mono) and ``fused/`` (fuse of pred)."""
    root = tmp_path_factory.mktemp("records")
    write_scene(scene_mem, root / "scene")
    (root / "layouts").mkdir()
    for p in scene_mem.panoramas:
        write_horizonnet_json(p.layout, root / "layouts" / f"{p.id}.json")
    code, err = _run("reconstruct", root / "scene", "--out", root / "pred", "--layouts", root / "layouts",
                     "--method", "mono", "--no-progress")  # fmt: skip
    assert code == 0, err
    code, err = _run("fuse", root / "pred", "--out", root / "fused")
    assert code == 0, err
    return root


@pytest.fixture
def work(base: Path, tmp_path: Path) -> Path:
    """A copy of the module's scene, layouts, reconstruction and fusion to corrupt."""
    for name in ("scene", "layouts", "pred", "fused"):
        shutil.copytree(base / name, tmp_path / name)
    return tmp_path


# ---------------------------------------------------------------------------------------------- helpers


def _run(*argv: Any) -> tuple[int, str]:
    """``main(argv)`` in this process: ``(exit code, stderr)`` (warnings recorded, not raised)."""
    err = io.StringIO()
    with warnings.catch_warnings(record=True):
        warnings.simplefilter("always")
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
            try:
                code = main([str(a) for a in argv])
            except SystemExit as exc:
                code = exc.code if isinstance(exc.code, int) else 2
    return code, err.getvalue()


def _refused(code: int, err: str, *want: str) -> str:
    """Exit 2, one line, no traceback, naming every one of ``want``."""
    assert "Traceback" not in err, err
    assert code == 2, (code, err)
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1, err
    for w in want:
        assert w in lines[0], (w, lines[0])
    return lines[0]


def _commands(w: Path, pred: str = "pred") -> dict[str, list[Any]]:
    return {
        "fuse": ["fuse", w / pred, "--out", w / "out_fused"],
        "report": ["report", w / pred, "--out", w / "out_report"],
        "evaluate": ["evaluate", w / pred, w / "scene"],
    }


COMMANDS = ["fuse", "report", "evaluate"]


def _edit_json(path: Path, edit: Callable[[Any], Any]) -> None:
    data = json.loads(path.read_text())
    out = edit(data)
    path.write_text(json.dumps(data if out is None else out))


def _edit_record(w: Path, pid: str, edit: Callable[[dict], Any], pred: str = "pred") -> None:
    _edit_json(w / pred / "views" / f"{pid}.json", edit)


def _edit_summary(w: Path, edit: Callable[[dict], Any], pred: str = "pred") -> None:
    _edit_json(w / pred / "summary.json", edit)


def _rename(w: Path, old: str, new: str, pred: str = "pred") -> None:
    """Rename a panorama everywhere in a reconstruction: summary, identity, record and file names."""

    def summary(s: dict) -> None:
        for p in s["panoramas"] + s["scene_identity"]["panoramas"]:
            if p["id"] == old:
                p["id"] = new

    _edit_summary(w, summary, pred)
    views = w / pred / "views"
    rec = json.loads((views / f"{old}.json").read_text())
    rec["pano_id"] = new
    (views / f"{old}.json").unlink()
    (views / f"{new}.json").write_text(json.dumps(rec))
    (views / f"{old}.layout_depth.png").rename(views / f"{new}.layout_depth.png")


def _many_uv(n: int) -> list[list[float]]:
    u = (np.arange(n) + 0.5) / n
    return [pt for x in u for pt in ([float(x), 0.3], [float(x), 0.7])]


def _circle(n: int, r: float = 1.0) -> list[list[float]]:
    t = 2 * np.pi * np.arange(n) / n
    return [[float(1.5 + r * np.cos(a)), float(1.0 + r * np.sin(a))] for a in t]


class _Tags(HTMLParser):
    def __init__(self) -> None:
        super().__init__()
        self.tags: list[tuple[str, dict[str, str | None]]] = []

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        self.tags.append((tag, dict(attrs)))


def _check_page(text: str) -> None:
    """A page with no script, no event handler, every picture one of its own ``img/*.png``, ``img/*.jpg`` or
    ``img/*.svg`` (an SVG shown by ``<img>`` runs no script; :func:`_check_svg` checks the files too)."""
    assert HOSTILE not in text and "<img src=x" not in text
    parser = _Tags()
    parser.feed(text)
    parser.close()
    for tag, attrs in parser.tags:
        assert tag != "script", attrs
        assert not any(k.startswith("on") for k in attrs), (tag, attrs)
        if tag == "img":
            src = attrs.get("src") or ""
            assert src.startswith("img/") and src.endswith((".png", ".jpg", ".svg")) and ".." not in src, src


def _check_svg(folder: Path) -> None:
    """Every SVG of a report folder: well-formed XML with no script, no event handler, no foreign reference."""
    import xml.etree.ElementTree as ET

    for path in folder.rglob("*.svg"):
        text = path.read_text(encoding="utf-8")
        assert HOSTILE not in text and "<script" not in text.lower(), path
        for el in ET.fromstring(text).iter():
            assert not el.tag.endswith("script") and not el.tag.endswith("foreignObject"), (path, el.tag)
            assert not any(k.lower().startswith("on") for k in el.attrib), (path, el.attrib)
            href = el.attrib.get("href") or el.attrib.get("{http://www.w3.org/1999/xlink}href")
            assert href is None or href.startswith("#"), (path, href)


# ---------------------------------------------------------------------------------------------- hostile ids


@pytest.mark.parametrize("cmd", COMMANDS)
def test_a_hostile_id_everywhere_is_refused(work: Path, cmd: str):
    _rename(work, "p0", HOSTILE)
    _refused(*_run(*_commands(work)[cmd]), "summary.json", "scene_identity.panoramas[0].id", "invalid panorama id")
    assert not (work / "out_fused").exists() and not (work / "out_report").exists()


@pytest.mark.parametrize("cmd", COMMANDS)
def test_a_hostile_id_in_a_record_is_refused(work: Path, cmd: str):
    _edit_record(work, "p0", lambda r: r.update(pano_id=HOSTILE))
    _refused(*_run(*_commands(work)[cmd]), "views/p0.json", "pano_id", "invalid panorama id")


@pytest.mark.parametrize("cmd", COMMANDS)
def test_a_hostile_id_in_the_summary_is_refused(work: Path, cmd: str):
    _edit_summary(work, lambda s: s["panoramas"][1].update(id=HOSTILE))
    _refused(*_run(*_commands(work)[cmd]), "summary.json", "panoramas[1].id", "invalid panorama id")


@pytest.mark.parametrize("cmd", COMMANDS)
def test_a_record_must_hold_its_file_names_panorama(work: Path, cmd: str):
    _edit_record(work, "p0", lambda r: r.update(pano_id="p1"))  # a valid id, but not the file's
    _refused(*_run(*_commands(work)[cmd]), "views/p0.json", "pano_id", "'p1', not 'p0'")


@pytest.mark.parametrize("cmd", COMMANDS)
def test_a_path_as_id_is_refused(work: Path, cmd: str):
    def edit(s: dict) -> None:
        s["panoramas"][0]["id"] = s["scene_identity"]["panoramas"][0]["id"] = "x/../p0"

    _edit_summary(work, edit)
    _edit_record(work, "p0", lambda r: r.update(pano_id="x/../p0"))
    _refused(*_run(*_commands(work)[cmd]), "summary.json", "'x/../p0'", "invalid panorama id")


@pytest.mark.parametrize(
    ("edit", "want"),
    [
        (lambda s: s["panoramas"][0].update(id="p9"), "not in the summary's scene_identity"),
        (lambda s: s.update(failed=[{"id": "p0", "error": "x"}]), "listed twice"),
        (lambda s: s["scene_identity"]["panoramas"][1].update(id="P0"), "not unique (ignoring case)"),
        (lambda s: s.update(floor_consensus=[{"views": [1, 2]}]), "floor_consensus[0].views"),
        (lambda s: s.update(floor_consensus=[{"used": [HOSTILE]}]), "floor_consensus[0].used"),
        (lambda s: s.update(warnings=[{"x": 1}]), "'warnings' must be a list of strings"),
        (lambda s: s.update(method=["mono"]), "'method' must be a string"),
        (lambda s: s["scene_identity"]["panoramas"][0].update(image_size=[10**6, 2 * 10**6]), "image_size"),
    ],
    ids=["unknown", "twice", "case", "views-type", "used-hostile", "warnings", "method", "huge-size"],
)
def test_summary_fields_are_checked(work: Path, edit: Callable[[dict], Any], want: str):
    _edit_summary(work, edit)
    for cmd in ("report", "fuse"):  # report used to join these lists: exit 1 on a number
        _refused(*_run(*_commands(work)[cmd]), "summary.json", want)


@pytest.mark.parametrize(
    ("edit", "want"),
    [
        (lambda r: r.update(source_ids=[HOSTILE]), "source_ids"),
        (lambda r: r.update(source_ids=["p7"]), "source_ids: panorama 'p7' is not in"),
        (lambda r: r.update(fusion=[1]), "'fusion' must be a JSON object"),
        (lambda r: r.update(method=3), "'method' must be a string"),
        (lambda r: r["elements"][2].update(confidence=1.5), "'confidence' must be in [0, 1]"),
        (lambda r: r["elements"][2].update(confidence=-0.5), "'confidence' must be in [0, 1]"),
        (lambda r: r.update(camera_height=-1.0), "camera_height must be above 0"),
        (lambda r: r.update(ceiling_z=r["floor_z"] - 1), "must be above floor_z"),
        (lambda r: r.update(image_size=[64, 64]), "[H, 2H]"),
        (lambda r: r["T_world_cam"][0].__setitem__(0, 2.0), "not an SE(3) pose"),
        (lambda r: r.update(elements=r["elements"][:-1]), "elements for a 2D layout of"),
        (lambda r: r["layout"].update(uv=[]), "layout: 0 corner(s)"),
    ],
    ids=[
        "source-hostile",
        "source-unknown",
        "fusion",
        "method",
        "conf-high",
        "conf-low",
        "cam-h",
        "ceiling",
        "size",
        "pose",
        "elements",
        "empty-layout",
    ],  # fmt: skip
)
def test_record_fields_are_checked(work: Path, edit: Callable[[dict], Any], want: str):
    _edit_record(work, "p1", edit)
    for cmd in COMMANDS:
        _refused(*_run(*_commands(work)[cmd]), "views/p1.json", want)


# ---------------------------------------------------------------------------------------------- deep JSON


@pytest.mark.parametrize("which", ["summary.json", "views/p0.json", "views/p0.json:layout"])
def test_deep_json_in_a_reconstruction_is_refused(work: Path, which: str):
    path = work / "pred" / which.split(":")[0]
    if which.endswith(":layout"):
        path.write_text('{"pano_id": "p0", "layout": ' + DEEP + "}")
    else:
        path.write_text(DEEP)
    for cmd in COMMANDS:
        _refused(*_run(*_commands(work)[cmd]), path.name, "nested deeper than 64")


@pytest.mark.parametrize("which", ["scene.json", "layouts", "scene-layout"])
def test_deep_json_in_a_scene_or_layout_is_refused(work: Path, which: str):
    if which == "scene.json":
        (work / "scene" / "scene.json").write_text(DEEP)
        name = "scene.json"
    elif which == "layouts":
        (work / "layouts" / "p1.json").write_text(DEEP)
        name = "layouts/p1.json"
    else:
        (work / "scene" / "layout" / "p1.json").write_text(DEEP)
        name = "layout/p1.json"
    argv = ["reconstruct", work / "scene", "--out", work / "out", "--method", "mono", "--no-progress"]
    _refused(*_run(*argv, "--layouts", work / "layouts"), name, "nested deeper than 64")
    assert not (work / "out").exists()
    if which != "layouts":
        _refused(*_run("evaluate", work / "pred", work / "scene"), name, "nested deeper than 64")


def test_deep_json_in_a_fused_scene_layout_is_refused(work: Path):
    (work / "fused" / "scene_layout.json").write_text(DEEP)
    for cmd in ("report", "evaluate"):
        _refused(*_run(*_commands(work, "fused")[cmd]), "scene_layout.json", "nested deeper than 64")


# ---------------------------------------------------------------------------------------------- bow-ties


@pytest.mark.parametrize("cmd", COMMANDS)
def test_a_bowtie_floor_polygon_in_a_record_is_refused(work: Path, cmd: str):
    _edit_record(work, "p0", lambda r: r.update(floor_polygon=BOWTIE))
    line = _refused(*_run(*_commands(work)[cmd]), "views/p0.json", "'floor_polygon'", "self-intersects at (1, 1)")
    assert "must be simple" in line


@pytest.mark.parametrize("cmd", ["report", "evaluate"])
def test_a_bowtie_room_in_the_scene_is_refused(work: Path, cmd: str):
    bowtie = [[0, 0], [4, 4], [4, 0], [0, 4]]
    _edit_json(work / "scene" / "scene.json", lambda s: s["rooms"][0].update(floor_polygon=bowtie))
    argv = _commands(work)[cmd] + (["--scene", work / "scene"] if cmd == "report" else [])
    _refused(*_run(*argv), "scene.json", "rooms[0].floor_polygon", "self-intersects")


@pytest.mark.parametrize("cmd", ["report", "evaluate"])
def test_a_bowtie_fused_room_is_refused(work: Path, cmd: str):
    _edit_json(work / "fused" / "scene_layout.json", lambda s: s["rooms"][0].update(floor_polygon=BOWTIE))
    _refused(*_run(*_commands(work, "fused")[cmd]), "scene_layout.json", "rooms[0].floor_polygon", "self-intersects")


def test_a_bowtie_in_memory_is_refused_too():
    with pytest.raises(ValueError, match="floor_polygon: the polygon self-intersects at"):
        check_polygon(BOWTIE, "x.json: floor_polygon")
    with pytest.raises(ValueError, match="self-intersects"):
        check_polygon([[0, 0], [1, 0], [2, 0]], "p")  # collinear: no area, the ring folds back on itself
    repeated = [[0, 0], [1, 0], [1, 0], [1, 1], [0, 1]]
    assert check_polygon(repeated, "p").shape == (5, 2)  # a record's polygon may repeat a corner ...
    with pytest.raises(ValueError, match="repeats a corner"):
        check_polygon(repeated, "p", distinct=True)  # ... a scene's room may not


# ---------------------------------------------------------------------------------------------- many corners


@pytest.mark.parametrize("cmd", COMMANDS)
def test_a_10000_corner_layout_in_a_record_is_refused_quickly(work: Path, cmd: str):
    _edit_record(work, "p0", lambda r: r["layout"].update(uv=_many_uv(10_000)))
    t0 = time.perf_counter()
    _refused(*_run(*_commands(work)[cmd]), "views/p0.json", "10000 corners", f"{MAX_CORNERS} corners")
    assert time.perf_counter() - t0 < 5.0


@pytest.mark.parametrize("cmd", COMMANDS)
def test_a_10000_corner_floor_polygon_in_a_record_is_refused_quickly(work: Path, cmd: str):
    _edit_record(work, "p0", lambda r: r.update(floor_polygon=_circle(10_000)))
    t0 = time.perf_counter()
    _refused(*_run(*_commands(work)[cmd]), "views/p0.json", "'floor_polygon'", "10000 corners")
    assert time.perf_counter() - t0 < 5.0


def test_a_10000_corner_layout_file_is_refused_quickly(work: Path):
    (work / "layouts" / "p1.json").write_text(json.dumps({"uv": _many_uv(10_000)}))
    argv = ["reconstruct", work / "scene", "--out", work / "out", "--layouts", work / "layouts"]
    t0 = time.perf_counter()
    _refused(*_run(*argv, "--method", "mono", "--no-progress"), "layouts/p1.json", "10000 corners")
    assert time.perf_counter() - t0 < 5.0
    assert not (work / "out").exists()


def test_a_10000_corner_room_is_refused_quickly(work: Path):
    _edit_json(work / "scene" / "scene.json", lambda s: s["rooms"][0].update(floor_polygon=_circle(10_000, 100.0)))
    t0 = time.perf_counter()
    _refused(*_run("evaluate", work / "pred", work / "scene"), "scene.json", "rooms[0].floor_polygon", "10000 corners")
    assert time.perf_counter() - t0 < 5.0


def test_fused_rooms_stay_within_the_corner_bound():
    from shapely.geometry import Polygon

    jagged = Polygon([(math.cos(a) * (1 + 0.05 * (k % 2)), math.sin(a) * (1 + 0.05 * (k % 2)))
                      for k, a in enumerate(np.linspace(0, 2 * np.pi, 2000, endpoint=False))])  # fmt: skip
    out = at_most_corners(jagged, MAX_CORNERS)
    assert len(out.exterior.coords) - 1 <= MAX_CORNERS and out.is_valid
    assert abs(out.area - jagged.area) < 0.1 * jagged.area
    square = Polygon([(0, 0), (1, 0), (1, 1), (0, 1)])
    assert at_most_corners(square, MAX_CORNERS).equals(square)


# ---------------------------------------------------------------------------------------------- numbers


@pytest.mark.parametrize("token", ["NaN", "Infinity", "-Infinity", "1e300", "1" + "0" * 400])
@pytest.mark.parametrize("where", ["floor_polygon", "T_world_cam", "distance", "camera_height"])
def test_non_finite_or_huge_numbers_are_refused(work: Path, token: str, where: str):
    path = work / "pred" / "views" / "p2.json"
    rec = json.loads(path.read_text())
    if where == "floor_polygon":
        rec["floor_polygon"][0][0] = "@@"
    elif where == "T_world_cam":
        rec["T_world_cam"][0][3] = "@@"
    elif where == "distance":
        rec["elements"][3]["distance"] = "@@"
    else:
        rec["camera_height"] = "@@"
    path.write_text(json.dumps(rec).replace('"@@"', token))
    for cmd in ("fuse", "evaluate"):
        line = _refused(*_run(*_commands(work)[cmd]), "views/p2.json")
        assert any(w in line for w in ("not a finite number", "beyond", "finite")), line


def test_huge_coordinates_in_the_scene_are_refused(work: Path):
    _edit_json(work / "scene" / "scene.json", lambda s: s["panoramas"][0]["T_world_cam"][0].__setitem__(3, 1e300))
    _refused(*_run("evaluate", work / "pred", work / "scene"), "scene.json", "panoramas[0].T_world_cam", "beyond")
    _edit_json(work / "scene" / "scene.json", lambda s: s["rooms"][0].update(floor_z=1e300))
    _refused(*_run("evaluate", work / "pred", work / "scene"), "scene.json", "beyond")


# ---------------------------------------------------------------------------------------------- escaping


def test_hostile_scene_and_method_names_are_escaped(scene_mem: Scene, tmp_path: Path):
    """A scene named like markup, a method renamed in the summary: the SVG is XML, the page has no markup
    from them, the figures still draw (a ``$`` does not start matplotlib's math mode)."""
    scene = Scene(HOSTILE + " $\\frac{$", scene_mem.panoramas, scene_mem.rooms, scene_mem.metadata)
    root = write_scene(scene, tmp_path / "scene")
    pred, fused, report = tmp_path / "pred", tmp_path / "fused", tmp_path / "report"
    code, err = _run("reconstruct", root, "--out", pred, "--layouts", root / "layout", "--method", "mono",
                     "--no-progress")  # fmt: skip
    assert code == 0, err
    method = f"{HOSTILE}|`x`$\\frac{{$"

    def rename(s: dict) -> None:
        s["method"] = method
        s["warnings"] = [f"warning {HOSTILE}"]

    _edit_json(pred / "summary.json", rename)
    for rec in (pred / "views").glob("*.json"):
        _edit_json(rec, lambda r: r.update(method=method, layout_source=HOSTILE + "$\\frac{$"))
    code, err = _run("fuse", pred, "--out", fused)
    assert code == 0, err
    ET.fromstring((fused / "floor_plan.svg").read_text())
    assert json.loads((fused / "summary.json").read_text())["method"] == f"{method}+fusion"
    code, err = _run("report", fused, "--out", report, "--scene", root, "--compare", pred)
    assert code == 0, err
    text = (report / "index.html").read_text()
    _check_page(text)
    _check_svg(report)
    assert "&lt;img src=x onerror=alert(1)&gt;" in text
    assert sorted(p.name for p in (report / "img").iterdir())  # the figures were drawn


def test_markdown_tables_escape_every_cell():
    row = {"mean": {"depth_rmse": 0.1}, "method": "m"}
    names = [f"a|b\nc `d` {HOSTILE} [x](javascript:y)", "plain"]
    table = summarise([row, row], names=names)
    lines = table.splitlines()
    assert len(lines) == 4  # header, rule, two rows: no name added a row
    pipes = {ln.replace("\\|", "").count("|") for ln in lines}
    assert pipes == {7}, table  # no name added a column
    assert "<img" not in table and "\n" not in md_cell("a\nb") and "`d`" not in table
    assert "\\[x\\]" in table and md_cell("mvsnet_pf") == "mvsnet_pf"
