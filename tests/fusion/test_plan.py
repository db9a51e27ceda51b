"""``layoutmvs.fusion.plan``: the storey plan of a synthetic storey (``tests/fusion/storey.py``), and plan.json."""

from __future__ import annotations

import json
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch
from plan_storey import CEIL, DOOR, FLOOR, LEAK, TRUE_ROOMS, VIEWS, box, pose, record, storey_records
from shapely.geometry import Polygon

from layoutmvs.formats.plan import PlanSettings, plan_from_json, read_plan, write_plan
from layoutmvs.fusion.fuse import check_fusion_options, fuse_records
from layoutmvs.fusion.plan import build_plan
from layoutmvs.layout.room_layout import room_layout_range


def depth_rmse(pred: torch.Tensor, gt: torch.Tensor) -> float:
    """RMS of pred - gt over the pixels with a true range (docs/design.md's depth RMSE)."""
    ok = gt > 0
    return float(torch.sqrt(((pred - gt)[ok] ** 2).mean()))


def _plan(records=None, **settings):
    records = records if records is not None else storey_records()
    fused = fuse_records(records)
    return fused, build_plan(fused.scene, records, PlanSettings(**settings))


def _room_of(plan, pid):
    return next(r for r in plan.rooms if pid in r.views)


def _wall_between(plan, a, b):
    ra, rb = _room_of(plan, a).id, _room_of(plan, b).id
    return [w for w in plan.walls if set(w.rooms) == {ra, rb}]


def test_rooms_partition_the_storey() -> None:
    fused, plan = _plan()
    polys = [Polygon(r.polygon) for r in plan.rooms]
    assert all(p.is_valid and p.exterior.is_ccw for p in polys)
    for i in range(len(polys)):
        for j in range(i + 1, len(polys)):
            assert polys[i].intersection(polys[j]).area < 1e-9
    # the fused rooms of A and B overlap (b3 sees B 0.3 m wider, into A): the plan's do not
    rooms = {tuple(r["views"]): Polygon(r["floor_polygon"]) for r in fused.scene["rooms"]}
    assert rooms[("a1", "a2")].intersection(rooms[("b1", "b2", "b3")]).area > 0.3
    assert [r.id for r in plan.rooms] == ["R1", "R2", "R3"]
    assert [r.area for r in plan.rooms] == sorted((r.area for r in plan.rooms), reverse=True)
    for r in plan.rooms:
        assert r.area == pytest.approx(Polygon(r.polygon).area)
        assert r.ceiling_height == pytest.approx(CEIL - FLOOR, abs=0.05)
    # each plan room is close to its true room (faces fitted at the shared walls' centre -/+ thickness / 2)
    for pid, true in (("a1", "A"), ("b1", "B"), ("c1", "C")):
        p, t = Polygon(_room_of(plan, pid).polygon), Polygon(TRUE_ROOMS[true])
        assert p.intersection(t).area / p.union(t).area > 0.98


def test_a_shared_wall_seen_from_both_sides_has_its_measured_thickness() -> None:
    _, plan = _plan()
    (ab,) = _wall_between(plan, "a1", "b1")
    (ac,) = _wall_between(plan, "a1", "c1")
    (bc,) = _wall_between(plan, "b1", "c2")
    for wall, truth in ((ab, 0.2), (ac, 0.15), (bc, 0.15)):
        assert wall.thickness_source in ("measured", "pooled")
        assert abs(wall.thickness - truth) <= 0.02
    # the storey's pooled thickness: A|C and B|C agree (0.15), A|B keeps its own 0.2 (more than 0.04 off)
    assert ab.thickness_source == "measured" and ac.thickness_source == bc.thickness_source == "pooled"
    assert ac.thickness == bc.thickness
    # the centre line of A|B lies midway, at x = 5.1, and spans the wall
    (x0, y0), (x1, y1) = ab.line
    assert x0 == pytest.approx(5.1, abs=0.03) and x1 == pytest.approx(5.1, abs=0.03)
    assert abs(y1 - y0) == pytest.approx(4.0, abs=0.1)
    # each room's face lies at centre -/+ thickness / 2: A ends at x = 5.1 - t/2, B starts at 5.1 + t/2
    xa = max(x for x, _ in _room_of(plan, "a1").polygon)
    xb = min(x for x, _ in _room_of(plan, "b1").polygon)
    assert xb - xa == pytest.approx(ab.thickness, abs=1e-6)
    assert 0.5 * (xa + xb) == pytest.approx(x0, abs=1e-6)
    # outer walls: one room, the default thickness, offset outward by half of it
    outer = [w for w in plan.walls if len(w.rooms) == 1]
    assert outer and all(w.thickness == 0.15 and w.thickness_source == "assumed" for w in outer)
    confs = {w.confidence for r in plan.rooms for w in r.walls}
    assert "measured" in confs
    # a view whose walls were not measured: the wall's thickness is assumed
    recs = storey_records()
    rng = np.random.default_rng(1)
    recs = [record(r.pano_id, np.asarray(r.T_world_cam), VIEWS[r.pano_id][2], rng, 0.01, measured=False) for r in recs]
    _, plan2 = _plan(recs)
    (ab2,) = _wall_between(plan2, "a1", "b1")
    assert ab2.thickness_source == "assumed" and ab2.thickness == 0.15


