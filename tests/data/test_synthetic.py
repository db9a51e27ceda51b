"""Synthetic rooms, materials, renderer and the ``generate`` command, checked against independent maths."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import torch
from shapely.geometry import Point, Polygon

from layoutmvs.cli.main import main
from layoutmvs.geometry import project_points, sample_equirect
from layoutmvs.synthetic.generate import GeneratorConfig, generate_scene, random_look
from layoutmvs.synthetic.materials import PHOTO_TEXTURES, photo_texture
from layoutmvs.synthetic.render import render_view
from layoutmvs.synthetic.rooms import (
    SHAPES,
    Box,
    Cylinder,
    SyntheticRoom,
    random_cameras,
    random_room,
)

H = 64


def pose(yaw: float, c) -> np.ndarray:
    T = np.eye(4)
    T[:2, :2] = [[math.cos(yaw), -math.sin(yaw)], [math.sin(yaw), math.cos(yaw)]]
    T[:3, 3] = c
    return T


def world_bearings(T: np.ndarray, h: int) -> np.ndarray:
    """(h, 2h, 3) world directions of pixel centres from DESIGN.md's formulas."""
    w = 2 * h
    theta = np.pi * (1 - 2 * (np.arange(w) + 0.5) / w)[None, :]
    phi = np.pi * (0.5 - (np.arange(h) + 0.5) / h)[:, None]
    b = np.stack(np.broadcast_arrays(np.cos(phi) * np.cos(theta), np.cos(phi) * np.sin(theta), np.sin(phi)), -1)
    return b @ T[:3, :3].T


def covisible_colour_diffs(views: list[tuple[np.ndarray, np.ndarray, np.ndarray]]) -> list[np.ndarray]:
    """For every ordered pair of views ``(T_world_cam, image (h, 2h, 3), depth (h, h2))`` that share at least
    500 co-visible pixels: the max-over-channels |colour difference| (0-255) at those pixels of view A,
    against view B sampled where A's points project (co-visible: B's depth agrees within 1 %)."""
    out = []
    for Ta, img_a, dep_a in views:
        for Tb, img_b_np, dep_b_np in views:
            if Ta is Tb:
                continue
            h, w = dep_a.shape
            Xw = Ta[:3, 3] + world_bearings(Ta, h) * dep_a[..., None]
            Tinv = np.linalg.inv(Tb)
            Xb = Xw @ Tinv[:3, :3].T + Tinv[:3, 3]
            uv, r = project_points(torch.as_tensor(Xb.astype(np.float32)), h, w)
            grid = (uv / torch.tensor([w / 2, h / 2]) - 1.0)[None]
            img_b = torch.as_tensor(img_b_np).permute(2, 0, 1)[None].float()
            dep_b = torch.as_tensor(dep_b_np)[None, None]
            col = sample_equirect(img_b, grid)[0].permute(1, 2, 0).numpy()
            near = sample_equirect(dep_b, grid, mode="nearest")[0, 0].numpy()
            lin = sample_equirect(dep_b, grid)[0, 0].numpy()
            vis = (np.abs(near - r.numpy()) < 0.01 * r.numpy()) & (np.abs(lin - r.numpy()) < 0.01 * r.numpy())
            vis &= (uv[..., 1] > 2).numpy() & (uv[..., 1] < h - 2).numpy()
            if vis.sum() >= 500:
                out.append(np.abs(col[vis] - img_a[vis].astype(np.float32)).max(-1))
    return out


def reference_layout_range(poly, fz, cz, T, h):
    """Independent numpy ray casting against wall rectangles, floor and ceiling."""
    b = world_bearings(T, h)
    c = T[:3, 3]
    best = np.full(b.shape[:2], np.inf)
    for k in range(len(poly)):
        a, e = poly[k], poly[(k + 1) % len(poly)] - poly[k]
        n = np.array([e[1], -e[0], 0.0])
        with np.errstate(divide="ignore", invalid="ignore"):
            t = ((np.array([a[0], a[1], 0.0]) - c) @ n) / (b @ n)
        p = c + t[..., None] * b
        s = ((p[..., :2] - a) @ e) / (e @ e)
        ok = (t > 0) & (s >= 0) & (s <= 1) & (p[..., 2] >= fz) & (p[..., 2] <= cz)
        best = np.where(ok & (t < best), t, best)
    with np.errstate(divide="ignore", invalid="ignore"):
        for t in ((fz - c[2]) / b[..., 2], (cz - c[2]) / b[..., 2]):
            best = np.where((t > 0) & (t < best), t, best)
    return best


