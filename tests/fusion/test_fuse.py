"""``layoutmvs.fusion.fuse``: element fusion across views, rooms, scene export, the command.

The records are built from analytic box rooms: the true planes of each view (from the room's polygon,
independently of the fusion code), with known per-view offsets, so the fused values can be worked out
by hand (weighted means of the offsets).
"""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch
from shapely.geometry import Polygon

from layoutmvs.cli.main import main
from layoutmvs.eval.layout3d_eval import evaluate_reconstruction
from layoutmvs.formats.plan import read_plan
from layoutmvs.fusion.export import room_mesh, scene_mesh_obj
from layoutmvs.fusion.fuse import fuse_reconstruction, fuse_records
from layoutmvs.layout.lift import layout_element_planes
from layoutmvs.layout.room_layout import room_to_layout2d
from layoutmvs.methods import ViewEstimate, ViewInput, register_method, unregister_method
from layoutmvs.methods.record_builder import record_from_estimate
from layoutmvs.pipeline.config import ConsensusConfig, ReconstructConfig
from layoutmvs.pipeline.reconstruct import reconstruct_scene

BOX = np.array([[0.0, 0.0], [4.0, 0.0], [4.0, 3.0], [0.0, 3.0]])  # 4 x 3 m, counter-clockwise
FLOOR, CEIL = 0.0, 2.8
H = 64


def _pose(yaw: float, x: float, y: float, z: float) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0, x], [s, c, 0, y], [0, 0, 1, z], [0, 0, 0, 1]], dtype=np.float64)


def _record(pid, T, poly=BOX, floor_off=0.0, wall_off=0.0, conf=0.5, measured=True, floor_z=FLOOR):
    """A view's record: the true planes of ``poly`` seen from ``T``, floor and walls moved by known offsets."""
    layout = room_to_layout2d(poly, floor_z, floor_z + CEIL, T, H, 2 * H)
    planes = layout_element_planes(layout, float(T[2, 3] - floor_z))
    planes[1, 3] += floor_off
    planes[2:, 3] += wall_off
    E = planes.shape[0]
    est = ViewEstimate(planes, np.full(E, measured), np.full(E, conf), "test")
    return record_from_estimate(pid, T, (H, 2 * H), est, layout)


def _area(poly) -> float:
    return float(Polygon(poly).area)


# ----------------------------------------------------------------------------------------------- fusion


def test_the_config_and_the_options_give_the_same_fusion() -> None:
    """``fuse_records(records, FuseConfig(...))``, its options by name and the defaults: one set of settings."""
    from layoutmvs.fusion.config import FuseConfig

    Ta, Tb = _pose(0.3, 1.0, 1.0, 1.5), _pose(-1.0, 3.0, 2.0, 1.4)
    recs = [_record("a", Ta, wall_off=0.05), _record("b", Tb, wall_off=-0.05)]
    cfg = FuseConfig(tol=0.2, mode="room")
    by_config, by_name = fuse_records(recs, cfg), fuse_records(recs, tol=0.2, mode="room")
    assert by_config.scene["settings"] == by_name.scene["settings"] == dataclasses.asdict(cfg)
    assert [r.floor_polygon.tolist() for r in by_config.records] == [r.floor_polygon.tolist() for r in by_name.records]
    assert fuse_records(recs).scene["settings"] == dataclasses.asdict(FuseConfig())  # the defaults are FuseConfig's
    over = fuse_records(recs, cfg, tol=0.05).scene["settings"]  # an option by name wins over the config's
    assert over["tol"] == 0.05 and over["mode"] == "room"
    with pytest.raises(ValueError, match=r"fusion option\(s\) \['tolerance'\]: unknown"):
        fuse_records(recs, tolerance=0.2)