def test_an_open_plan_space_is_one_room_and_a_wall_keeps_rooms_apart() -> None:
    fused, plan = _plan()
    assert len(fused.scene["rooms"]) == 4  # fusion keeps c1 and c2 apart (their floors overlap by 36 %)
    c = _room_of(plan, "c1")
    assert c is _room_of(plan, "c2") and len(c.source_rooms) == 2 and len(plan.rooms) == 3
    _, apart = _plan(merge_open_plan=False)
    assert len(apart.rooms) == 4 and _room_of(apart, "c1") is not _room_of(apart, "c2")
    # a2's visible floor reaches into B (through the door): with any overlap enough to merge, the wall between
    # A and B still keeps them apart
    recs = {r.pano_id: r for r in storey_records()}
    a2, b1 = Polygon(recs["a2"].floor_polygon), Polygon(recs["b1"].floor_polygon)
    assert a2.intersection(b1).area / min(a2.area, b1.area) > 0.05
    _, eager = _plan(merge_overlap=0.05)
    assert _room_of(eager, "a1") is not _room_of(eager, "b1")
    assert _room_of(eager, "c1") is _room_of(eager, "c2")


def test_an_opening_where_a_views_floor_crosses_the_wall() -> None:
    _, plan = _plan()
    (ab,) = _wall_between(plan, "a1", "b1")
    (op,) = plan.openings
    assert op.wall == ab.id and set(op.rooms) == set(ab.rooms)
    assert op.center[0] == pytest.approx(DOOR[0], abs=0.05) and op.center[1] == pytest.approx(DOOR[1], abs=0.05)
    assert op.width == pytest.approx(DOOR[2], abs=0.05) and op.kind == "door"
    assert "a2" in op.views and "a1" not in op.views
    assert "b1" in op.views  # b1's camera lies inside a2's visible floor, seen through the door
    _, closed = _plan(storey_records(leak=False))
    assert closed.openings == ()
    # a wide crossing is a passage
    wide = np.array([[0, 0], [5, 0], [5, 0.5], [7, 0.5], [7, 2.4], [5, 2.4], [5, 4], [0, 4]], dtype=np.float64)
    recs = [replace(r, floor_polygon=wide) if r.pano_id == "a2" else r for r in storey_records()]
    _, wide_plan = _plan(recs)
    (op2,) = wide_plan.openings
    assert op2.kind == "passage" and op2.width == pytest.approx(1.9, abs=0.05)
    assert LEAK.shape == (8, 2)


