"""``layoutmvs register``: poses from the panoramas alone (pairs, ratio test, pose graph, the scene, the CLI)."""

from __future__ import annotations

import json
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from PIL import Image
from register_fixtures import relative_truth, yaw_err

from layoutmvs.cli.main import main
from layoutmvs.formats.folder import read_scene
from layoutmvs.formats.layout_io import write_horizonnet_json
from layoutmvs.pipeline.register import register_views
from layoutmvs.pipeline.register_graph import Edge, solve_pose_graph
from layoutmvs.pipeline.register_pairs import Hypothesis, PairConfig, make_view, register_pair, verify


def _views(scene):
    return [make_view(p.id, p.image, p.layout) for p in scene.panoramas]


def test_a_two_view_pair_is_registered_at_its_true_relative_pose(pair_scene):
    a, b = _views(pair_scene)
    res = register_pair(a, b, 0, 1)
    assert res.accepted is not None, res.why
    yaw, t = relative_truth(pair_scene)
    assert yaw_err(res.accepted.yaw, yaw) < 1.0
    assert np.linalg.norm(res.accepted.t - t) < 0.05
    assert res.margin > 0.1 and res.ratio >= PairConfig().ratio
    assert res.accepted_by == "layouts"


def test_the_ratio_test_rejects_a_wrong_hypothesis_and_an_ambiguous_pair(pair_scene):
    a, b = _views(pair_scene)
    yaw, t = relative_truth(pair_scene)
    right = verify(a, b, Hypothesis(yaw, t.copy(), "truth"))
    flipped = verify(a, b, Hypothesis(yaw + math.pi, -t, "wrong"))  # the room turned half a turn
    shifted = verify(a, b, Hypothesis(yaw, t + [0.5, 0.0], "wrong"))
    assert right.score > 0.4
    assert right.score - flipped.score > 0.2 and right.score - shifted.score > 0.2
    strict = register_pair(a, b, 0, 1, PairConfig(ratio=50.0))  # no rival is ever 50 times worse
    assert strict.accepted is None and "rival" in strict.why and strict.hypotheses


def _edge(yaws, pos, i, j, noise=(0.0, 0.0, 0.0)):
    c, s = math.cos(yaws[i]), math.sin(yaws[i])
    t = np.array([[c, s], [-s, c]]) @ (pos[j] - pos[i])
    return Edge(i, j, yaws[j] - yaws[i] + noise[0], t + noise[1:], 1.0)


def test_a_consistent_three_view_graph_is_solved_and_a_bad_edge_dropped():
    yaws = np.array([0.0, 1.2, -2.0, 0.4])
    pos = np.array([[0.0, 0.0], [2.0, 0.5], [1.0, -1.5], [5.0, 5.0]])
    edges = [_edge(yaws, pos, 0, 1), _edge(yaws, pos, 1, 2), _edge(yaws, pos, 0, 2, (0.01, 0.02, -0.01))]
    edges.append(_edge(yaws, pos, 0, 2, (0.8, 1.0, 0.0)))  # an outlier between the same two views
    res = solve_pose_graph(4, edges)
    assert res.component.tolist() == [0, 0, 0, -1]  # view 3 has no edge: unregistered, no pose
    assert np.isnan(res.position[3]).all()
    assert edges[3].dropped and not any(e.dropped for e in edges[:3])
    for k in range(3):
        assert yaw_err(res.yaw[k], yaws[k] - yaws[0]) < 1.0
        c, s = math.cos(-yaws[0]), math.sin(-yaws[0])
        expect = np.array([[c, -s], [s, c]]) @ (pos[k] - pos[0])
        assert np.linalg.norm(res.position[k] - expect) < 0.03


def test_a_view_of_another_room_is_unregistered_with_its_reason(pair_scene, other_scene):
    panos = [*pair_scene.panoramas, other_scene.panoramas[0]]
    ids = ["a", "b", "x"]
    graph, pairs, rec = register_views(ids, [p.image for p in panos], [p.layout for p in panos])
    assert graph.component.tolist() == [0, 0, -1]
    assert rec.unregistered == ["x"]
    row = rec.panoramas[2]
    assert row.registered is False and row.component is None and row.why and row.x is None
    assert rec.to_json()["components"] == [{"id": 0, "panoramas": ["a", "b"]}]
    assert rec.panoramas[0].registered and rec.panoramas[0].x == 0.0 and rec.panoramas[0].why is None
    assert len(pairs) == 3


