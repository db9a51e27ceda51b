"""``layoutmvs.eval.layout3d_eval``: metrics of reconstruction folders against hand-made rooms."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from layoutmvs.eval.layout3d_eval import evaluate_reconstruction, merge_results, summarise
from layoutmvs.formats.folder import write_scene
from layoutmvs.formats.scene import Panorama, Room, Scene
from layoutmvs.layout.room_layout import room_layout_range

H, W = 32, 64
RECT = np.array([[0.0, 0.0], [4.0, 0.0], [4.0, 3.0], [0.0, 3.0]])
SIDE = np.array([[10.0, 0.0], [12.0, 0.0], [12.0, 2.0], [10.0, 2.0]])


def _pose(yaw: float, x: float, y: float, z: float) -> np.ndarray:
    T = np.eye(4)
    c, s = math.cos(yaw), math.sin(yaw)
    T[:2, :2] = [[c, -s], [s, c]]
    T[:3, 3] = [x, y, z]
    return T


def _scene(tmp_path: Path, layout_depth: bool) -> tuple[Path, Scene]:
    """Room r0 (4 x 3 m, 2.8 m high) with panoramas a, b; room r1 with c alone."""
    img = np.full((H, W, 3), 128, np.uint8)
    panos = [
        Panorama("a", _pose(0.0, 1.0, 1.0, 1.5), "r0", img),
        Panorama("b", _pose(0.5, 3.0, 2.0, 1.5), "r0", img),
        Panorama("c", _pose(0.0, 11.0, 1.0, 1.2), "r1", img),
    ]
    if layout_depth:
        gt = np.full((H, W), 2.0, np.float32)
        gt[:2] = 0.0  # unknown: left out
        for p in panos:
            p.layout_depth = gt
    scene = Scene("hand", panos, [Room("r0", 0.0, 2.8, RECT), Room("r1", 0.0, 2.5, SIDE)])
    return write_scene(scene, tmp_path / "scene"), scene


def _write_pred(out: Path, pid: str, cam_h: float, poly, floor_z: float, ceiling_z: float, rng: np.ndarray) -> None:
    """A hand-made record of panorama ``pid`` of the scene at ``out/../scene`` (and the summary listing the records)."""
    from layoutmvs.formats.folder import read_scene
    from layoutmvs.formats.reconstruction_io import scene_identity

    scene = read_scene(out.parent / "scene", load_images=False)
    T = {p.id: p.T_world_cam for p in scene.panoramas}
    (out / "views").mkdir(parents=True, exist_ok=True)
    walls = [{"kind": "wall", "normal": [1.0, 0.0, 0.0], "distance": 1.0, "frame": "world"}] * 3
    rec = {
        "pano_id": pid,
        "method": "fake",
        "camera_height": cam_h,
        "floor_z": floor_z,
        "ceiling_z": ceiling_z,
        "floor_polygon": np.asarray(poly).tolist(),
        "elements": [
            {"kind": "ceiling", "normal": [0.0, 0.0, 1.0], "distance": ceiling_z, "frame": "world"},
            {"kind": "floor", "normal": [0.0, 0.0, -1.0], "distance": -floor_z, "frame": "world"},
            *walls,
        ],
        "layout": {"uv": [[u, v] for u in (0.1, 0.4, 0.7) for v in (0.3, 0.7)]},  # 3 corners: 3 walls
        "image_size": [H, W],
        "T_world_cam": np.asarray(T[pid]).tolist(),
    }
    (out / "views" / f"{pid}.json").write_text(json.dumps(rec))
    mm = np.clip(np.rint(np.asarray(rng, np.float64) * 1000), 0, 65535).astype(np.uint16)
    Image.fromarray(mm).save(out / "views" / f"{pid}.layout_depth.png")
    ids = sorted(p.stem for p in (out / "views").glob("*.json"))
    ident = scene_identity(scene.name, [(p.id, p.T_world_cam, (H, W)) for p in scene.panoramas if p.id in ids])
    summary = {"method": "fake", "panoramas": [{"id": i} for i in ids], "scene_identity": ident}
    (out / "summary.json").write_text(json.dumps(summary))


def test_metrics_against_hand_computed_values(tmp_path: Path) -> None:
    scene_dir, _ = _scene(tmp_path, layout_depth=True)
    pred = tmp_path / "pred"
    ra = np.full((H, W), 2.2)
    ra[:2] = 9.0  # where the truth is unknown: must not count
    _write_pred(pred, "a", 1.6, RECT + [1.0, 0.0], 0.0, 2.8, ra)  # shifted by 1 m: IoU 9 / 15
    _write_pred(pred, "b", 1.25, RECT, 0.0, 3.5, np.full((H, W), 3.0))  # same floor, ceiling 0.7 m high
    _write_pred(pred, "c", 1.2, SIDE, 0.0, 2.5, np.full((H, W), 2.0))
    res = evaluate_reconstruction(pred, scene_dir)
    rows = {r["pano_id"]: r for r in res["panoramas"]}
    assert res["method"] == "fake" and res["count"] == 3
    a, b, c = rows["a"], rows["b"], rows["c"]
    assert a["depth_rmse"] == pytest.approx(0.2, abs=1e-6) and a["delta1"] == 1.0
    assert b["depth_rmse"] == pytest.approx(1.0, abs=1e-6) and b["delta1"] == 0.0  # 3 / 2 = 1.5 > 1.25
    assert c["depth_rmse"] == pytest.approx(0.0, abs=1e-9)
    assert a["scale_error"] == pytest.approx(0.1) and b["scale_error"] == pytest.approx(0.25)
    assert c["scale_error"] == pytest.approx(0.0, abs=1e-12)
    assert a["iou_2d"] == pytest.approx(0.6) and a["iou_3d"] == pytest.approx(0.6)
    assert b["iou_2d"] == pytest.approx(1.0) and b["iou_3d"] == pytest.approx(2.8 / 3.5)
    assert c["coherency"] is None  # alone in its room
    assert a["coherency"] is not None and b["coherency"] is not None
    assert res["mean"]["depth_rmse"] == pytest.approx(1.2 / 3, abs=1e-6)
    assert res["mean"]["scale_error"] == pytest.approx(0.35 / 3)
    assert res["mean"]["coherency"] == pytest.approx((a["coherency"] + b["coherency"]) / 2)
    assert res["median"]["iou_2d"] == pytest.approx(1.0)
    json.dumps(res, allow_nan=False)


def test_exact_renders_are_coherent(tmp_path: Path) -> None:
    """Without layout_depth files the truth is rendered from the room; exact predictions score ~0."""
    scene_dir, scene = _scene(tmp_path, layout_depth=False)
    pred = tmp_path / "pred"
    for p in scene.panoramas:
        room = scene.room(p.room)
        rng, _ = room_layout_range(room.floor_polygon, room.floor_z, room.ceiling_z, p.T_world_cam, H, W)
        cam_h = p.T_world_cam[2, 3] - room.floor_z
        _write_pred(pred, p.id, cam_h, room.floor_polygon, room.floor_z, room.ceiling_z, rng.numpy())
    m = evaluate_reconstruction(pred, scene_dir)["mean"]
    assert m["depth_rmse"] < 1e-3  # millimetre rounding
    assert m["scale_error"] < 1e-12
    assert m["coherency"] < 0.05  # bilinear sampling across edges at 32 x 64
    # b's layout 20 % too large: the two views disagree, coherency grows by a lot
    room = scene.rooms[0]
    rng, _ = room_layout_range(room.floor_polygon, room.floor_z, room.ceiling_z, scene.panoramas[1].T_world_cam, H, W)
    _write_pred(pred, "b", 1.8, room.floor_polygon, 0.0, 2.8, 1.2 * rng.numpy())
    worse = evaluate_reconstruction(pred, scene_dir)
    assert worse["mean"]["coherency"] > m["coherency"] + 0.1
    assert worse["panoramas"][2]["coherency"] is None
    assert m["iou_2d"] == pytest.approx(1.0) and m["iou_3d"] == pytest.approx(1.0)


def test_errors_name_the_problem(tmp_path: Path) -> None:
    scene_dir, scene = _scene(tmp_path, layout_depth=False)
    pred = tmp_path / "pred"
    pred.mkdir()
    with pytest.raises(FileNotFoundError, match="summary.json: not found"):
        evaluate_reconstruction(pred, scene_dir)
    _write_pred(pred, "a", 1.5, RECT, 0.0, 2.8, np.full((H, W), 2.0))
    with pytest.raises(ValueError, match=r"holds no prediction for panorama\(s\) \['b', 'c'\]"):
        evaluate_reconstruction(pred, scene_dir)
    _write_pred(pred, "b", 1.5, RECT, 0.0, 2.8, np.full((H, W // 2), 2.0))
    _write_pred(pred, "c", 1.2, SIDE, 0.0, 2.5, np.full((H, W), 2.0))
    with pytest.raises(ValueError, match=r"b\.layout_depth\.png: is 32x32"):
        evaluate_reconstruction(pred, scene_dir)
    # a scene without rooms (a user's own capture), and a panorama without a room
    bare = Scene("bare", [Panorama(p.id, p.T_world_cam, None, p.image) for p in scene.panoramas])
    with pytest.raises(ValueError, match="no ground-truth rooms"):
        evaluate_reconstruction(pred, write_scene(bare, tmp_path / "bare"))
    some = Scene(
        "some",
        [
            Panorama("a", scene.panoramas[0].T_world_cam, "r0", scene.panoramas[0].image),
            Panorama("z", scene.panoramas[2].T_world_cam, None, scene.panoramas[2].image),
        ],
        scene.rooms,
    )
    with pytest.raises(
        ValueError, match=r"was made from another scene: panorama\(s\) \['b', 'c'\] are not in scene 'some'"
    ):
        evaluate_reconstruction(pred, write_scene(some, tmp_path / "some"))


def test_summarise_and_merge() -> None:
    def result(method: str, vals: list[float], coh: float | None) -> dict:
        rows = [
            {"depth_rmse": v, "scale_error": v / 10, "coherency": coh, "iou_2d": 0.9, "iou_3d": 0.8, "delta1": 1.0}
            for v in vals
        ]
        return merge_results([{"method": method, "panoramas": rows}])

    a, b = result("mono", [0.5, 0.7], None), result("learned", [0.1, 0.2, 0.6], 0.05)
    assert a["mean"]["depth_rmse"] == pytest.approx(0.6) and a["mean"]["coherency"] is None
    assert b["median"]["depth_rmse"] == pytest.approx(0.2)
    pooled = merge_results([a, b])
    assert pooled["method"] == "mixed" and pooled["count"] == 5
    assert pooled["mean"]["depth_rmse"] == pytest.approx(2.1 / 5)
    table = summarise([a, b]).splitlines()
    assert table[0] == "| Method | Depth RMSE (m) | Scale error (m) | Coherency (m) | 2D IoU | 3D IoU |"
    assert table[1] == "|---|---:|---:|---:|---:|---:|"
    assert table[2] == "| mono | 0.600 | 0.060 | - | 0.900 | 0.800 |"
    assert table[3] == "| learned | 0.300 | 0.030 | 0.050 | 0.900 | 0.800 |"
    med = summarise([b], names=["ours"], stat="median", digits=2).splitlines()
    assert med[2] == "| ours | 0.20 | 0.02 | 0.05 | 0.90 | 0.80 |"
    with pytest.raises(ValueError, match="stat"):
        summarise([a], stat="max")