def test_opposite_offsets_average_back_to_the_truth() -> None:
    Ta, Tb = _pose(0.3, 1.0, 1.0, 1.5), _pose(-1.0, 3.0, 2.0, 1.4)
    recs = [_record("a", Ta, floor_off=0.04, wall_off=0.05), _record("b", Tb, floor_off=-0.04, wall_off=-0.05)]
    # unfused: view a's room is 0.1 m wider and longer than the truth (walls 5 cm out on every side)
    assert _area(recs[0]["floor_polygon"]) == pytest.approx(4.1 * 3.1, abs=1e-6)
    res = fuse_records(recs, tol=0.2)
    for rec, T in zip(res.records, (Ta, Tb), strict=True):
        assert rec.camera_height == pytest.approx(T[2, 3] - FLOOR, abs=1e-9)
        assert rec.floor_z == pytest.approx(FLOOR, abs=1e-9)
        assert _area(rec.floor_polygon) == pytest.approx(12.0, abs=1e-6)
        assert Polygon(rec.floor_polygon).symmetric_difference(Polygon(BOX)).area < 1e-6
        assert all(rec.fusion["fused"]) and set(rec.fusion["views"]) == {2}
        assert rec.method == "test+fusion"
    room = res.scene["rooms"][0]
    assert len(res.scene["rooms"]) == 1 and sorted(room["views"]) == ["a", "b"]
    assert room["floor_z"] == pytest.approx(FLOOR, abs=1e-9) and room["ceiling_z"] == pytest.approx(CEIL, abs=1e-9)
    assert _area(room["floor_polygon"]) == pytest.approx(12.0, abs=1e-5)
    # a box: one ceiling, one floor and four walls, each seen by both views
    assert res.scene["stats"]["clusters"] == 6 and len(room["walls"]) == 4
    assert all(len(w["views"]) == 2 for w in room["walls"])
    # each fused wall is one of the box's sides: x = 0, x = 4, y = 0 or y = 3
    sides = sorted(round(abs(w["distance"]), 6) for w in room["walls"])
    assert sides == [0.0, 0.0, 3.0, 4.0]
    # the fused layout depth of view a is the true box's range (rendered independently)
    from layoutmvs.layout.room_layout import room_layout_range

    gt, _ = room_layout_range(BOX, FLOOR, CEIL, Ta, H, 2 * H)
    assert np.abs(res.layout_ranges[0] - gt.numpy()).max() < 1e-6


def test_weights_and_inferred_elements() -> None:
    Ta, Tb = _pose(0.3, 1.0, 1.0, 1.5), _pose(-1.0, 3.0, 2.0, 1.4)
    # confidences 0.9 and 0.1, floor offsets +3 cm / -3 cm: fused offset (0.9 * 3 - 0.1 * 3) / 1.0 = 2.4 cm
    recs = [_record("a", Ta, floor_off=0.03, conf=0.9), _record("b", Tb, floor_off=-0.03, conf=0.1)]
    res = fuse_records(recs)
    for rec, T in zip(res.records, (Ta, Tb), strict=True):
        assert rec.camera_height == pytest.approx(T[2, 3] + 0.024, abs=1e-5)
    # equal confidence, b inferred (weight x 0.25): (0.5 * 4 - 0.125 * 4) / 0.625 = 2.4 cm
    recs = [_record("a", Ta, floor_off=0.04), _record("b", Tb, floor_off=-0.04, measured=False)]
    res = fuse_records(recs, inferred_weight=0.25)
    assert res.records[1].camera_height == pytest.approx(Tb[2, 3] + 0.024, abs=1e-5)
    assert res.records[1].elements[1].measured  # fused with a measured element


def test_elements_further_apart_than_tol_stay_apart() -> None:
    Ta, Tb = _pose(0.3, 1.0, 1.0, 1.5), _pose(-1.0, 3.0, 2.0, 1.4)
    recs = [_record("a", Ta, floor_off=0.2), _record("b", Tb, floor_off=-0.2)]
    res = fuse_records(recs, tol=0.1)
    assert res.records[0].camera_height == pytest.approx(1.7, abs=1e-9)
    assert res.records[1].camera_height == pytest.approx(1.2, abs=1e-9)
    assert res.records[0].fusion["fused"][1] is False and res.records[0].fusion["views"][1] == 1
    res = fuse_records(recs, tol=0.5)
    assert res.records[0].camera_height == pytest.approx(1.5, abs=1e-9)