def _folder(tmp: Path, scenes) -> tuple[Path, Path]:
    panos, lays = tmp / "panos", tmp / "layouts"
    panos.mkdir()
    lays.mkdir()
    for name, p in scenes:
        Image.fromarray(p.image).save(panos / f"{name}.png")
        write_horizonnet_json(p.layout, lays / f"{name}.json")
    return panos, lays


def test_the_cli_writes_a_scene_with_registration_json(tmp_path, pair_scene, other_scene, capsys):
    panos, lays = _folder(
        tmp_path, [("a", pair_scene.panoramas[0]), ("b", pair_scene.panoramas[1]), ("x", other_scene.panoramas[0])]
    )
    out = tmp_path / "scene"
    rc = main(["register", str(panos), "--out", str(out), "--layouts", str(lays), "--camera-height", "1.5", "-q"])
    assert rc == 3  # one panorama unregistered: a partial result
    assert "unregistered: x" in capsys.readouterr().out
    rec = json.loads((out / "registration.json").read_text())
    assert rec["written_by"] == "layoutmvs register" and rec["version"] == 1 and rec["units"] == "m"
    assert set(rec) >= {"components", "panoramas", "unregistered", "pairs", "settings", "seconds_per_panorama"}
    assert [p["id"] for p in rec["panoramas"]] == ["a", "b", "x"]
    pair = next(p for p in rec["pairs"] if (p["a"], p["b"]) == ("a", "b"))
    assert pair["status"] == "kept" and pair["margin"] > 0 and pair["hypotheses"]
    assert set(pair["hypotheses"][0]) >= {"yaw_deg", "t", "source", "warp_ncc", "top_view_ncc", "score"}
    assert rec["panoramas"][0]["confidence"] > 0 and rec["panoramas"][2]["why"]
    scene = read_scene(out, load_images=False)
    assert scene.units == "m" and [p.id for p in scene.panoramas] == ["a", "b"]  # x gets no pose
    assert scene.metadata["pano_components"] == {"a": 0, "b": 0}
    assert scene.metadata["registration"]["unregistered"] == ["x"]
    yaw, t = relative_truth(pair_scene)
    Ta, Tb = (p.T_world_cam for p in scene.panoramas)
    assert Ta[2, 3] == pytest.approx(1.5)
    rel = np.linalg.inv(Ta) @ Tb
    assert np.linalg.norm(rel[:2, 3] / 1.5 - t) < 0.05 and yaw_err(math.atan2(rel[1, 0], rel[0, 0]), yaw) < 1.0


def test_register_is_deterministic(tmp_path, pair_scene):
    panos, lays = _folder(tmp_path, [("a", pair_scene.panoramas[0]), ("b", pair_scene.panoramas[1])])
    texts = []
    for k in range(2):
        out = tmp_path / f"s{k}"
        assert main(["register", str(panos), "--out", str(out), "--layouts", str(lays), "--seed", "3", "-q"]) == 0
        rec = json.loads((out / "registration.json").read_text())
        for key in ("seconds", "seconds_per_panorama"):
            rec.pop(key)
        texts.append((json.dumps(rec, sort_keys=True), (out / "scene.json").read_text()))
    assert texts[0] == texts[1]
    assert json.loads(texts[0][1])["units"] == "camera-heights"


@pytest.mark.parametrize(
    "case",
    ["missing", "one_panorama", "bad_height", "same_id"],
)
def test_bad_input_is_one_line_exit_2(tmp_path, pair_scene, capsys, case):
    panos = tmp_path / "panos"
    panos.mkdir()
    Image.fromarray(pair_scene.panoramas[0].image).save(panos / "a.png")
    args = ["register", str(panos), "--out", str(tmp_path / "out"), "-q"]
    if case == "missing":
        args[1] = str(tmp_path / "nowhere")
    elif case == "bad_height":
        Image.fromarray(pair_scene.panoramas[1].image).save(panos / "b.png")
        args += ["--camera-height", "-1"]
    elif case == "same_id":
        Image.fromarray(pair_scene.panoramas[1].image).save(panos / "A.jpg")
    assert main(args) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "error" in err[0]
    assert case != "bad_height" or "--camera-height: expected a positive number of metres" in err[0]
    assert not (tmp_path / "out").exists()


