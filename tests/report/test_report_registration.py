"""The report's "Registration" section (issue 33.5): the components, the pose graph over the plan and each kept
pair's evidence (B seen from A through the floor) of a scene ``layoutmvs register`` wrote; one note for a
``registration.json`` that cannot be read, no section without one.

The warp is checked independently: A's floor pixels are found from the true room (the world floor polygon and
A's true pose, not the warp's code), and at the true relative pose the warped picture agrees with A there far
better than at a pose half a camera height off.
"""

from __future__ import annotations

import html as html_lib
import json
import math
import re
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch
from PIL import Image
from register_fixtures import relative_truth

from layoutmvs.synthetic.generate import GeneratorConfig

#: three views of one textured room at 128 x 256
THREE_VIEWS = GeneratorConfig(preset="textured", height=128, views_min=3, views_max=3)


@pytest.fixture(scope="module")
def registered(tmp_path_factory: pytest.TempPathFactory):
    """``(scene in memory, registered scene folder, its reconstruction)``: three synthetic panoramas written as
    PNGs with their true layouts (HorizonNet JSON), ``lm.register`` (given layouts: the layouts' pair step),
    then ``reconstruct --method mono --layouts`` of the scene it wrote."""
    import layoutmvs as lm
    from layoutmvs.cli.main import main
    from layoutmvs.formats.layout_io import write_horizonnet_json
    from layoutmvs.synthetic.generate import generate_scene

    root = tmp_path_factory.mktemp("registration_report")
    scene = generate_scene(0, 0, THREE_VIEWS)
    panos, lays = root / "panos", root / "layouts"
    panos.mkdir()
    lays.mkdir()
    for p in scene.panoramas:
        Image.fromarray(p.image).save(panos / f"{p.id}.png")
        write_horizonnet_json(p.layout, lays / f"{p.id}.json")
    reg = lm.register(panos, root / "scene", layouts_dir=str(lays))
    assert not reg.unregistered
    rec = root / "rec"
    argv = ["reconstruct", str(root / "scene"), "--out", str(rec), "--layouts", str(lays), "--method", "mono"]
    assert main([*argv, "--no-progress"]) == 0
    return scene, root / "scene", rec


def _section(html: str) -> str:
    start = html.index('<section id="registration">')
    return html[start : html.index("</section>", start)]


def test_the_report_shows_the_registration(registered, tmp_path: Path) -> None:
    from layoutmvs.report.build import write_report

    _, scene_dir, rec = registered
    result = write_report(rec, tmp_path / "rep", scene_dir=scene_dir, max_width=256)
    assert result.notes == []
    data = json.loads((scene_dir / "registration.json").read_text())
    kept = [p for p in data["pairs"] if p["status"] == "kept"]
    assert len(kept) == 3  # three views of one room: every pair
    assert "img/registration_graph.png" in result.figures
    for k in range(len(kept)):
        assert f"img/registration_pair_{k}.png" in result.figures
        with Image.open(tmp_path / "rep" / "img" / f"registration_pair_{k}.png") as im:
            assert im.format == "PNG" and im.width <= 512
    html = (tmp_path / "rep" / "index.html").read_text(encoding="utf-8")
    assert '<a href="#registration">Registration</a>' in html
    sec = _section(html)
    text = html_lib.unescape(re.sub(r"\s+", " ", re.sub(r"<[^>]+>", " ", sec)))
    assert "3 of 3 panoramas registered" in text and "1 component(s) of 3 panoramas" in text
    assert "units camera heights" in text and "per panorama" in text
    assert "the layouts' own pair step" in text  # given layouts: how every pair was accepted
    for p in kept:  # each pair's numbers beside its picture
        assert f"{p['a']} - {p['b']}" in text and f"{p['margin']:.3f}" in text
    assert 'src="img/registration_graph.png"' in sec