def test_views_of_different_rooms_never_fuse() -> None:
    far = BOX + [10.0, 0.0]
    recs = [
        _record("a1", _pose(0.1, 1.0, 1.0, 1.5), floor_off=0.02),
        _record("a2", _pose(2.0, 3.0, 2.0, 1.5), floor_off=0.02),
        _record("b1", _pose(0.5, 11.0, 1.0, 1.5), poly=far, floor_off=-0.02),
        _record("b2", _pose(-2.0, 13.0, 2.0, 1.5), poly=far, floor_off=-0.02),
    ]
    res = fuse_records(recs, tol=0.1)
    assert len(res.scene["rooms"]) == 2
    assert [sorted(r["views"]) for r in res.scene["rooms"]] == [["a1", "a2"], ["b1", "b2"]]
    hs = [r.camera_height for r in res.records]
    assert hs == pytest.approx([1.52, 1.52, 1.48, 1.48], abs=1e-9)  # fused within each room only


def test_room_mode_renders_every_view_from_the_fused_room() -> None:
    Ta, Tb = _pose(0.3, 1.0, 1.0, 1.5), _pose(-1.0, 3.0, 2.0, 1.4)
    recs = [_record("a", Ta, floor_off=0.04, wall_off=0.05), _record("b", Tb, floor_off=-0.04, wall_off=-0.05)]
    res = fuse_records(recs, tol=0.2, mode="room")
    from layoutmvs.layout.room_layout import room_layout_range

    for rec, rng, T in zip(res.records, res.layout_ranges, (Ta, Tb), strict=True):
        gt, _ = room_layout_range(BOX, FLOOR, CEIL, T, H, 2 * H)
        assert np.abs(rng - gt.numpy()).max() < 1e-4
        assert rec.polygon_source == "fusion" and rec.fusion["room_render"]


def test_bad_input_is_named() -> None:
    rec = _record("a", _pose(0.0, 1.0, 1.0, 1.5))
    with pytest.raises(ValueError, match="at least one"):
        fuse_records([])
    with pytest.raises(ValueError, match="tol"):
        fuse_records([rec], tol=-1)
    with pytest.raises(ValueError, match="mode"):
        fuse_records([rec], mode="mesh")
    with pytest.raises(ValueError, match="angle_tol"):
        fuse_records([rec], angle_tol=95)
    with pytest.raises(ValueError, match="duplicate panorama ids"):
        fuse_records([rec, rec])
    bad = dict(rec)
    del bad["layout"]
    with pytest.raises(ValueError, match="'layout'"):
        fuse_records([bad])
    bad = json.loads(json.dumps(rec))
    bad["elements"][3]["normal"] = [2.0, 0.0, 0.0]
    with pytest.raises(ValueError, match="element 3.*unit"):
        fuse_records([bad])


# ----------------------------------------------------------------------------------------------- export


def test_mesh_and_floor_plan_of_an_l_shaped_room() -> None:
    ell = [[0.0, 0.0], [4.0, 0.0], [4.0, 1.0], [1.0, 1.0], [1.0, 3.0], [0.0, 3.0]]  # area 4 + 2 = 6 m^2
    scene = {"rooms": [{"id": "r0", "floor_z": 0.0, "ceiling_z": 2.5, "floor_polygon": ell, "walls": []}]}
    obj = scene_mesh_obj(scene)
    verts = np.array([[float(c) for c in ln.split()[1:]] for ln in obj.splitlines() if ln.startswith("v ")])
    faces = [[int(c) - 1 for c in ln.split()[1:]] for ln in obj.splitlines() if ln.startswith("f ")]
    assert verts.shape == (12, 3)
    tris = [f for f in faces if len(f) == 3]
    quads = [f for f in faces if len(f) == 4]
    assert len(quads) == 6  # one per polygon edge

    def normal(f):
        a, b, c = verts[f[0]], verts[f[1]], verts[f[2]]
        return np.cross(b - a, c - a) / 2

    floor = [f for f in tris if np.all(verts[f, 2] == 0.0)]
    ceiling = [f for f in tris if np.all(verts[f, 2] == 2.5)]
    assert sum(np.linalg.norm(normal(f)) for f in floor) == pytest.approx(6.0, abs=1e-9)
    assert sum(np.linalg.norm(normal(f)) for f in ceiling) == pytest.approx(6.0, abs=1e-9)
    assert all(normal(f)[2] > 0 for f in floor) and all(normal(f)[2] < 0 for f in ceiling)  # facing the room
    # wall quads face inwards: the first edge (0,0)->(4,0) has the room at +y
    assert normal(quads[0])[1] > 0
    # the report renders room_mesh: the very mesh the OBJ holds
    mv, mf = room_mesh(scene["rooms"][0])
    assert np.allclose(mv, verts, atol=1e-6) and [list(f) for f in mf] == faces


