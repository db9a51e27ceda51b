"""``layoutmvs.fusion.plan_render``: room mode's views rendered from their plan rooms, and faithfulness (a view
rendered from its room of the plan is no worse than its own reconstruction; issue 32, item 6)."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch
from plan_storey import CEIL, FLOOR, TRUE_ROOMS, VIEWS, storey_records

from layoutmvs.formats.record_types import ViewRecord
from layoutmvs.fusion.fuse import fuse_records
from layoutmvs.fusion.plan import build_plan
from layoutmvs.fusion.plan_render import render_from_plan
from layoutmvs.layout.room_layout import room_layout_range
from layoutmvs.methods import ViewEstimate
from layoutmvs.methods.record_builder import estimate_layout_range


def depth_rmse(pred: np.ndarray | torch.Tensor, gt: torch.Tensor) -> float:
    """RMS of pred - gt over the pixels with a true range (docs/design.md's depth RMSE)."""
    pred = torch.as_tensor(pred)
    ok = gt > 0
    return float(torch.sqrt(((pred - gt)[ok] ** 2).mean()))


def own_range(rec: ViewRecord) -> torch.Tensor:
    """The view's own layout range: its world planes taken to the camera frame, on its own 2D layout."""
    T = np.asarray(rec.T_world_cam)
    R, t = T[:3, :3], T[:3, 3]
    planes = np.array([[*(R.T @ n), d - float(n @ t)] for n, d in zip(rec.normals, rec.distances, strict=True)])
    est = ViewEstimate(planes, np.ones(len(planes), bool), np.full(len(planes), 0.6), "own")
    return estimate_layout_range(est, rec.layout_2d("test"))


def _fused(records=None):
    records = records if records is not None else storey_records()
    fused = fuse_records(records, tol=0.3, mode="room")
    plan = build_plan(fused.scene, records)
    return records, fused, plan, render_from_plan(fused, plan)


def test_each_view_is_its_plan_room_seen_from_its_camera() -> None:
    """Every view of the storey is in a plan room; its range is that room rendered from its camera (an independent
    ray cast of the plan's polygon and heights), and its record carries the room's polygon, heights and id."""
    records, fused, plan, out = _fused()
    assert [r.pano_id for r in out.records] == list(VIEWS)
    assert out.scene is fused.scene  # scene_layout.json's rooms are kept as they are
    for rec, rng in zip(out.records, out.layout_ranges, strict=True):
        room = next(r for r in plan.rooms if rec.pano_id in r.views)
        gt, _ = room_layout_range(np.asarray(room.polygon), room.floor_z, room.ceiling_z, rec.T_world_cam, 64, 128)
        assert np.abs(rng - gt.numpy()).max() < 1e-9
        assert rec.fusion["plan_room"] == room.id and rec.fusion["room_render"] is True
        assert np.allclose(rec.floor_polygon, np.asarray(room.polygon))
        assert rec.floor_z == room.floor_z and rec.ceiling_z == room.ceiling_z
        assert abs(rec.camera_height - (rec.T_world_cam[2, 3] - room.floor_z)) < 1e-12


def test_fused_views_are_no_worse_than_their_own_reconstructions() -> None:
    """On the plan's storey (a view whose floor reaches through a door, one whose layout reaches 0.3 m into the
    next room, an open-plan room two views each saw half of), each view rendered from its plan room is within 2 cm
    of its own reconstruction's depth RMSE, or better; the widened view and the half-room views are better than
    their own by at least 5 cm; and the half-room views rendered from scene_layout.json's rooms are not mended."""
    records, fused, _, out = _fused()
    own, plan_rmse, union_rmse = {}, {}, {}
    for rec, f_rng, p_rng in zip(records, fused.layout_ranges, out.layout_ranges, strict=True):
        gt, _ = room_layout_range(TRUE_ROOMS[VIEWS[rec.pano_id][0]], FLOOR, CEIL, rec.T_world_cam, 64, 128)
        own[rec.pano_id] = depth_rmse(own_range(rec), gt)
        plan_rmse[rec.pano_id] = depth_rmse(p_rng, gt)
        union_rmse[rec.pano_id] = depth_rmse(f_rng, gt)
    # b1 and b2 lose 1 to 2 cm: B's west wall is the weighted mean of theirs (x 5.2) and b3's (4.9), 10 cm off
    worse = {p: (own[p], plan_rmse[p]) for p in own if plan_rmse[p] > own[p] + 0.02}
    assert not worse, worse
    for p in ("b3", "c1", "c2"):
        assert plan_rmse[p] < own[p] - 0.05, (p, own[p], plan_rmse[p])
    for p in ("c1", "c2"):  # scene_layout.json keeps C as two rooms, each half of it; the plan merged them
        assert union_rmse[p] > plan_rmse[p] + 0.3, (p, union_rmse[p], plan_rmse[p])
    assert sum(plan_rmse.values()) < sum(own.values())


def test_a_camera_outside_its_plan_room_keeps_the_fused_rooms_rendering() -> None:
    """A plan room that no longer holds its view's camera (moved away here) leaves that view as fuse_records
    rendered it, with ``plan_room`` null; the other views are rendered from the plan."""
    records, fused, plan, _ = _fused()
    far = replace(plan.rooms[0], polygon=tuple((x + 100.0, y) for x, y in plan.rooms[0].polygon))
    moved = replace(plan, rooms=(far, *plan.rooms[1:]))
    out = render_from_plan(fused, moved)
    for rec, before, rng, f_rng in zip(out.records, fused.records, out.layout_ranges, fused.layout_ranges, strict=True):
        if rec.pano_id in far.views:
            assert rec.fusion["plan_room"] is None and np.array_equal(rng, f_rng)
            assert np.array_equal(rec.floor_polygon, before.floor_polygon)
        else:
            assert rec.fusion["plan_room"] is not None
    assert far.views


def test_elements_mode_is_left_as_it_is() -> None:
    records = storey_records()
    fused = fuse_records(records, tol=0.3, mode="elements")
    assert render_from_plan(fused, build_plan(fused.scene, records)) is fused


def test_fuse_writes_the_plan_rendered_views_and_evaluate_scores_them(tmp_path: Path) -> None:
    """``generate --storey`` (4 rooms), ``mono`` on the true 2D layouts at the median true camera height, ``fuse``
    in room mode: each written view's range is its plan room rendered from its camera, and ``evaluate``'s fused depth
    RMSE is within 1.5 cm of the per-view one (exact here: the true layouts at the true height), per view and on
    average. What remains is the plan's assumed wall thickness: mono measures no wall, so each shared wall is 0.15 m
    where the views put the faces 0.13 m apart, and each face moves 1 cm."""
    from layoutmvs.cli.main import main
    from layoutmvs.eval.layout3d_eval import evaluate_reconstruction
    from layoutmvs.formats.plan import read_plan
    from layoutmvs.formats.reconstruction_io import read_reconstruction, read_view_range

    gen = ["generate", "--out", str(tmp_path / "gen"), "--scenes", "1", "--height", "64", "--seed", "3", "--storey"]
    assert main([*gen, "--rooms-min", "4", "--rooms-max", "4", "--no-progress"]) == 0
    scene = tmp_path / "gen" / "scene_00000"
    data = json.loads((scene / "scene.json").read_text())
    floor = {r["id"]: r["floor_z"] for r in data["rooms"]}
    height = float(np.median([p["T_world_cam"][2][3] - floor[p["room"]] for p in data["panoramas"]]))
    rec, fused = tmp_path / "rec", tmp_path / "fused"
    argv = ["reconstruct", str(scene), "--out", str(rec), "--method", "mono", "--layouts", str(scene / "layout")]
    assert main([*argv, "-o", f"camera_height={height}", "-q"]) == 0
    assert main(["fuse", str(rec), "--out", str(fused), "--mode", "room", "--tol", "0.3"]) == 0
    plan = read_plan(fused)
    assert plan is not None
    for view in read_reconstruction(fused).views:
        room = next(r for r in plan.rooms if view.pano_id in r.views)
        assert view.fusion is not None and view.fusion["plan_room"] == room.id
        gt, _ = room_layout_range(np.asarray(room.polygon), room.floor_z, room.ceiling_z, view.T_world_cam, 64, 128)
        assert np.abs(read_view_range(fused, view.pano_id, (64, 128)) - gt.numpy()).max() < 1e-3  # 16-bit PNG
    per_view, fused_m = evaluate_reconstruction(rec, scene), evaluate_reconstruction(fused, scene)
    own = {r["pano_id"]: r["depth_rmse"] for r in per_view["panoramas"]}
    for row in fused_m["panoramas"]:
        assert row["depth_rmse"] <= own[row["pano_id"]] + 0.015, (row["pano_id"], own[row["pano_id"]], row)
    assert fused_m["mean"]["depth_rmse"] <= per_view["mean"]["depth_rmse"] + 0.01


def test_a_range_the_plan_renders_again_is_never_rendered_from_the_fused_room(monkeypatch) -> None:
    """Room mode renders each view from its plan room; the fused room's rendering of the same view (stage 6) is
    only read for a view the plan does not render, so it is not computed: count the full ray casts."""
    import layoutmvs.layout.room_layout as rl

    records = storey_records()
    fused = fuse_records(records, tol=0.3, mode="room")
    plan = build_plan(fused.scene, records)
    calls: list[tuple[int, int] | None] = []
    real = rl.room_layout_range

    def counting(*args, **kwargs):
        calls.append(kwargs.get("rows"))
        return real(*args, **kwargs)

    monkeypatch.setattr(rl, "room_layout_range", counting)
    out = render_from_plan(fused, plan)
    in_plan = [r.fusion["plan_room"] is not None for r in out.records]
    ranges = list(out.layout_ranges)
    full = [c for c in calls if c is None]
    assert len(full) == len(records)  # one full cast per view: the plan room's (or the fused room's fallback)
    assert all(in_plan)
    assert len(ranges) == len(records) and all(np.isfinite(r).all() for r in ranges)