def test_the_pose_graph_places_the_cameras_as_the_file_records_them(tmp_path: Path) -> None:
    """Two components laid along +x (``offset_x``), metres (``x``, ``y`` in camera heights times the height),
    a dropped pair dashed and an unregistered panorama listed; every acceptance drawn in its own style."""
    from layoutmvs.report.registration import acceptance, pose_graph_figure, read_registration, registration_section

    def pano(pid, comp, x=None, y=None):
        if comp is None:
            return {"id": pid, "registered": False, "component": None, "why": "no pair passed <the verification>"}
        return {"id": pid, "registered": True, "component": comp, "x": x, "y": y, "yaw_deg": 10.0}

    def pair(a, b, status, why, kind="same-room"):
        hyp = {"yaw_deg": 5.0, "t": [1.0, 0.0], "floor_z": 3.2}
        return {"a": a, "b": b, "status": status, "kind": kind, "why": why, "score": 0.5, "margin": 0.2,
                "ratio": 2.0, "hypotheses": [hyp]}  # fmt: skip

    rec = {
        "written_by": "layoutmvs register", "version": 1, "units": "m", "camera_height": 1.5,
        "components": [{"id": 0, "panoramas": ["a", "b", "c"], "offset_x": 0.0},
                       {"id": 1, "panoramas": ["d", "e"], "offset_x": 9.0}],
        "panoramas": [pano("a", 0, 0.0, 0.0), pano("b", 0, 1.0, 0.0), pano("c", 0, 1.0, 1.0),
                      pano("d", 1, 0.0, 0.0), pano("e", 1, -1.0, 0.5), pano("x", None)],
        "unregistered": ["x"],
        "pairs": [pair("a", "b", "kept", "accepted"), pair("b", "c", "kept", "accepted (floor search)"),
                  pair("a", "c", "kept", "accepted (floor search, the loop a-b-c closes)"),
                  pair("d", "e", "kept", "accepted (floor search, the layouts agree)"),
                  pair("a", "d", "kept", "accepted (floor search, an open floor beyond the layouts)"),
                  pair("c", "e", "kept", "accepted (cross-room)", "cross-room"),
                  pair("b", "e", "dropped", "cycle check: 12.0 deg, 0.400 camera heights off the tree"),
                  pair("a", "x", "rejected", "best score 0.100 < 0.25", None)],
        "seconds": 2.0, "seconds_per_panorama": 0.333,
    }  # fmt: skip
    (tmp_path / "registration.json").write_text(json.dumps(rec))
    reg = read_registration(tmp_path / "registration.json")
    assert (reg.cameras["b"].x, reg.cameras["b"].y) == (1.5, 0.0)
    assert (reg.cameras["e"].x, reg.cameras["e"].y) == (9.0 - 1.5, 0.75)
    assert reg.unregistered == [("x", "no pair passed <the verification>")] and reg.total == 6
    drawn = pose_graph_figure(tmp_path / "graph.png", reg)
    assert drawn == ["layouts", "floor-search", "loop", "layouts-agree", "open-floor", "cross-room", "dropped"]
    # a record with accepted_by: it decides, whatever the why text says (unknown values are "other")
    rec2 = {**rec, "pairs": [{**rec["pairs"][1], "accepted_by": "loop"}, {**rec["pairs"][0], "accepted_by": "new"},
                             {**rec["pairs"][6], "accepted_by": "floor-search"}]}  # fmt: skip
    (tmp_path / "registration2.json").write_text(json.dumps(rec2))
    assert [acceptance(p) for p in read_registration(tmp_path / "registration2.json").pairs] == [
        "loop",
        "other",
        "dropped",
    ]
    assert (tmp_path / "graph.png").is_file()
    img = tmp_path / "img"
    img.mkdir()
    html, notes = registration_section(tmp_path, None, img)  # no scene: no evidence, the rest drawn
    assert notes == [] and (img / "registration_graph.png").is_file()
    text = re.sub(r"<[^>]+>", " ", html)
    assert "5 of 6 panoramas registered" in text and "2 component(s) of 3, 2 panoramas" in text
    assert "no pair passed &lt;the verification&gt;" in html  # escaped
    assert "1 other pair(s) rejected" in text
    assert "a panorama is not in the scene folder" in text  # the evidence needs the scene's panoramas


def _floor_pixels(scene, k: int, h: int, w: int) -> np.ndarray:
    """``(h, w)`` the pixels of view ``k`` that see the true room's floor (from the room and the pose alone)."""
    from shapely import contains_xy
    from shapely.geometry import Polygon

    from layoutmvs.geometry.camera import bearing_grid

    pano, room = scene.panoramas[k], scene.rooms[0]
    d = bearing_grid(h, w, dtype=torch.float64)[0].permute(1, 2, 0).numpy()
    height = pano.T_world_cam[2, 3] - room.floor_z
    down = d[..., 2] < -0.05
    cam = d * (height / np.where(down, -d[..., 2], 1.0))[..., None]
    world = cam @ pano.T_world_cam[:3, :3].T + pano.T_world_cam[:3, 3]
    inside = contains_xy(Polygon(room.floor_polygon).buffer(-0.1), world[..., 0], world[..., 1])
    return down & inside


def _floor_error(scene, a: int, b: int, floor: np.ndarray, dyaw: float = 0.0, dt=(0.0, 0.0)) -> float:
    """The median over A's ``floor`` pixels of ``|warped - A|`` (the channels' mean), B's true pose in A's frame
    turned by ``dyaw`` degrees and moved by ``dt`` camera heights."""
    from layoutmvs.report.registration import floor_warp

    img_a, img_b = scene.panoramas[a].image, scene.panoramas[b].image
    yaw, t = relative_truth(scene, a, b)
    warped = floor_warp(img_a, img_b, math.degrees(yaw) + dyaw, t + np.asarray(dt))
    assert warped.shape == img_a.shape and warped.dtype == np.uint8
    return float(np.median(np.abs(warped.astype(float) - img_a.astype(float)).mean(axis=2)[floor]))


