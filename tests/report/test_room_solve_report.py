"""The report's "Room solve" section (issue 22.4): each view's prior (dashed) and measured (solid) walls and the
room's shared planes, per room, with a table; one note without a room solve.

The drawn segments are checked against the records' planes read back as plain JSON (``n . X = d`` at both ends
of every line), not through the report's own readers.
"""

from __future__ import annotations

import json
import re
import shutil
from pathlib import Path

import numpy as np
import pytest

from layoutmvs.cli.main import main

ROOM_ID = '<b class="x">$\\alpha$ & co</b>'


@pytest.fixture(scope="module")
def solved(scene_mem, tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """A 3-view room (64 x 128, true 2D layouts) reconstructed with the photometric method and the room solve;
    its room id holds HTML and ``$`` characters."""
    from layoutmvs.formats.folder import write_scene
    from layoutmvs.formats.layout_io import write_horizonnet_json
    from layoutmvs.pipeline.config import ReconstructConfig
    from layoutmvs.pipeline.reconstruct import reconstruct_scene

    root = tmp_path_factory.mktemp("room_solve_report")
    scene = scene_mem  # the tiny scene of tests/conftest.py
    scene_dir = write_scene(scene, root / "scene")
    meta = json.loads((scene_dir / "scene.json").read_text())
    for p in meta["panoramas"]:
        p["room"] = ROOM_ID
    meta["rooms"][0]["id"] = ROOM_ID
    (scene_dir / "scene.json").write_text(json.dumps(meta))
    layouts = root / "layouts"
    layouts.mkdir()
    for p in scene.panoramas:
        write_horizonnet_json(p.layout, layouts / f"{p.id}.json")
    rec = root / "rec"
    reconstruct_scene(scene_dir, rec, ReconstructConfig(layouts_dir=str(layouts)), progress=False)
    return scene_dir, rec


def _text(html: str) -> str:
    return re.sub(r"<[^>]+>", " ", html)


def test_the_section_draws_each_room_and_escapes_its_name(solved: tuple[Path, Path], tmp_path: Path) -> None:
    from layoutmvs.report.build import write_report

    scene_dir, rec = solved
    result = write_report(rec, tmp_path / "rep", scene_dir=scene_dir, max_width=128)
    assert result.room_solve is True and "img/room_solve_0.png" in result.figures
    html = (tmp_path / "rep" / "index.html").read_text(encoding="utf-8")
    section = html[html.index('<section id="room-solve">') :]
    section = section[: section.index("</section>")]
    assert '<a href="#room-solve">Room solve</a>' in html and 'src="img/room_solve_0.png"' in section
    # the room's id, escaped on the page (never markup), and only escaped
    assert "Room &lt;b class=&quot;x&quot;&gt;$\\alpha$ &amp; co&lt;/b&gt;: views p0, p1, p2" in section
    assert ROOM_ID not in html and "<b " not in html
    # one table row per plane of the summary, each naming its views' elements with prior -> solved
    planes = json.loads((rec / "summary.json").read_text())["room_solve"][0]["planes"]
    rows = re.findall(r"<tr><td", section)
    assert len(rows) == len(planes)
    assert re.search(r"wall P2</td><td class=\"l\">p0, p1, p2</td>", section)
    assert re.search(r"p0 E\d: \d\.\d{3} -&gt; \d\.\d{3} \([+-]\d\.\d{3}\)", section)


def test_the_figure_title_never_starts_math_mode(solved: tuple[Path, Path], tmp_path: Path, monkeypatch) -> None:
    from layoutmvs.report import figures as F
    from layoutmvs.report.collect import load_reconstruction, room_solve_data
    from layoutmvs.report.room_plan import room_solve_section

    scene_dir, rec = solved
    saved = []
    real_save = F.save_figure
    monkeypatch.setattr(
        F, "save_figure", lambda fig, path, tight=False: saved.append(fig) or real_save(fig, path, tight)
    )
    data, why = room_solve_data(load_reconstruction(rec))
    assert data is not None and why == ""
    (tmp_path / "img").mkdir()
    room_solve_section(data, why, tmp_path / "img", {f"p{k}": ROOM_ID for k in range(3)})
    (fig,) = saved
    title = fig.axes[0].get_title()
    assert "\\$\\alpha\\$" in title  # matplotlib draws an escaped $ as $: no math mode
    assert (tmp_path / "img" / "room_solve_0.png").stat().st_size > 1000


def test_drawn_walls_lie_on_the_records_planes(solved: tuple[Path, Path]) -> None:
    """Measured walls on the records' world planes, prior walls at the prior distances from each camera, the
    room's planes on the summary's planes; every wall drawn once each way, consecutive walls meeting."""
    from layoutmvs.report import figures as F
    from layoutmvs.report.collect import load_reconstruction, room_solve_data
    from layoutmvs.report.room_plan import room_plans

    _, rec = solved
    records = {p.stem: json.loads(p.read_text()) for p in (rec / "views").glob("*.json")}
    group = json.loads((rec / "summary.json").read_text())["room_solve"][0]
    data, _ = room_solve_data(load_reconstruction(rec))
    (plan,) = room_plans(data)
    fig = F.new_figure(4, 4)
    lines = F.draw_room_solve(
        fig.add_subplot(),
        [(v.pano_id, v.colour, v.camera, v.prior, v.measured) for v in plan.views],
        [(f"P{p}", s, shared) for p, s, shared in plan.planes],
    )
    seen = {"measured": 0, "prior": 0, "plane": 0}
    prior_vs_measured = []
    for line in lines:
        xy = np.asarray(line.get_xydata(), dtype=np.float64)
        assert xy.shape == (2, 2)
        kind, *rest = line.get_gid().split(":")
        seen[kind] += 1
        if kind == "plane":
            pl = group["planes"][int(rest[0][1:])]
            assert pl["kind"] == "wall"
            n = np.asarray(pl["normal"])[:2]
            np.testing.assert_allclose(xy @ n, pl["offset"], atol=2e-5)
            continue
        pid, k = rest[0], int(rest[1])
        el = records[pid]["elements"][2 + k]
        n = np.asarray(el["normal"])
        assert abs(n[2]) < 1e-9
        t = np.asarray(records[pid]["T_world_cam"])[:3, 3]
        from_camera = (xy - t[:2]) @ n[:2]  # distance of both ends from the camera along the wall's normal
        if kind == "measured":
            np.testing.assert_allclose(xy @ n[:2], el["distance"], atol=1e-6)  # n . X = d, world
            np.testing.assert_allclose(from_camera, el["measured_distance"], atol=2e-6)
        else:
            np.testing.assert_allclose(from_camera, el["prior_distance"], atol=2e-6)
            prior_vs_measured.append(abs(el["prior_distance"] - el["measured_distance"]))
    walls = sum(len(r["elements"]) - 2 for r in records.values())
    assert seen == {"measured": walls, "prior": walls, "plane": group["walls"]}
    assert max(prior_vs_measured) > 1e-3  # the solve moved walls: prior and measured lines are told apart
    for v in plan.views:  # each view's walls close into its room (wall k ends where wall k + 1 starts)
        np.testing.assert_allclose(v.measured[:, 1], np.roll(v.measured[:, 0], -1, axis=0), atol=1e-6)


def test_without_room_solve_one_note(solved: tuple[Path, Path], tmp_path: Path, capsys) -> None:
    scene_dir, _ = solved
    rec = tmp_path / "rec"
    assert main(["reconstruct", str(scene_dir), "--out", str(rec), "--method", "mono", "--no-room-solve", "-q"]) == 0
    assert main(["report", str(rec), "--out", str(tmp_path / "rep")]) == 0
    capsys.readouterr()
    html = (tmp_path / "rep" / "index.html").read_text(encoding="utf-8")
    section = html[html.index('<section id="room-solve">') :]
    section = section[: section.index("</section>")]
    assert section.count('class="note"') == 1 and "no room solve in this reconstruction" in section
    assert "img/room_solve_" not in html and not list((tmp_path / "rep" / "img").glob("room_solve_*"))


def test_old_outputs_and_fused_folders(solved: tuple[Path, Path], tmp_path: Path, capsys) -> None:
    """Records without the fields (written before the room solve) give the note; a fused folder (whose records
    keep only the fused planes) is drawn from its source reconstruction while that exists."""
    from layoutmvs.report.collect import load_reconstruction, room_solve_data
    from layoutmvs.report.room_plan import room_solve_section

    scene_dir, rec = solved
    old = tmp_path / "old"
    shutil.copytree(rec, old)
    for p in (old / "views").glob("*.json"):
        r = json.loads(p.read_text())
        for el in r["elements"]:
            for key in ("prior_distance", "measured_distance", "views_used", "sharpness", "moved", "room_plane"):
                el.pop(key)
        p.write_text(json.dumps(r))
    data, why = room_solve_data(load_reconstruction(old))
    assert data is None and "no room-solve fields" in why
    assert room_solve_section(data, why, tmp_path).count('class="note"') == 1
    summary = json.loads((old / "summary.json").read_text())
    del summary["room_solve"]
    (old / "summary.json").write_text(json.dumps(summary))
    data, why = room_solve_data(load_reconstruction(old))
    assert data is None and "no room solve in this reconstruction" in why

    fused = tmp_path / "fused"
    assert main(["fuse", str(rec), "--out", str(fused)]) == 0
    capsys.readouterr()
    data, why = room_solve_data(load_reconstruction(fused))
    assert data is not None and data.folder == rec and "source reconstruction" in data.note
    gone = tmp_path / "gone"
    shutil.copytree(fused, gone)
    summary = json.loads((gone / "summary.json").read_text())
    summary["source_reconstruction"] = str(tmp_path / "no_such_folder")
    (gone / "summary.json").write_text(json.dumps(summary))
    data, why = room_solve_data(load_reconstruction(gone))
    assert data is None and "source reconstruction is gone" in why
