"""Synthetic storeys (``layoutmvs generate --storey``): the plan's truth and the renderer that sees through doors."""

from __future__ import annotations

import math
from collections import deque
from pathlib import Path

import numpy as np
import pytest
import torch
from shapely.geometry import LineString, Point, Polygon

from layoutmvs.cli.main import main
from layoutmvs.formats.folder import read_scene, validate_scene
from layoutmvs.geometry import yaw_pose
from layoutmvs.layout.room_layout import layout_raycast
from layoutmvs.synthetic.generate import GeneratorConfig
from layoutmvs.synthetic.render import cast_view
from layoutmvs.synthetic.rooms import SyntheticRoom
from layoutmvs.synthetic.storey import StoreyConfig, random_storey, storey_cameras
from layoutmvs.synthetic.storey_render import cast_storey, storey_geometry
from layoutmvs.synthetic.storey_scene import generate_storey_scene

SEEDS = range(12)


def _plan(seed: int, **kw):
    cfg = StoreyConfig(**kw)
    rng = np.random.default_rng([seed, 0])
    storey = random_storey(rng, cfg)
    return storey, storey_cameras(rng, storey, cfg), cfg


@pytest.mark.parametrize("seed", SEEDS)
def test_plan_partitions_and_walls_have_their_thickness(seed: int) -> None:
    storey, cams, cfg = _plan(seed)
    assert cfg.rooms_min <= len(storey.rooms) <= cfg.rooms_max
    polys = {r.id: Polygon(r.polygon) for r in storey.rooms}
    for p in polys.values():
        assert p.is_valid and p.exterior.is_ccw
    ids = sorted(polys)
    for i, a in enumerate(ids):
        for b in ids[i + 1 :]:
            assert polys[a].intersection(polys[b]).area < 1e-9
    for w in storey.walls:
        d = (w.line[1] - w.line[0]) / np.linalg.norm(w.line[1] - w.line[0])
        n = np.array([-d[1], d[0]])
        mid = w.line.mean(0)
        faces = [Point(mid + n * w.thickness / 2), Point(mid - n * w.thickness / 2)]
        if len(w.rooms) == 2:  # the two rooms' facing edges are the wall's thickness apart
            a, b = (polys[r] for r in w.rooms)
            assert min(a.boundary.distance(faces[0]) + b.boundary.distance(faces[1]),
                       a.boundary.distance(faces[1]) + b.boundary.distance(faces[0])) < 1e-6  # fmt: skip
            assert abs(a.distance(b) - w.thickness) < 1e-6
            assert w.thickness == storey.thickness
        else:
            assert min(polys[w.rooms[0]].boundary.distance(f) for f in faces) < 1e-6
            assert w.thickness == storey.outer_thickness
    # every room reachable through the openings; each opening lies inside its wall
    walls = {w.id: w for w in storey.walls}
    adj: dict[str, set[str]] = {r: set() for r in ids}
    for o in storey.openings:
        a, b = o.rooms
        adj[a].add(b)
        adj[b].add(a)
        line = LineString(walls[o.wall].line)
        assert set(walls[o.wall].rooms) == {a, b}
        for end in o.segment():
            assert line.distance(Point(end)) < 1e-6
        assert 0.8 <= o.width <= 1.0 if o.kind == "door" else 1.5 <= o.width <= 3.0
    seen, todo = {ids[0]}, deque([ids[0]])
    while todo:
        for nb in adj[todo.popleft()] - seen:
            seen.add(nb)
            todo.append(nb)
    assert seen == set(ids)
    # views: inside their room, clear of its walls, one height
    per_room = {r: 0 for r in ids}
    for room, c in cams:
        per_room[room] += 1
        assert polys[room].contains(Point(c[:2]))
        assert polys[room].exterior.distance(Point(c[:2])) >= cfg.clearance - 1e-9
        assert 1.2 <= c[2] <= 1.7 and c[2] == cams[0][1][2]
    assert all(cfg.views_min <= k <= cfg.views_max for k in per_room.values())


def test_open_plan_and_skewed_walls_occur() -> None:
    merged = skewed = 0
    for seed in range(8):
        storey, _, _ = _plan(seed, open_plan=0.5, non_manhattan=1.0)
        merged += sum(len(r.cells) > 1 for r in storey.rooms)
        if storey.skewed:
            skewed += 1
            d = np.array([w.line[1] - w.line[0] for w in storey.walls])
            assert (np.abs(d).min(axis=1) > 1e-3).any()  # a wall that is not axis-aligned
    assert merged > 0 and skewed > 0


def _views(seed: int, height: int = 64):
    storey, cams, _ = _plan(seed, rooms_min=3, rooms_max=6)
    geom = storey_geometry(storey)
    rng = np.random.default_rng(seed)
    for room_id, c in cams:
        T = yaw_pose(torch.tensor(float(rng.uniform(-math.pi, math.pi)), dtype=torch.float64), torch.as_tensor(c))
        yield storey, geom, room_id, T.numpy()