def test_the_warp_lines_the_floor_up_at_the_true_pose(registered) -> None:
    """On A's floor (the true room's, found without the warp) the warped picture agrees with A best at the true
    pose: half a camera height off is clearly worse, and so is every pose 3 degrees or 0.1 camera heights off
    (the median of the pixels' absolute differences: the objects standing on the floor are not on its plane)."""
    scene, _, _ = registered
    for a, b in ((0, 1), (0, 2), (1, 2)):
        floor = _floor_pixels(scene, a, *scene.panoramas[a].image.shape[:2])
        assert floor.sum() > 2000
        right = _floor_error(scene, a, b, floor)
        for off in ((0.5, 0.0), (0.0, 0.5)):  # (the floor's grid repeats: other shifts can match nearly as well)
            assert right < 0.6 * _floor_error(scene, a, b, floor, dt=off), (a, b, off)
        near = [(dy, (dx, dz)) for dy in (-3.0, 0.0, 3.0) for dx in (-0.1, 0.0, 0.1) for dz in (-0.1, 0.0, 0.1)]
        for dy, d in near:
            if (dy, d) != (0.0, (0.0, 0.0)):
                assert right < _floor_error(scene, a, b, floor, dy, d), (a, b, dy, d)


def test_above_the_horizon_the_warp_shows_a_grey_of_its_own(registered) -> None:
    from layoutmvs.report.registration import floor_warp

    scene, _, _ = registered
    img = scene.panoramas[0].image
    warped = floor_warp(img, scene.panoramas[1].image, 0.0, [0.3, 0.0])
    top = warped[: img.shape[0] // 2 - 1]
    assert (top[..., 0] == top[..., 1]).all() and (top[..., 1] == top[..., 2]).all()  # grey
    assert top.min() >= 140  # lightened: the warped floor stands out


def test_no_registration_json_no_section(scene_dir: Path, mono_rec: Path, tmp_path: Path) -> None:
    from layoutmvs.report.build import write_report

    result = write_report(mono_rec, tmp_path / "rep", scene_dir=scene_dir, max_width=128)
    html = (tmp_path / "rep" / "index.html").read_text(encoding="utf-8")
    assert 'id="registration"' not in html and "#registration" not in html
    assert not any("registration" in f for f in result.figures)


@pytest.mark.parametrize(
    "text, says",
    [
        ("{not json", "not valid JSON"),
        ("[1, 2]", "expected"),
        ('{"units": "camera-heights"}', "'components'"),
        ('{"units": "m", "components": [{"id": "zero", "panoramas": []}], "panoramas": [], "pairs": []}', "'id'"),
        (
            '{"units": "m", "components": [], "panoramas": [{"id": "a", "registered": true, "component": 0}], '
            '"pairs": []}',
            "component 0",
        ),
        (
            '{"units": "m", "components": [], "panoramas": [], "pairs": [{"a": "p", "b": "q", "status": "kept", '
            '"hypotheses": [{"yaw_deg": 1, "t": [1, 2, 3]}]}]}',
            "'t'",
        ),
        ('{"units": "m", "components": [], "panoramas": [], "pairs": [], "seconds_per_panorama": NaN}', "NaN"),
    ],
)
def test_a_malformed_registration_json_is_one_note(tmp_path: Path, text: str, says: str) -> None:
    from layoutmvs.report.registration import registration_section

    (tmp_path / "registration.json").write_text(text)
    img = tmp_path / "img"
    img.mkdir()
    html, notes = registration_section(tmp_path, None, img)
    assert len(notes) == 1 and "registration.json" in notes[0] and says in notes[0], notes
    assert html.count('class="note"') == 1 and "<img" not in html and not any(img.iterdir())


def test_a_garbage_registration_json_never_breaks_the_report(registered, tmp_path: Path) -> None:
    from layoutmvs.report.build import write_report

    _, scene_dir, rec = registered
    scene = Path(shutil.copytree(scene_dir, tmp_path / "scene"))
    (scene / "registration.json").write_bytes(b"\x80\x00 garbage")
    result = write_report(rec, tmp_path / "rep", scene_dir=scene, max_width=128)
    assert len(result.notes) == 1 and "registration.json" in result.notes[0]
    html = (tmp_path / "rep" / "index.html").read_text(encoding="utf-8")
    sec = _section(html)
    assert sec.count('class="note"') == 1 and "registration.json" in sec and "<img" not in sec
    assert "view_p0_layout.jpg" in html and 'id="rooms"' in html  # the rest of the report is written
    assert not any("registration" in f for f in result.figures)


def test_every_way_a_pair_is_accepted_has_its_style_in_the_pose_graph():
    """The report cannot import the pipeline (the layers), so the two lists are held together here."""
    from layoutmvs.pipeline.register_pairs import ACCEPTED_BY
    from layoutmvs.report.registration import STYLES

    assert set(ACCEPTED_BY) <= set(STYLES) and len(set(ACCEPTED_BY)) == len(ACCEPTED_BY)