# ----------------------------------------------------------------------------------------------- on disk


@pytest.fixture()
def tiny_scene(scene_mem, scene_dir: Path, scene_layouts: Path) -> tuple[Path, Path, dict[str, float]]:
    """The tiny scene of tests/conftest.py (read-only), its true layouts and camera heights."""
    scene, root, layouts = scene_mem, scene_dir, scene_layouts
    room = scene.rooms[0]
    heights = {p.id: float(p.T_world_cam[2, 3] - room.floor_z) for p in scene.panoramas}
    return root, layouts, heights


@pytest.fixture()
def noisy_oracle(tiny_scene):
    """A fake method: the true planes with the floor 10 cm too low or too high, alternating by view."""
    _, _, heights = tiny_scene

    def factory(options=None, ckpt=None):
        def method(view: ViewInput) -> ViewEstimate:
            i = sorted(heights).index(view.pano_id)
            planes = view.layout_planes(heights[view.pano_id] + (0.05 if i % 2 else -0.05))
            E = planes.shape[0]
            return ViewEstimate(planes, np.ones(E, bool), np.full(E, 0.5), "noisy-oracle")

        return method

    register_method("noisy-oracle", factory, replace=True)
    yield "noisy-oracle"
    unregister_method("noisy-oracle")


def test_fuse_reconstruction_writes_an_evaluable_scene(tiny_scene, noisy_oracle, tmp_path: Path) -> None:
    root, layouts, heights = tiny_scene
    pred = tmp_path / "pred"
    torch.manual_seed(0)
    reconstruct_scene(
        root,
        pred,
        ReconstructConfig(method=noisy_oracle, layouts_dir=layouts, consensus=ConsensusConfig(enabled=False)),
        progress=False,
    )
    out = tmp_path / "fused"
    summary = fuse_reconstruction(pred, out, tol=0.15)
    assert summary.method == "noisy-oracle+fusion" and summary.fusion["rooms"] == 1
    for name in ("scene_layout.json", "scene_layout.obj", "floor_plan.svg", "summary.json"):
        assert (out / name).is_file()
    base = evaluate_reconstruction(pred, root)
    fused = evaluate_reconstruction(out, root)
    assert base["mean"]["scale_error"] == pytest.approx(0.05, abs=1e-6)
    # 3 views, offsets -5, +5, -5 cm (equal weights): every view's floor fuses to -5/3 cm
    assert fused["mean"]["scale_error"] == pytest.approx(0.05 / 3, abs=1e-4)
    assert fused["mean"]["depth_rmse"] < base["mean"]["depth_rmse"]
    assert fused["room_mean"]["iou_2d"] > 0.95 and "rooms" not in base
    # the storey plan beside scene_layout.json: one room, scored by evaluate (the truth's one room)
    plan = read_plan(out)
    assert plan is not None and len(plan.rooms) == 1 and plan.units == "m" and "plan" not in base
    assert sorted(plan.rooms[0].views) == sorted(heights) and plan.rooms[0].source_rooms == ("room0",)
    assert fused["plan"]["rooms"] == {"plan": 1, "true": 1} and fused["plan"]["plan_iou"] > 0.9
    assert fused["plan"]["overlap"] == 0.0 and fused["plan"]["room_iou"] == pytest.approx(fused["plan"]["plan_iou"])
    # bad input: nothing written
    with pytest.raises(FileExistsError, match="is the input"):
        fuse_reconstruction(pred, pred)
    with pytest.raises(FileExistsError):
        fuse_reconstruction(pred, out)
    (tmp_path / "unfinished").mkdir()
    with pytest.raises(FileNotFoundError, match="not a finished reconstruction"):
        fuse_reconstruction(tmp_path / "unfinished", tmp_path / "never")
    assert not (tmp_path / "never").exists()
    assert not [p.name for p in tmp_path.iterdir() if p.name.startswith(".")]