def test_a_tour_without_poses_registers_first_and_resumes(tmp_path, pair_scene):
    from layoutmvs.pipeline.config import ReconstructConfig
    from layoutmvs.pipeline.tour import TourConfig, run_tour

    panos, lays = _folder(tmp_path, [("a", pair_scene.panoramas[0]), ("b", pair_scene.panoramas[1])])
    rc = ReconstructConfig(options={"height": 64}, layouts_dir=str(lays))
    cfg = TourConfig(reconstruct=rc, adapt=False, report=False)
    out = tmp_path / "tour"
    summary = run_tour(panos, None, out, cfg)
    imp = summary.steps["import"]
    assert imp.status == "done" and imp.figures["source"] == "register" and imp.figures["unregistered"] == []
    assert summary.inputs.poses is None and summary.exit_code == 0
    assert (out / "scene" / "registration.json").is_file()
    assert read_scene(out / "scene", load_images=False).units == "camera-heights"
    again = run_tour(panos, None, out, cfg)
    assert again.ran == () and again.steps["import"].fingerprint == imp.fingerprint


def test_a_tour_registered_by_an_earlier_method_is_registered_again(tmp_path, pair_scene, monkeypatch):
    from layoutmvs.pipeline import tour_register
    from layoutmvs.pipeline.config import ReconstructConfig
    from layoutmvs.pipeline.tour import TourConfig, run_tour

    panos, lays = _folder(tmp_path, [("a", pair_scene.panoramas[0]), ("b", pair_scene.panoramas[1])])
    cfg = TourConfig(reconstruct=ReconstructConfig(options={"height": 64}, layouts_dir=str(lays)), adapt=False)
    cfg = replace(cfg, report=False)
    out = tmp_path / "tour"
    monkeypatch.setattr(tour_register, "REGISTRATION_METHOD", tour_register.REGISTRATION_METHOD - 1)
    first = run_tour(panos, None, out, cfg).steps["import"]
    monkeypatch.undo()
    again = run_tour(panos, None, out, cfg)
    assert "import" in again.ran and again.steps["import"].fingerprint != first.fingerprint


def test_the_typed_registration_is_the_file_written(tmp_path, pair_scene):
    import layoutmvs as lm

    panos, lays = _folder(tmp_path, [("a", pair_scene.panoramas[0]), ("b", pair_scene.panoramas[1])])
    out = tmp_path / "scene"
    reg = lm.register(panos, out, layouts_dir=str(lays), camera_height=1.5)
    written = json.loads((out / "registration.json").read_text())
    assert json.loads(json.dumps(reg.to_json(scene=False))) == written  # the typed record is the file's
    assert json.loads(json.dumps(reg.to_json())) == {**written, "scene": str(out)}
    assert reg.scene == out and reg.units == "m" and reg.camera_height == 1.5 and reg.unregistered == []
    assert [p.id for p in reg.panoramas] == ["a", "b"] and all(p.registered for p in reg.panoramas)
    assert reg.panoramas[1].x == written["panoramas"][1]["x"] and reg.components[0].offset_x is not None
    assert reg.pairs[0].status == "kept" and reg.settings["camera_height"] == 1.5
    assert "2 of 2 panoramas in 1 component(s) [2]" in repr(reg)


def test_features_join_the_pair_step_and_their_absence_is_said(pair_scene, monkeypatch):
    """``features=True`` registers the pair as before or better (a feature hypothesis only joins the verified
    rivals), is deterministic, records its settings; without pycolmap the run says so and is the plain one."""
    import layoutmvs.pipeline.register as register_module
    from layoutmvs.pipeline.register import RegisterConfig
    from layoutmvs.pipeline.register_pairs import ACCEPTED_BY

    ids = [p.id for p in pair_scene.panoramas]
    images = [np.asarray(p.image) for p in pair_scene.panoramas]
    layouts = [p.layout for p in pair_scene.panoramas]
    lines: list[str] = []
    plain = register_views(ids, images, layouts, RegisterConfig())
    with_f = register_views(ids, images, layouts, RegisterConfig(features=True), log=lines.append)
    again = register_views(ids, images, layouts, RegisterConfig(features=True))
    assert [(p.a, p.b, p.why) for p in with_f[1]] == [(p.a, p.b, p.why) for p in again[1]]
    kept = [p for p in with_f[1] if p.accepted is not None]
    assert kept and all(p.accepted_by in ACCEPTED_BY for p in kept)
    yaw, t = relative_truth(pair_scene)
    h = kept[0].accepted
    assert yaw_err(h.yaw, yaw) < 1.0 and np.linalg.norm(h.t - t) < 0.05
    if register_module.features_available():
        assert any(line.startswith("features: 2 panoramas") for line in lines)
    monkeypatch.setattr(register_module, "features_available", lambda: False)
    lines.clear()
    absent = register_views(ids, images, layouts, RegisterConfig(features=True), log=lines.append)
    assert any("pycolmap is not installed" in line for line in lines)
    assert [(p.a, p.b, p.why) for p in absent[1]] == [(p.a, p.b, p.why) for p in plain[1]]