@pytest.fixture(scope="module")
def scenes():
    """A few small rendered scenes of every preset (supersample 1, no jitter)."""
    out = []
    for i, preset in enumerate(["textured", "textureless", "furnished", "furnished"]):
        cfg = GeneratorConfig(
            preset=preset,
            height=H,
            supersample=1,
            views_min=2,
            views_max=3,
            shapes=(SHAPES[i % len(SHAPES)], SHAPES[(i + 3) % len(SHAPES)]),
        )
        out.append(generate_scene(11, i, cfg))
    return out


# --------------------------------------------------------------------------- rooms


@pytest.mark.parametrize("shape", SHAPES)
def test_room_shapes(shape: str) -> None:
    for seed in range(8):
        rng = np.random.default_rng([seed, SHAPES.index(shape)])
        room = random_room(rng, shape, furniture=(2, 6))
        poly = Polygon(room.polygon)
        assert poly.is_valid and poly.exterior.is_simple
        x, y = room.polygon.T
        assert np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y) > 0  # CCW
        span = (room.polygon.max(0) - room.polygon.min(0)).max()
        assert 2.5 - 1e-9 <= span <= 10 + 1e-9
        assert 2.3 <= room.ceiling_z <= 3.5
        n = len(room.polygon)
        edges = np.roll(room.polygon, -1, 0) - room.polygon
        axis_aligned = np.isclose(edges, 0, atol=1e-9).any(1)
        if shape == "non_manhattan":
            assert not axis_aligned.all()
            assert 3 <= n <= 12
        else:
            assert axis_aligned.all() and n % 2 == 0 and 4 <= n <= 12
        expect = {"rectangle": 4, "L": 6, "T": 8, "U": 8}.get(shape)
        if expect:
            assert n == expect
        for o in room.objects:
            assert poly.contains(o.footprint())
            assert o.z1 < room.ceiling_z
        for op in room.openings:
            assert 0 <= op.s0 < op.s1 <= room.wall_lengths()[op.wall]
            assert room.floor_z <= op.z0 < op.z1 < room.ceiling_z


def test_cameras_clear_of_walls_and_furniture() -> None:
    for seed in range(10):
        rng = np.random.default_rng(seed)
        room = random_room(rng, furniture=(4, 10))
        cams = random_cameras(rng, room.polygon, room.objects, 4, per_view_height=True)
        if cams is None:
            continue
        poly = Polygon(room.polygon)
        for c in cams:
            p = Point(c[:2])
            assert poly.contains(p) and poly.exterior.distance(p) >= 0.4 - 1e-9
            assert all(o.footprint().distance(p) >= 0.4 - 1e-9 for o in room.objects)
            assert 0.9 <= c[2] <= 1.9


def test_scene_cameras_and_metadata(scenes) -> None:
    for scene in scenes:
        room = scene.rooms[0]
        poly = Polygon(room.floor_polygon)
        objs = [
            Box(np.array(o["center"]), np.array(o["half"]), o["yaw"], o["z1"])
            for o in scene.metadata["objects"]
            if o["type"] == "box"
        ]
        assert 2 <= len(scene.panoramas) <= 3
        heights = set()
        for p in scene.panoramas:
            c = p.position
            heights.add(round(c[2], 9))
            assert poly.contains(Point(c[:2])) and poly.exterior.distance(Point(c[:2])) >= 0.4 - 1e-9
            assert all(o.footprint().distance(Point(c[:2])) >= 0.4 - 1e-9 for o in objs)
            np.testing.assert_allclose(p.T_world_cam[:3, 2], [0, 0, 1])
        assert len(heights) == 1  # one camera height per scene by default
        md = scene.metadata
        assert md["scene_seed"] == [11, md["index"]] and md["settings"]["height"] == H
    assert len({round(s.panoramas[0].position[2], 6) for s in scenes}) == len(scenes)


def test_photo_textures_ship_with_skimage() -> None:
    import skimage

    data = Path(skimage.__file__).parent / "data"
    for name in PHOTO_TEXTURES:
        assert (data / f"{name}.png").is_file()
        m = photo_texture(np.random.default_rng(0), name)
        assert m.texture.dtype == np.float32 and m.texture.min() >= 0 and m.texture.max() <= 1


# --------------------------------------------------------------------------- renderer


