"""The ``real`` preset: exact ground truth, open doors, tripod, light, camera, determinism, CLI.

Measurements are made on the rendered maps and images with independent maths (bearings from
docs/design.md's formulas, the room's polygon, shapely), not on the renderer's internals.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
import torch
from shapely.geometry import Point, Polygon
from test_synthetic import covisible_colour_diffs, world_bearings

from layoutmvs.cli.main import main
from layoutmvs.synthetic.capture import random_camera_effects
from layoutmvs.synthetic.fixtures import AmbientOcclusion, Fixtures, Trim
from layoutmvs.synthetic.generate import GeneratorConfig, generate_scene
from layoutmvs.synthetic.lighting import bake_light_maps
from layoutmvs.synthetic.materials import flat_material
from layoutmvs.synthetic.photoreal import RealLook, random_real_scene, render_real_view
from layoutmvs.synthetic.render import Look, render_view
from layoutmvs.synthetic.rooms import SHAPES, Box, Opening, SyntheticRoom

REAL = GeneratorConfig(preset="real", height=64, supersample=1, views_min=3, views_max=3)


def _yaw_pose(yaw: float, c) -> np.ndarray:
    T = np.eye(4)
    T[:2, :2] = [[math.cos(yaw), -math.sin(yaw)], [math.sin(yaw), math.cos(yaw)]]
    T[:3, 3] = c
    return T


@pytest.fixture(scope="module")
def real_scenes():
    return [generate_scene(21, i, dataclasses.replace(REAL, shapes=(SHAPES[i % len(SHAPES)],))) for i in range(4)]


def _bare(scene) -> tuple[SyntheticRoom, Look]:
    r = scene.rooms[0]
    openings = [Opening(**o) for o in scene.metadata["openings"]]
    room = SyntheticRoom(r.floor_polygon, r.floor_z, r.ceiling_z, "bare", openings, [])
    look = Look(*(flat_material(np.full(3, 0.5)) for _ in range(5)))
    return room, look


def test_real_ground_truth_is_the_bare_room(real_scenes) -> None:
    """Layout range, element index, 2D layout and planes equal the bare room's; the full range and the
    classes differ only where furniture, a door leaf, the tripod or an open door is seen."""
    n_through = n_obj = 0
    for scene in real_scenes:
        room, look = _bare(scene)
        for p in scene.panoramas:
            bare = render_view(room, look, p.T_world_cam, 64, supersample=1)
            np.testing.assert_array_equal(p.layout_depth, bare.layout_depth)
            np.testing.assert_array_equal(p.extras["element_index"], bare.element_index)
            np.testing.assert_array_equal(p.layout.corners, bare.layout.corners)
            np.testing.assert_array_equal(p.extras["element_planes"], bare.element_planes)
            # independent: floor pixels at range camera height / sin(depression)
            b = world_bearings(p.T_world_cam, 64)
            floor = p.extras["element_index"] == 1
            cam_h = p.position[2] - scene.rooms[0].floor_z
            np.testing.assert_allclose(p.layout_depth[floor], cam_h / -b[..., 2][floor], rtol=1e-4)
            sem = p.semantic
            assert set(np.unique(sem)) <= {1, 2, 3, 4, 5, 6}
            same = np.isin(sem, [1, 2, 3, 5])
            np.testing.assert_array_equal(sem[same], bare.semantic[same])
            np.testing.assert_array_equal(p.depth[same], p.layout_depth[same])
            front = p.depth < p.layout_depth - 1e-4
            assert np.isin(sem[front], [4, 6]).all() and front[sem == 6].all()
            through = p.depth > p.layout_depth + 1e-4
            assert (sem[through] == 4).all() and (bare.semantic[through] == 4).all()
            n_through += int(through.sum())
            n_obj += int((sem == 6).sum())
    assert n_through > 0 and n_obj > 0


def test_open_doors_show_the_space_behind_the_wall(real_scenes) -> None:
    checked = 0
    for scene in real_scenes:
        r = scene.rooms[0]
        poly = Polygon(r.floor_polygon)
        fixtures = scene.metadata["fixtures"]
        for p in scene.panoramas:
            through = p.depth > p.layout_depth + 1e-4
            if not through.any():
                continue
            X = p.position + world_bearings(p.T_world_cam, 64)[through] * p.depth[through][:, None]
            inside = np.array([poly.contains(Point(x[:2])) for x in X])
            assert not inside.any()  # beyond the wall
            ok = np.zeros(len(X), bool)
            for od in fixtures["open_doors"]:
                o = scene.metadata["openings"][od["opening"]]
                a = r.floor_polygon[o["wall"]]
                d = r.floor_polygon[(o["wall"] + 1) % len(r.floor_polygon)] - a
                d = d / np.linalg.norm(d)
                s, q = (X[:, :2] - a) @ d, (X[:, :2] - a) @ np.array([d[1], -d[0]])
                eps = 1e-3
                ok |= (
                    (s > od["left"] - eps)
                    & (s < od["right"] + eps)
                    & (q > -eps)
                    & (q < od["thickness"] + od["depth"] + eps)
                    & (X[:, 2] > r.floor_z - eps)
                    & (X[:, 2] < r.floor_z + od["height"] + eps)
                )
            assert ok.all()
            checked += 1
    assert checked > 0


def test_tripod_at_the_nadir(real_scenes) -> None:
    for scene in real_scenes:
        for p, cam in zip(scene.panoramas, scene.metadata["camera"], strict=True):
            assert (p.semantic[-1] == 6).all()  # the mount fills the last row
            down = -world_bearings(p.T_world_cam, 64)[-1, :, 2]
            np.testing.assert_allclose(p.depth[-1], cam["tripod"]["mount_drop"] / down, rtol=1e-4)
            assert (p.depth[-1] < p.layout_depth[-1]).all()
            assert (p.layout_depth[-1] > p.position[2] - 1e-3).all()  # the layout still sees the floor


def test_tripod_changes_only_the_bottom_rows() -> None:
    rng = np.random.default_rng(3)
    room, look, cams = random_real_scene(rng, "L", 1)
    T = _yaw_pose(0.7, cams[0])
    fx = random_camera_effects(rng, float(cams[0][2]))
    a, _ = render_real_view(room, look, T, 64, 1, fx)
    b, _ = render_real_view(room, look, T, 64, 1, dataclasses.replace(fx, tripod=None))
    rows = np.flatnonzero((a.semantic != b.semantic).any(1))
    assert rows.min() > 48  # only near the nadir (latitude below -45 deg)
    diff = np.abs(a.image.astype(int) - b.image.astype(int)).mean(-1)
    assert diff[-2:].mean() > 10 and np.median(diff[:32]) <= 3


def _controlled(objects=(), ambient=0.5, h: int = 128):
    """A 4 x 3 m room lit by ambient light only, flat grey, no trims; neutral camera."""
    poly = np.array([[0, 0], [4, 0], [4, 3], [0, 3]], float)
    room = SyntheticRoom(poly, 0.0, 2.6, "test", [], list(objects))
    fixtures = Fixtures(Trim(0.0, 0.0, 0.07, np.full(3, 0.9)), AmbientOcclusion(), np.full(3, ambient))
    mats = [flat_material(np.full(3, 0.7)) for _ in range(5 + len(objects))]
    look = RealLook(Look(*mats[:5], mats[5:]), fixtures, bake_light_maps(room, fixtures), exposure=1.0)
    T = _yaw_pose(0.3, np.array([2.0, 1.5, 1.3]))
    out, _ = render_real_view(room, look, T, h, 1, None)
    return room, out, T


def test_ambient_occlusion_darkens_edges_and_corners() -> None:
    room, out, T = _controlled()
    gray = out.image.astype(float).mean(-1)
    sem = out.semantic
    h = gray.shape[0]
    b = world_bearings(T, h)
    X = T[:3, 3] + b * out.depth[..., None]
    wall = sem == 3
    low = wall & (X[..., 2] < 0.05)
    mid = wall & (np.abs(X[..., 2] - 1.3) < 0.1)
    assert low.sum() > 50 and mid.sum() > 50
    # far from vertical corners, so only the floor-wall edge differs
    d_corner = np.min([np.linalg.norm(X[..., :2] - c, axis=-1) for c in room.polygon], 0)
    away = d_corner > 0.8
    assert gray[low & away].mean() < 0.9 * gray[mid & away].mean()
    high = wall & (X[..., 2] > 2.55) & away
    assert gray[high].mean() < 0.93 * gray[mid & away].mean()
    # vertical corners: mid-height wall pixels within 3 cm of a corner are darker
    assert gray[mid & (d_corner < 0.03)].mean() < 0.9 * gray[mid & away].mean()
    # the floor along the walls vs the floor in the middle
    floor = sem == 2
    d_wall = np.array([Polygon(room.polygon).exterior.distance(Point(x[:2])) for x in X[floor]])
    g = gray[floor]
    assert g[d_wall < 0.03].mean() < 0.9 * g[d_wall > 1.0].mean()


def test_contact_shadow_under_furniture() -> None:
    box = Box(np.array([3.0, 1.5]), np.array([0.3, 0.4]), 0.0, 0.8)
    room, out, T = _controlled([box])
    gray = out.image.astype(float).mean(-1)
    X = T[:3, 3] + world_bearings(T, gray.shape[0]) * out.depth[..., None]
    floor = out.semantic == 2
    fp = box.footprint()
    d_box = np.array([fp.distance(Point(x[:2])) for x in X[floor]])
    d_wall = np.array([Polygon(room.polygon).exterior.distance(Point(x[:2])) for x in X[floor]])
    g = gray[floor]
    near = (d_box < 0.03) & (d_wall > 0.5)
    far = (d_box > 1.0) & (d_wall > 0.8)
    assert near.sum() > 10 and far.sum() > 10
    assert g[near].mean() < 0.85 * g[far].mean()


def test_camera_noise_and_jpeg_are_bounded() -> None:
    rng = np.random.default_rng(5)
    room, look, cams = random_real_scene(rng, "rectangle", 1)
    T = _yaw_pose(-0.4, cams[0])
    fx = random_camera_effects(rng, float(cams[0][2]))
    a, ia = render_real_view(room, look, T, 64, 1, fx)
    a2, _ = render_real_view(room, look, T, 64, 1, fx)
    quiet = dataclasses.replace(fx, shot_noise=0, read_noise=0, jpeg_quality=None)
    clean, ic = render_real_view(room, look, T, 64, 1, quiet)
    np.testing.assert_array_equal(a.image, a2.image)  # the noise is seeded
    assert ia == ic  # auto exposure is measured before the noise
    diff = np.abs(a.image.astype(int) - clean.image.astype(int))
    assert 0.3 < diff.mean() < 8 and diff.max() > 5  # measured: mean 2.1, max 23 (JPEG quality 94)
    np.testing.assert_array_equal(a.depth, clean.depth)
    # the tone curve maps mid-grey radiance near the middle of the 8-bit range
    assert 40 < float(np.median(clean.image)) < 200


def test_exposure_and_white_balance_vary_per_view(real_scenes) -> None:
    for scene in real_scenes:
        cams = scene.metadata["camera"]
        assert len({c["exposure"] for c in cams}) == len(cams)
        assert len({tuple(c["white_balance"]) for c in cams}) == len(cams)
        assert len({c["jpeg_quality"] for c in cams} | {c["noise_seed"] for c in cams}) > 1


def test_scene_light_is_view_independent() -> None:
    """With a neutral camera, co-visible pixels of two views agree (smooth textures, no tripod).

    Bound (0-255): median |diff| <= 1, 90th percentile <= 6 over co-visible pixels (measured on seeds
    8-10: median 0.40-0.59, 90th percentile 0.8-4.4); the residual is bilinear resampling of sharp
    trims, frames and casings, and 8-bit rounding. Pixels seen through open doors are included.
    """
    rng = np.random.default_rng(8)
    room, look, cams = random_real_scene(rng, "L", 3, smooth=True)
    h = 128
    views = []
    for c in cams:
        T = _yaw_pose(float(rng.uniform(-math.pi, math.pi)), c)
        views.append((T, render_real_view(room, look, T, h, 1, None)[0]))
    diffs = covisible_colour_diffs([(T, v.image, v.depth) for T, v in views])
    for diff in diffs:
        assert np.median(diff) <= 1.0 and np.percentile(diff, 90) <= 6.0, (
            np.median(diff),
            np.percentile(diff, 90),
        )
    assert len(diffs) >= 2


def test_real_generation_is_deterministic() -> None:
    cfg = dataclasses.replace(REAL, height=32, views_min=2, views_max=2)
    s1, s2, s3 = generate_scene(7, 2, cfg), generate_scene(7, 2, cfg), generate_scene(7, 3, cfg)
    for p, q in zip(s1.panoramas, s2.panoramas, strict=True):
        assert p.image.tobytes() == q.image.tobytes()
        np.testing.assert_array_equal(p.depth, q.depth)
        np.testing.assert_array_equal(p.semantic, q.semantic)
    assert s1.metadata == s2.metadata and s1.metadata["preset"] == "real"
    assert s1.panoramas[0].image.tobytes() != s3.panoramas[0].image.tobytes()


def test_mixed_draws_every_preset() -> None:
    cfg = GeneratorConfig(preset="mixed", height=16, supersample=1, views_min=1, views_max=1)
    seen = {generate_scene(0, i, cfg).metadata["preset"] for i in range(16)}
    assert seen == {"textured", "textureless", "furnished", "real"}


def test_cli_generate_real(tmp_path: Path) -> None:
    """``generate --preset real`` end to end (bytes against worker counts: tests/data/test_synthetic.py's
    ``test_cli_generate``, whose mixed scenes are both ``real``)."""
    from layoutmvs.formats.folder import read_scene

    args = ["generate", "--scenes", "1", "--seed", "4", "--height", "32", "--views-max", "2", "--no-progress"]
    assert main([*args, "--preset", "real", "--out", str(tmp_path / "a")]) == 0
    scene = read_scene(tmp_path / "a" / "scene_00000")
    assert scene.metadata["preset"] == "real" and len(scene.metadata["camera"]) == len(scene.panoramas)
    for p in scene.panoramas:
        assert p.image.shape == (32, 64, 3) and (p.semantic[-1] == 6).all()


def test_bench_render_reports_real() -> None:
    from layoutmvs.bench.render import bench_render

    out = bench_render(height=32, supersample=1, rooms=1, views=1, repeats=1, preset="real", threads=1)
    assert out["panos_per_s"] > 0 and out["config"]["preset"] == "real" and out["bake_s_per_room"] > 0


@pytest.mark.parametrize("wrap", [False, True])
def test_light_map_lookup_hits_texel_centres(wrap: bool) -> None:
    from layoutmvs.synthetic.lighting import LightMap

    g = torch.Generator().manual_seed(0)
    tex = torch.rand(1, 3, 5, 7, generator=g)
    lm = LightMap(tex, (0.3, -0.2), (0.05, 0.07), wrap_u=wrap)
    j, i = torch.meshgrid(torch.arange(7), torch.arange(5), indexing="xy")
    st = torch.stack([0.3 + (j.reshape(-1) + 0.5) * 0.05, -0.2 + (i.reshape(-1) + 0.5) * 0.07], 1)
    want = tex[0, :, i.reshape(-1), j.reshape(-1)].T
    torch.testing.assert_close(lm.lookup(st), want, atol=1e-5, rtol=0)
    if wrap:  # one period (7 texels) further along the perimeter, and half-way across the seam
        torch.testing.assert_close(lm.lookup(st + torch.tensor([0.35, 0.0])), want, atol=1e-5, rtol=0)
        seam = lm.lookup(torch.tensor([[0.3, -0.2 + 0.5 * 0.07]]))
        torch.testing.assert_close(seam[0], 0.5 * (tex[0, :, 0, 0] + tex[0, :, 0, -1]), atol=1e-5, rtol=0)