def test_manhattan_snaps_are_recorded() -> None:
    recs = storey_records()
    c, s = math.cos(math.radians(3.0)), math.sin(math.radians(3.0))
    tilted = (VIEWS["c1"][2] - [2.75, 6.15]) @ np.array([[c, s], [-s, c]]) + [2.75, 6.15]
    rng = np.random.default_rng(5)
    recs = [record("c1", np.asarray(r.T_world_cam), tilted, rng, 0.0) if r.pano_id == "c1" else r for r in recs]
    _, off = _plan(recs)
    assert off.directions_deg is None and off.snaps == ()
    _, plan = _plan(recs, manhattan=True)
    assert plan.directions_deg is not None and abs(((plan.directions_deg[0] + 45) % 90) - 45) < 0.5
    assert plan.snaps and all(
        abs(((s.from_deg - s.to_deg + 45) % 90) - 45) == pytest.approx(3.0, abs=0.3) for s in plan.snaps
    )
    assert {s.wall for s in plan.snaps} <= {w.id for w in plan.walls}
    for r in plan.rooms:  # every wall of the plan is axis-aligned
        pts = np.asarray(r.polygon)
        d = np.roll(pts, -1, axis=0) - pts
        ang = np.degrees(np.arctan2(d[:, 1], d[:, 0])) % 90.0
        assert np.all(np.minimum(ang, 90 - ang) < 0.5)


def test_plan_json_round_trip_and_refusals(tmp_path: Path) -> None:
    _, plan = _plan()
    write_plan(tmp_path / "plan.json", plan)
    back = read_plan(tmp_path)
    assert back is not None and back.to_json() == plan.to_json()
    write_plan(tmp_path / "again.json", back)
    assert (tmp_path / "again.json").read_bytes() == (tmp_path / "plan.json").read_bytes()
    assert read_plan(tmp_path / "none") is None
    assert read_plan(tmp_path / "plan.json").to_json() == plan.to_json()  # type: ignore[union-attr]
    good = json.loads((tmp_path / "plan.json").read_text())

    def bad(edit, match):
        data = json.loads(json.dumps(good))
        edit(data)
        with pytest.raises(ValueError, match=match):
            plan_from_json(data)

    bad(lambda d: d.update(version=3), r"^plan.json: version: expected 1 or 2")
    bad(lambda d: d.pop("opening_sources"), r"^plan.json: opening_sources: missing")
    bad(lambda d: d.update(opening_sources=["floor", "x-ray"]), r"^plan.json: opening_sources: expected distinct")
    bad(lambda d: d["openings"][0].update(evidence=[]), r"^plan.json: openings\[0\].evidence: expected some of")
    bad(lambda d: d["openings"][0].update(evidence=["photometric"]), r"openings\[0\].evidence: expected some of")
    bad(lambda d: d["openings"][0].pop("score"), r"^plan.json: openings\[0\].score: missing")
    bad(lambda d: d["openings"][0].update(score="high"), r"^plan.json: openings\[0\].score")
    bad(lambda d: d.update(units="metres"), r"^plan.json: units")
    bad(lambda d: d["settings"].update(manhattan="yes"), r"^plan.json: settings.manhattan")
    bad(lambda d: d["settings"].update(default_thickness=-1), r"^plan.json: settings.default_thickness")
    bad(lambda d: d["rooms"][0].update(id="X1"), r"^plan.json: rooms\[0\].id")
    bad(lambda d: d["rooms"][0].update(polygon=d["rooms"][0]["polygon"][::-1]), r"rooms\[0\].polygon: .*counter")
    bad(lambda d: d["rooms"][0].update(area=1.0), r"rooms\[0\].area")
    bad(lambda d: d["rooms"][1].update(polygon=d["rooms"][0]["polygon"], area=d["rooms"][0]["area"]), "overlap")
    bad(lambda d: d["rooms"][0].update(ceiling_z=-5.0), r"rooms\[0\].ceiling_z")
    bad(lambda d: d["walls"][0].update(rooms=["R1", "R9"]), r"^plan.json: walls\[0\].rooms")
    bad(lambda d: d["walls"][0].update(thickness=-0.1), r"walls\[0\].thickness")
    bad(lambda d: d["walls"][0].update(thickness_source="guessed"), r"walls\[0\].thickness_source")
    bad(lambda d: d["rooms"][0]["walls"][0].update(confidence="sure"), r"rooms\[0\].walls\[0\].confidence")
    bad(lambda d: d["openings"][0].update(kind="window"), r"^plan.json: openings\[0\].kind")
    bad(lambda d: d["openings"][0].update(width=0), r"openings\[0\].width")
    bad(lambda d: d["openings"][0].update(wall="W99"), r"openings\[0\].wall")
    bad(lambda d: d.pop("walls"), r"^plan.json: walls: missing")
    bad(lambda d: d["rooms"][0]["views"].append("../x"), r"^plan.json: rooms\[0\].views: invalid panorama id")
    bad(lambda d: d["rooms"][0].update(name="x" * 201), r"rooms\[0\].name")
    bad(lambda d: d["settings"].update(colour="red"), r"^plan.json: settings: unknown key")
    with pytest.raises(ValueError, match="plan.json: expected an object"):
        plan_from_json([good])
    (tmp_path / "cut").mkdir()
    (tmp_path / "cut" / "plan.json").write_text((tmp_path / "plan.json").read_text()[:200])
    with pytest.raises(ValueError, match="plan.json"):
        read_plan(tmp_path / "cut")
    # the contract's first plan.json had five settings: the others read as their defaults
    first = json.loads(json.dumps(good))
    for key in ("merge_overlap", "angle_tol_deg", "min_opening", "passage_width"):
        del first["settings"][key]
    assert plan_from_json(first).settings == PlanSettings()
    # version 1 had no opening evidence: every opening was a floor crossing
    v1 = json.loads(json.dumps(good))
    v1["version"] = 1
    del v1["opening_sources"]
    for o in v1["openings"]:
        del o["evidence"], o["score"]
    old = plan_from_json(v1)
    assert old.opening_sources == ("floor",) and all(o.evidence == ("floor",) and o.score is None for o in old.openings)
    assert old.to_json()["version"] == 2 and plan_from_json(old.to_json()) == old