def _gap_columns(storey, room, T, width: int, margin: float):
    """Per column: whether the own-room layout hit lies in an opening's gap (``inside``), near one (``near``)."""
    rays = layout_raycast(room.polygon, storey.floor_z, storey.ceiling_z, T, width // 2, width)
    o = T[:2, 3]
    hits = o + rays.col_r.numpy()[:, None] * rays.col_dir.numpy()
    inside = np.zeros(width, bool)
    near = np.zeros(width, bool)
    door_cols = np.zeros(width, bool)
    for op in storey.openings:
        if room.id not in op.rooms:
            continue
        rel = hits - op.center
        along = np.abs(rel @ op.direction)
        across = np.abs(rel @ np.array([-op.direction[1], op.direction[0]]))
        inn = (along < op.width / 2 - margin) & (across < op.thickness / 2 + 0.01)
        near |= (along < op.width / 2 + margin) & (across < op.thickness / 2 + margin)
        inside |= inn
        if op.kind == "door":
            door_cols |= inn
    return inside, near, door_cols, rays


@pytest.mark.parametrize("seed", [0, 3, 5])
def test_depth_is_the_single_room_range_away_from_openings_and_farther_through_them(seed: int) -> None:
    h, w = 32, 64
    checked_through = lintel_rows = 0
    for storey, geom, room_id, T in _views(seed, h):
        k = storey.room_index(room_id)
        room = storey.rooms[k]
        cast = cast_storey(geom, k, T, h, appearance=False)
        single = cast_view(SyntheticRoom(room.polygon, storey.floor_z, storey.ceiling_z, "storey"), T, h, w, False)
        inside, near, door_cols, rays = _gap_columns(storey, room, T, w, 0.05)
        depth, lay = cast.depth.numpy(), single.depth.numpy()  # the single-room renderer: an independent cast
        far = ~near
        np.testing.assert_allclose(depth[:, far], lay[:, far], rtol=1e-4, atol=1e-4)
        assert np.array_equal(cast.room.numpy()[:, far], np.full((h, int(far.sum())), k))
        if inside.any():
            horizon = [h // 2 - 1, h // 2]  # rows at the camera height: below every door's top
            assert (depth[horizon][:, inside] > lay[horizon][:, inside] + 0.05).all()
            checked_through += 1
        # above a door's top the lintel is hit at the wall: the layout range
        zc = T[2, 3]
        phi = math.pi * (0.5 - (np.arange(h) + 0.5) / h)
        for j in np.nonzero(door_cols)[0]:
            z = zc + rays.col_r[j].item() * np.tan(phi)
            rows = (z > storey.door_height + 0.05) & (z < storey.ceiling_z - 0.05)
            np.testing.assert_allclose(depth[rows, j], lay[rows, j], rtol=1e-4, atol=1e-4)
            assert (cast.surface.numpy()[rows, j] == 2).all()
            lintel_rows += int(rows.sum())
    assert checked_through > 0 and lintel_rows > 0


def test_scene_truth_views_and_determinism(tmp_path: Path) -> None:
    cfg = GeneratorConfig(height=32, supersample=1)
    st = StoreyConfig(rooms_min=3, rooms_max=5, views_max=2)
    a, b = generate_storey_scene(4, 1, cfg, st), generate_storey_scene(4, 1, cfg, st)
    validate_scene(a)  # every view inside its room; walls and openings well formed
    assert a.walls and a.openings and len(a.rooms) >= 3
    assert {p.room for p in a.panoramas} == {r.id for r in a.rooms}
    for p, q in zip(a.panoramas, b.panoramas, strict=True):
        np.testing.assert_array_equal(p.image, q.image)
        np.testing.assert_array_equal(p.depth, q.depth)
        assert p.layout.num_corners == len(a.room(p.room).floor_polygon)
        assert set(np.unique(p.semantic)) <= {1, 2, 3}
        assert (p.depth > 0).all() and (p.layout_depth > 0).all()
    assert a.metadata == b.metadata
    c = generate_storey_scene(4, 2, cfg, st)
    assert not np.array_equal(a.panoramas[0].image, c.panoramas[0].image)


def _tree_bytes(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def test_cli_generate_storey(tmp_path: Path) -> None:
    args = ["generate", "--storey", "--scenes", "1", "--seed", "2", "--height", "32", "--supersample", "1"]
    args += ["--rooms-min", "3", "--rooms-max", "4", "--views-per-room-max", "1", "--no-progress"]
    assert main([*args, "--out", str(tmp_path / "a")]) == 0
    assert main([*args, "--out", str(tmp_path / "b")]) == 0
    assert _tree_bytes(tmp_path / "a") == _tree_bytes(tmp_path / "b")
    scene = read_scene(tmp_path / "a" / "scene_00000")
    assert 3 <= len(scene.rooms) <= 4 and len(scene.panoramas) == len(scene.rooms)
    assert scene.walls and scene.openings
    assert all(p.depth is not None and p.layout is not None for p in scene.panoramas)


@pytest.mark.parametrize(
    ("bad", "needle"),
    [
        (["--rooms-min", "4"], "--rooms-min needs --storey"),
        (["--storey", "--rooms-min", "5", "--rooms-max", "4"], "--rooms-min / --rooms-max"),
        (["--storey", "--rooms-min", "0"], "--rooms-min / --rooms-max"),
        (["--storey", "--views-per-room-min", "3", "--views-per-room-max", "2"], "--views-per-room-min"),
        (["--storey", "--non-manhattan", "1.5"], "--non-manhattan"),
        (["--storey", "--preset", "real"], "--preset real"),
    ],
)
def test_cli_generate_storey_bad_options(tmp_path: Path, bad: list[str], needle: str, capsys) -> None:
    assert main(["generate", "--out", str(tmp_path / "x"), "--scenes", "1", "--no-progress", *bad]) == 2
    err = capsys.readouterr().err
    assert needle in err and err.count("\n") == 1
    assert not (tmp_path / "x").exists()