def test_maps_and_layout_range_independent(scenes) -> None:
    for scene in scenes:
        room = scene.rooms[0]
        for p in scene.panoramas:
            assert p.image.shape == (H, 2 * H, 3) and p.image.dtype == np.uint8
            assert p.semantic.dtype == np.uint8 and set(np.unique(p.semantic)) <= {1, 2, 3, 4, 5, 6}
            ei = p.extras["element_index"]
            assert ei.dtype == np.int16 and ei.min() >= 0
            planes = p.extras["element_planes"]
            assert planes.shape == (p.layout.num_corners + 2, 4) and (planes[:, 3] > 0).all()
            ref = reference_layout_range(room.floor_polygon, room.floor_z, room.ceiling_z, p.T_world_cam, H)
            np.testing.assert_allclose(p.layout_depth, ref, rtol=2e-5, atol=2e-5)
            # the layout point of each pixel lies on its element's plane
            b_cam = world_bearings(p.T_world_cam, H) @ p.T_world_cam[:3, :3]
            X = b_cam * p.layout_depth[..., None]
            res = (X * planes[ei, :3]).sum(-1) - planes[ei, 3]
            assert np.abs(res).max() < 1e-3
            # semantic labels: objects exactly where something stands in front of the layout
            in_front = p.depth < p.layout_depth - 1e-4
            np.testing.assert_array_equal(in_front, p.semantic == 6)
            np.testing.assert_array_equal(p.depth[~in_front], p.layout_depth[~in_front])
            layout_sem = np.where(ei == 0, 1, np.where(ei == 1, 2, 3))
            keep = p.semantic != 6
            sem = np.where(np.isin(p.semantic, [4, 5]), 3, p.semantic)
            np.testing.assert_array_equal(sem[keep], layout_sem[keep])


def test_openings_lie_on_their_walls(scenes) -> None:
    seen = 0
    for scene in scenes:
        room = scene.rooms[0]
        poly = room.floor_polygon
        for p in scene.panoramas:
            X = p.position + world_bearings(p.T_world_cam, H) * p.depth[..., None]
            for cls, kind in ((4, "door"), (5, "window")):
                m = p.semantic == cls
                if not m.any():
                    continue
                seen += 1
                pts = X[m]
                ok = np.zeros(len(pts), bool)
                for o in scene.metadata["openings"]:
                    if o["kind"] != kind:
                        continue
                    a, b = poly[o["wall"]], poly[(o["wall"] + 1) % len(poly)]
                    d = (b - a) / np.linalg.norm(b - a)
                    s = (pts[:, :2] - a) @ d
                    off = np.abs((pts[:, :2] - a) @ np.array([-d[1], d[0]]))
                    ok |= (
                        (off < 1e-3)
                        & (s > o["s0"] - 1e-3)
                        & (s < o["s1"] + 1e-3)
                        & (pts[:, 2] > o["z0"] - 1e-3)
                        & (pts[:, 2] < o["z1"] + 1e-3)
                    )
                assert ok.all()
    assert seen > 0


def reference_object_range(objects: list[dict], T: np.ndarray, h: int) -> np.ndarray:
    """Independent numpy range to furniture: 3D slabs in each box's frame, cylinder quadratic + caps."""
    b = world_bearings(T, h)
    c = T[:3, 3]
    best = np.full(b.shape[:2], np.inf)
    for o in objects:
        if o["type"] == "box":
            cy, sy = math.cos(o["yaw"]), math.sin(o["yaw"])
            R = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1.0]])
            ol = R.T @ (c - np.array([*o["center"], 0.0]))
            dl = b @ R
            lo = np.array([-o["half"][0], -o["half"][1], o["z0"]])
            hi = np.array([o["half"][0], o["half"][1], o["z1"]])
            with np.errstate(divide="ignore", invalid="ignore"):
                t1, t2 = (lo - ol) / dl, (hi - ol) / dl
            t_in, t_out = np.minimum(t1, t2).max(-1), np.maximum(t1, t2).min(-1)
            hit = (t_in < t_out) & (t_in > 0)
        else:
            w = c[:2] - np.array(o["center"])
            d2 = b[..., :2]
            qa = (d2 * d2).sum(-1)
            qb = (d2 @ w) / qa
            disc = qb**2 - (w @ w - o["radius"] ** 2) / qa
            t_side = -qb - np.sqrt(np.maximum(disc, 0))
            z = c[2] + t_side * b[..., 2]
            side = (disc > 0) & (t_side > 0) & (z >= o["z0"]) & (z <= o["z1"])
            with np.errstate(divide="ignore", invalid="ignore"):
                t_cap = (o["z1"] - c[2]) / b[..., 2]
            pc = c[:2] + t_cap[..., None] * d2
            cap = (t_cap > 0) & (np.linalg.norm(pc - np.array(o["center"]), axis=-1) <= o["radius"])
            t_in = np.where(side, t_side, np.where(cap, t_cap, np.inf))
            hit = side | cap
        best = np.where(hit & (t_in < best), t_in, best)
    return best