def test_the_plan_is_deterministic_and_checks_its_options() -> None:
    _, a = _plan()
    _, b = _plan()
    assert a.to_json() == b.to_json()
    check_fusion_options(manhattan=True, wall_thickness=0.2, merge_open_plan=False, tol=0.2)
    with pytest.raises(ValueError, match=r"^plan option wall_thickness \(--wall-thickness\): -1 is outside"):
        check_fusion_options(wall_thickness=-1.0)
    with pytest.raises(ValueError, match=r"^plan option manhattan \(--manhattan\): expected true or false"):
        check_fusion_options(manhattan="yes")
    with pytest.raises(ValueError, match="unknown"):
        check_fusion_options(wall_thicknes=0.2)


def test_a_view_renders_no_worse_from_its_plan_room_than_from_its_fused_room() -> None:
    fused, plan = _plan()
    by_views = {v: r for r in fused.scene["rooms"] for v in r["views"]}
    worse, better = [], []
    for pid, (true, (x, y), _) in VIEWS.items():
        T = pose(0.0, x, y, 1.5)
        gt, _ = room_layout_range(TRUE_ROOMS[true], FLOOR, CEIL, T, 64, 128)
        fr = by_views[pid]
        f_rng, _ = room_layout_range(np.asarray(fr["floor_polygon"]), fr["floor_z"], fr["ceiling_z"], T, 64, 128)
        pr = _room_of(plan, pid)
        p_rng, _ = room_layout_range(np.asarray(pr.polygon), pr.floor_z, pr.ceiling_z, T, 64, 128)
        ef, ep = depth_rmse(f_rng, gt), depth_rmse(p_rng, gt)
        (worse if ep > ef + 0.01 else better).append((pid, ef, ep))
    assert not worse, worse
    b1 = {pid: (ef, ep) for pid, ef, ep in better}["b1"]
    assert b1[1] < b1[0]  # B's fused room reaches 0.3 m into A; its plan room does not