def test_fuse_command(tiny_scene, noisy_oracle, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    root, layouts, _ = tiny_scene
    pred = tmp_path / "pred"
    reconstruct_scene(
        root,
        pred,
        ReconstructConfig(method=noisy_oracle, layouts_dir=layouts, consensus=ConsensusConfig(enabled=False)),
        progress=False,
    )
    assert main(["fuse", str(pred), "--out", str(tmp_path / "f"), "--tol", "0.15", "--mode", "room", "--json"]) == 0
    printed = json.loads(capsys.readouterr().out)
    assert printed["mode"] == "room" and printed["rooms"] == 1
    f2 = tmp_path / "f2"
    assert main(["fuse", str(pred), "--out", str(f2), "--manhattan", "--wall-thickness", "0.2", "--json"]) == 0
    plan = read_plan(f2)
    assert plan is not None and plan.settings.manhattan and plan.settings.default_thickness == 0.2
    assert plan.directions_deg is not None and all(w.thickness == 0.2 for w in plan.walls)
    assert not read_plan(tmp_path / "f").settings.manhattan  # type: ignore[union-attr]
    capsys.readouterr()
    assert main(["fuse", str(pred), "--out", str(tmp_path / "f3"), "--wall-thickness", "-1"]) == 2
    assert "plan option wall_thickness (--wall-thickness): -1 is outside" in capsys.readouterr().err
    assert main(["fuse", str(pred)]) == 2  # no --out
    assert "--out" in capsys.readouterr().err


def test_fusion_never_raises_on_noisy_views() -> None:
    """Random per-view wall offsets and rotations (up to 0.5 m / 8 degrees), L-shaped and box rooms,
    every mode: fusion returns valid records and a simple room polygon containing no NaN."""
    rng = np.random.default_rng(0)
    ell = np.array([[0.0, 0.0], [5.0, 0.0], [5.0, 2.0], [2.0, 2.0], [2.0, 4.0], [0.0, 4.0]])
    cams = {"box": [(1.0, 1.0), (3.0, 2.0), (2.0, 0.6)], "ell": [(1.0, 1.0), (4.0, 1.0), (1.0, 3.0)]}
    for trial in range(12):
        name = "box" if trial % 2 else "ell"
        poly = BOX if name == "box" else ell
        recs = []
        for v, (x, y) in enumerate(cams[name]):
            T = _pose(float(rng.uniform(-3, 3)), x, y, float(rng.uniform(1.0, 1.8)))
            layout = room_to_layout2d(poly, FLOOR, CEIL, T, H, 2 * H)
            planes = layout_element_planes(layout, float(T[2, 3]))
            planes[:2, 3] *= float(rng.uniform(0.8, 1.25))
            a = np.radians(rng.uniform(-8, 8, planes.shape[0] - 2))
            n = planes[2:, :2].copy()
            planes[2:, 0] = np.cos(a) * n[:, 0] - np.sin(a) * n[:, 1]
            planes[2:, 1] = np.sin(a) * n[:, 0] + np.cos(a) * n[:, 1]
            planes[2:, 3] = np.maximum(planes[2:, 3] + rng.normal(0, 0.5, planes.shape[0] - 2), 0.2)
            E = planes.shape[0]
            est = ViewEstimate(planes, rng.random(E) > 0.3, rng.random(E), "noisy")
            recs.append(record_from_estimate(f"p{v}", T, (H, 2 * H), est, layout))
        for opts in ({"tol": 0.1}, {"tol": 0.5, "mode": "room"}, {"tol": 0.3, "room_vote": 0.5}):
            res = fuse_records(recs, **opts)
            assert len(res.records) == 3 and all(np.isfinite(r).all() for r in res.layout_ranges)
            for room in res.scene["rooms"]:
                poly_r = Polygon(room["floor_polygon"])
                assert poly_r.is_valid and poly_r.area > 0 and math.isfinite(room["floor_z"])
            json.dumps(res.scene, allow_nan=False)