def test_full_range_independent(scenes) -> None:
    n_obj = 0
    for scene in scenes:
        room, objs = scene.rooms[0], scene.metadata["objects"]
        n_obj += len(objs)
        for p in scene.panoramas:
            lay = reference_layout_range(room.floor_polygon, room.floor_z, room.ceiling_z, p.T_world_cam, H)
            obj = reference_object_range(objs, p.T_world_cam, H)
            is_obj = obj < lay
            # pixels on a silhouette may go either way in float32: allow a handful
            assert (is_obj != (p.semantic == 6)).sum() <= 3
            both = is_obj == (p.semantic == 6)
            np.testing.assert_allclose(p.depth[both], np.minimum(obj, lay)[both], rtol=1e-4, atol=1e-4)
    assert n_obj >= 10


L_ROOM = np.array([[0, 0], [4, 0], [4, 2], [2, 2], [2, 4], [0, 4]], float)
RECT = np.array([[0, 0], [5, 0], [5, 4], [0, 4]], float)


@pytest.mark.parametrize(
    "poly, objects, cam, yaw",
    [
        # an axis-aligned box, a rotated box across the image seam (u = 0) and a cylinder
        (
            RECT,
            [
                Box(np.array([3.5, 2.0]), np.array([0.4, 0.6]), 0.0, 0.9),
                Box(np.array([1.0, 2.0]), np.array([0.3, 0.5]), 0.2, 1.6),
                Cylinder(np.array([2.5, 0.8]), 0.3, 1.1),
            ],
            (2.5, 2.0, 1.4),
            0.0,
        ),
        # a box across the seam, partly hidden behind the L's reflex corner
        (L_ROOM, [Box(np.array([1.0, 2.3]), np.array([0.5, 0.4]), 0.0, 1.2)], (3.5, 1.0, 1.5), -0.48),
    ],
)
def test_object_range_independent(poly, objects, cam, yaw) -> None:
    room = SyntheticRoom(poly, 0.0, 2.7, "test", [], objects)
    look = random_look(np.random.default_rng(0), room, "flat")
    T = pose(yaw, cam)
    out = render_view(room, look, T, H, supersample=1)
    meta = [
        {
            "type": type(o).__name__.lower(),
            **{k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in o.__dict__.items()},
        }
        for o in objects
    ]
    lay = reference_layout_range(poly, 0.0, 2.7, T, H)
    obj = reference_object_range(meta, T, H)
    is_obj = obj < lay
    assert is_obj[:, 0].any() and is_obj[:, -1].any()  # something crosses the seam
    assert (is_obj != (out.semantic == 6)).sum() <= 2
    both = is_obj == (out.semantic == 6)
    np.testing.assert_allclose(out.depth[both], np.minimum(obj, lay)[both], rtol=1e-4, atol=1e-4)