def test_the_plan_never_raises_on_noisy_views() -> None:
    """Per-view walls moved up to 0.5 m and turned up to 8 degrees, box and L-shaped rooms, both fusion modes,
    Manhattan on and off: a plan that reads back (a partition), every time."""
    rng = np.random.default_rng(0)
    ell = np.array([[0.0, 0.0], [5.0, 0.0], [5.0, 2.0], [2.0, 2.0], [2.0, 4.0], [0.0, 4.0]])
    cams = {0: [(1.0, 1.0), (3.0, 2.0), (2.0, 0.6)], 1: [(1.0, 1.0), (4.0, 1.0), (1.0, 3.0)]}
    for trial in range(8):
        poly = box(0, 0, 4, 3) if trial % 2 == 0 else ell
        recs = []
        for v, (x, y) in enumerate(cams[trial % 2]):
            rec = record(f"v{v}", pose(float(rng.uniform(-3, 3)), x, y, 1.5), poly, rng, 0.0)
            els = list(rec.elements)
            for k in range(2, len(els)):
                turn = math.radians(rng.uniform(-8, 8))
                n = els[k].normal
                normal = np.array(
                    [n[0] * math.cos(turn) - n[1] * math.sin(turn), n[0] * math.sin(turn) + n[1] * math.cos(turn), 0.0]
                )
                els[k] = replace(els[k], normal=normal, distance=els[k].distance + rng.uniform(-0.5, 0.5))
            recs.append(replace(rec, elements=tuple(els)))
        for mode in ("elements", "room"):
            fused = fuse_records(recs, mode=mode)
            for manhattan in (False, True):
                plan = build_plan(fused.scene, recs, PlanSettings(manhattan=manhattan, merge_open_plan=bool(trial % 3)))
                assert plan_from_json(plan.to_json()).to_json() == plan.to_json()
                assert sorted(v for r in plan.rooms for v in r.views) == ["v0", "v1", "v2"]


def test_a_generated_storey_fused_into_a_plan_and_evaluated(tmp_path: Path, capsys) -> None:
    """``generate --storey`` (4 rooms with walls of a thickness), ``mono`` on the true 2D layouts at the true camera
    height, ``fuse``, ``evaluate``: the plan has the true rooms, partitions the storey and fits the truth. The
    generated layouts stop at the walls (no view's floor reaches through a doorway): the openings come from the
    panoramas (64 px high here), each shown by views of both its rooms; with the scene gone, from the floors only:
    none."""
    from layoutmvs.cli.main import main

    gen = ["generate", "--out", str(tmp_path / "gen"), "--scenes", "1", "--height", "64", "--seed", "3", "--storey"]
    assert main([*gen, "--rooms-min", "4", "--rooms-max", "4", "--no-progress"]) == 0
    scene = tmp_path / "gen" / "scene_00000"
    data = json.loads((scene / "scene.json").read_text())
    floor = {r["id"]: r["floor_z"] for r in data["rooms"]}
    heights = [p["T_world_cam"][2][3] - floor[p["room"]] for p in data["panoramas"]]
    rec, fused, metrics = tmp_path / "rec", tmp_path / "fused", tmp_path / "m.json"
    argv = ["reconstruct", str(scene), "--out", str(rec), "--method", "mono", "--layouts", str(scene / "layout")]
    assert main([*argv, "-o", f"camera_height={float(np.median(heights))}", "-q"]) == 0
    assert main(["fuse", str(rec), "--out", str(fused), "--mode", "room", "--tol", "0.3"]) == 0
    assert main(["evaluate", str(fused), str(scene), "--out", str(metrics)]) == 0
    assert "storey plan: plan IoU" in capsys.readouterr().out
    plan = json.loads(metrics.read_text())["plan"]
    assert plan["rooms"] == {"plan": 4, "true": 4} and plan["overlap"] == 0.0
    assert plan["plan_iou"] > 0.95 and plan["room_iou"] > 0.95 and plan["area_error"] < 0.05
    assert sorted(plan["matched"].values()) == sorted(floor)
    assert len(data["openings"]) == 3 and plan["opening_recall"] >= 2 / 3
    written = read_plan(fused)
    assert written is not None and written.opening_sources == ("floor", "photometric") and written.openings
    for o in written.openings:
        assert o.evidence == ("photometric",) and o.score is not None and o.score > 0
        for rid in o.rooms:  # views of both rooms show it
            assert set(o.views) & set(written.room(rid).views)
    (tmp_path / "gen").rename(tmp_path / "gone")
    assert main(["fuse", str(rec), "--out", str(tmp_path / "blind"), "--mode", "room", "--tol", "0.3"]) == 0
    blind = read_plan(tmp_path / "blind")
    assert blind is not None and blind.opening_sources == ("floor",) and blind.openings == ()
    assert plan["wall_thickness_error"] is not None and plan["wall_thickness_error"] < 0.1  # assumed 0.15 m