def test_corners_land_on_rendered_boundaries(scenes) -> None:
    for scene in scenes:
        room = scene.rooms[0]
        for p in scene.panoramas:
            lay, ei = p.layout, p.extras["element_index"]
            W = 2 * H
            Tinv = np.linalg.inv(p.T_world_cam)
            # project every 3D corner with the geometry module
            pts = np.array([[*q, z] for q in room.floor_polygon for z in (room.ceiling_z, room.floor_z)])
            uv, _ = project_points(torch.as_tensor(pts @ Tinv[:3, :3].T + Tinv[:3, 3]), H, W)
            uv = uv.numpy().reshape(-1, 2, 2)
            got = {(round(u, 6), round(vc, 6), round(vf, 6)) for u, vc, vf in lay.corners}
            want = {(round(a[0, 0], 6), round(a[0, 1], 6), round(a[1, 1], 6)) for a in uv}
            assert got == want
            row = ei[H // 2]
            changes = set(np.flatnonzero(row != np.roll(row, -1)).tolist())
            visible = {
                int(np.floor(u - 0.5)) % W for u, occ in zip(lay.corners[:, 0], lay.occluded, strict=True) if not occ
            }
            assert changes == visible
            v = np.arange(H)[:, None] + 0.5
            np.testing.assert_array_equal(ei == 0, v < lay.ceiling_boundary[None, :])
            np.testing.assert_array_equal(ei == 1, v > lay.floor_boundary[None, :])


def test_photometric_consistency_between_views() -> None:
    """Where view B sees the point view A sees, their colours agree.

    Bound (0-255 units, supersample 1, no jitter, smooth procedural textures and
    view-independent shading): median |diff| <= 1 and 95th percentile <= 4 over
    the co-visible pixels of every pair (measured: ~0.45 and <= 1.7); the residual
    is bilinear resampling and 8-bit rounding (silhouette pixels reach ~110).
    """
    cfg = GeneratorConfig(preset="furnished", height=128, supersample=1, views_min=3, views_max=3, smooth_textures=True)
    scene = generate_scene(3, 0, cfg)
    diffs = covisible_colour_diffs([(p.T_world_cam, p.image, p.depth) for p in scene.panoramas])
    for diff in diffs:
        assert np.median(diff) <= 1.0 and np.percentile(diff, 95) <= 4.0, (
            np.median(diff),
            np.percentile(diff, 95),
        )
    assert len(diffs) >= 2


def test_supersampling_and_jitter() -> None:
    rng = np.random.default_rng(4)
    room = random_room(rng, "L")
    look = random_look(rng, room, "textured")
    cam = random_cameras(rng, room.polygon, room.objects, 1)[0]
    T = pose(0.4, cam)
    a = render_view(room, look, T, 32, supersample=1)
    b = render_view(room, look, T, 32, supersample=2)
    c = render_view(room, look, T, 32, supersample=2, exposure=1.2, white_balance=(1.0, 0.9, 1.1))
    assert b.image.shape == a.image.shape
    np.testing.assert_array_equal(a.depth, b.depth)
    np.testing.assert_array_equal(a.semantic, b.semantic)
    assert np.abs(a.image.astype(int) - b.image.astype(int)).mean() < 20
    assert not np.array_equal(b.image, c.image)
    with pytest.raises(ValueError):
        render_view(room, look, T, 33)
    with pytest.raises(ValueError):
        render_view(room, look, T, 32, supersample=0)


def test_generation_is_deterministic() -> None:
    cfg = GeneratorConfig(preset="mixed", height=32, views_min=2, views_max=2)
    s1, s2, s3 = generate_scene(7, 2, cfg), generate_scene(7, 2, cfg), generate_scene(7, 3, cfg)
    for p, q in zip(s1.panoramas, s2.panoramas, strict=True):
        np.testing.assert_array_equal(p.image, q.image)
        np.testing.assert_array_equal(p.depth, q.depth)
        np.testing.assert_array_equal(p.T_world_cam, q.T_world_cam)
    assert s1.metadata == s2.metadata
    assert not np.array_equal(s1.rooms[0].floor_polygon, s3.rooms[0].floor_polygon)


# --------------------------------------------------------------------------- CLI


def _tree_bytes(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def test_cli_generate(tmp_path: Path) -> None:
    from layoutmvs.formats.folder import read_scene

    args = [
        "generate",
        "--scenes",
        "2",
        "--seed",
        "3",
        "--height",
        "32",
        "--views-max",
        "2",
        "--no-progress",
        "--preset",
        "mixed",
    ]
    assert main([*args, "--out", str(tmp_path / "a"), "--workers", "2"]) == 0
    assert main([*args, "--out", str(tmp_path / "b"), "--workers", "1"]) == 0
    a, b = _tree_bytes(tmp_path / "a"), _tree_bytes(tmp_path / "b")
    assert a == b
    presets = {read_scene(tmp_path / "a" / f"scene_{i:05d}").metadata["preset"] for i in range(2)}
    assert "real" in presets  # the photo-real camera (noise, JPEG) is a pure function of the seed too
    for i in range(2):
        root = tmp_path / "a" / f"scene_{i:05d}"
        scene = read_scene(root)
        assert scene.metadata["scene_seed"] == [3, i]
        for p in scene.panoramas:
            for sub, ext in (
                ("rgb", "png"),
                ("semantic", "png"),
                ("depth", "png"),
                ("layout_depth", "png"),
                ("layout", "json"),
            ):
                assert (root / sub / f"{p.id}.{ext}").is_file()
            assert p.image.shape == (32, 64, 3)
            assert p.layout.num_corners == len(scene.rooms[0].floor_polygon)


@pytest.mark.parametrize(
    "bad",
    [
        ["--scenes", "0"],
        ["--scenes", "1", "--height", "33"],
        ["--scenes", "1", "--views-min", "3", "--views-max", "2"],
        ["--scenes", "1", "--workers", "0"],
    ],
)
def test_cli_generate_bad_arguments(tmp_path: Path, bad: list[str], capsys) -> None:
    assert main(["generate", "--out", str(tmp_path / "x"), "--no-progress", *bad]) == 2
    assert "error" in capsys.readouterr().err