def test_a_grid_of_rooms_shares_every_inner_wall() -> None:
    """3 x 3 rooms of 4 x 4 m behind 0.15 m walls, two views each: 9 rooms, 12 shared walls (2 * 3 * 2), each
    measured within 5 cm of 0.15 m, 12 outer walls, and the rooms partition the storey."""
    rng = np.random.default_rng(0)
    recs = []
    for i in range(3):
        for j in range(3):
            x0, y0 = i * 4.15, j * 4.15
            for k, (dx, dy) in enumerate(((1.2, 1.3), (2.8, 2.6))):
                T = pose(0.4 * k, x0 + dx, y0 + dy, 1.5)
                recs.append(record(f"v{i}{j}{k}", T, box(x0, y0, x0 + 4, y0 + 4), rng, 0.01))
    _, plan = _plan(recs)
    shared = [w for w in plan.walls if len(w.rooms) == 2]
    assert len(plan.rooms) == 9 and len(shared) == 12 and len(plan.walls) - len(shared) == 12
    assert all(w.thickness_source == "pooled" and abs(w.thickness - 0.15) <= 0.05 for w in shared)
    assert sum(r.area for r in plan.rooms) == pytest.approx(9 * 16.0, rel=0.01)
    polys = [Polygon(r.polygon) for r in plan.rooms]
    assert all(polys[a].intersection(polys[b]).area < 1e-9 for a in range(9) for b in range(a + 1, 9))


def test_an_overlap_with_lines_beside_its_area_cuts_cleanly() -> None:
    """Two rooms touching along an edge and overlapping in a corner intersect in a polygon plus a line; GEOS
    refuses such a mixed collection in the next overlay ("mixed-dimension"): only its area is cut."""
    from shapely.geometry import LineString, Polygon
    from shapely.geometry.collection import GeometryCollection

    from layoutmvs.fusion.plan_partition import areal

    square = Polygon([(0, 0), (2, 0), (2, 2), (0, 2)])
    mixed = GeometryCollection([Polygon([(1, 1), (2, 1), (2, 2), (1, 2)]), LineString([(0, 2), (-1, 3)])])
    cut = areal(mixed)
    assert cut.geom_type == "Polygon" and cut.area == pytest.approx(1.0)
    assert square.difference(cut, grid_size=1e-6).area == pytest.approx(3.0)
    assert areal(LineString([(0, 0), (1, 1)])).is_empty
    assert areal(square) is square


def test_a_measured_face_stays_where_it_was_measured() -> None:
    """Rooms A (0..5, measured) and B (views that measured nothing, their layouts putting B's west face at x 5.1,
    0.1 m from A's): the shared wall takes the assumed 0.15 m from A's measured face, not midway between the two,
    so A keeps its face at x 5 and B is cut back to 5.15; with B measured too the wall is the measured 0.1 m gap."""
    for b_measured in (False, True):
        rng = np.random.default_rng(0)
        recs = [
            record("a1", pose(0.2, 1.5, 1.5, 1.5), box(0, 0, 5, 4), rng, 0.0),
            record("a2", pose(1.1, 3.5, 2.5, 1.5), box(0, 0, 5, 4), rng, 0.0),
            record("b1", pose(0.7, 7.0, 1.5, 1.5), box(5.1, 0, 9.2, 4), rng, 0.0, measured=b_measured),
            record("b2", pose(2.0, 8.0, 3.0, 1.5), box(5.1, 0, 9.2, 4), rng, 0.0, measured=b_measured),
        ]
        _, plan = _plan(recs)
        (wall,) = _wall_between(plan, "a1", "b1")
        centre = 0.5 * (wall.line[0][0] + wall.line[1][0])
        a_east = max(x for x, _ in _room_of(plan, "a1").polygon)
        b_west = min(x for x, _ in _room_of(plan, "b1").polygon)
        if b_measured:
            assert wall.thickness_source == "measured" and wall.thickness == pytest.approx(0.1, abs=1e-6)
            assert centre == pytest.approx(5.05, abs=1e-6)
            assert a_east == pytest.approx(5.0, abs=1e-5) and b_west == pytest.approx(5.1, abs=1e-5)
        else:
            assert wall.thickness_source == "assumed" and wall.thickness == pytest.approx(0.15)
            assert centre == pytest.approx(5.075, abs=1e-6)  # A's face + 0.15 / 2; midway would be 5.05
            assert a_east == pytest.approx(5.0, abs=1e-5) and b_west == pytest.approx(5.15, abs=1e-5)
