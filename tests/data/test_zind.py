"""Tests of the ZInD reader: a hand-made tiny tour and (when present) ZInD's real sample tour.

The sample tour's annotation file is read from ``../shared/fixtures/zind/`` (or
``$LAYOUTMVS_ZIND_FIXTURE``); it is never copied into the project.
"""

from __future__ import annotations

import copy
import json
import math
import os
from pathlib import Path

import numpy as np
import pytest
import shapely
import torch

from layoutmvs.geometry import check_se3, project_points
from layoutmvs.importers.zind import read_zind

HERE = Path(__file__).resolve().parent
TINY = HERE / "fixtures" / "zind_tiny.json"
SKIP_TINY = "skipped 1 panorama"


def _real_fixture() -> Path:
    env = os.environ.get("LAYOUTMVS_ZIND_FIXTURE")
    if env:
        return Path(env)
    return HERE.parents[1] / ".." / "shared" / "fixtures" / "zind" / "zind_data.json"


REAL = _real_fixture()
needs_real = pytest.mark.skipif(not REAL.is_file(), reason=f"ZInD sample tour not found at {REAL}")


def _read(path: Path, **kw: object):
    with pytest.warns(UserWarning, match="is_inside false"):
        return read_zind(path, **kw)


def _same_polygon(a: np.ndarray, b: np.ndarray, atol: float) -> bool:
    """Same vertex set (any start, any orientation) within ``atol``."""
    if a.shape != b.shape:
        return False
    d = np.linalg.norm(a[:, None, :] - b[None, :, :], axis=-1)
    return bool(d.min(axis=1).max() < atol and d.min(axis=0).max() < atol)


def _zind_u(local_xy: np.ndarray, width: int) -> np.ndarray:
    """ZInD's own pixel column of local points (code/transformations.py), rescaled from W - 1 to W."""
    theta = np.arctan2(-local_xy[:, 0], local_xy[:, 1])
    return (theta + math.pi) / (2 * math.pi) * width


def _circ_diff(a: np.ndarray, b: np.ndarray, period: float) -> np.ndarray:
    return np.abs((a - b + period / 2) % period - period / 2)


# --------------------------------------------------------------------------------------------
# the hand-made tour: 1 floor, 1 complete room, 2 partial rooms, 3 panoramas (one outside)
# --------------------------------------------------------------------------------------------


def test_tiny_structure_and_warning() -> None:
    with pytest.warns(UserWarning, match="pano_03") as rec:
        scenes = read_zind(TINY)
    assert any(SKIP_TINY in str(w.message) for w in rec)
    assert len(scenes) == 1
    scene = scenes[0]
    assert [p.id for p in scene.panoramas] == ["pano_01", "pano_02"]
    assert [r.id for r in scene.rooms] == ["complete_room_01"]
    assert all(p.room == "complete_room_01" for p in scene.panoramas)
    assert scene.metadata["source"] == "zind"
    assert scene.panorama("pano_02").extras["zind"]["partial_room"] == "partial_room_02"


def test_tiny_hand_computed_poses() -> None:
    scene = _read(TINY)[0]
    # pano_01: rotation 0 -> yaw -90 deg; translation (1, 0.5) floor units * 2 m -> (2, -1) after the mirror;
    # camera height 1 local unit * scale 0.5 * 2 m = 1 m.
    T1 = np.array([[0, 1, 0, 2], [-1, 0, 0, -1], [0, 0, 1, 1], [0, 0, 0, 1]], dtype=float)
    # pano_02: rotation 90 -> yaw -180 deg; translation (1, 1.5) -> (2, -3).
    T2 = np.array([[-1, 0, 0, 2], [0, -1, 0, -3], [0, 0, 1, 1], [0, 0, 0, 1]], dtype=float)
    np.testing.assert_allclose(scene.panorama("pano_01").T_world_cam, T1, atol=1e-12)
    np.testing.assert_allclose(scene.panorama("pano_02").T_world_cam, T2, atol=1e-12)
    for p in scene.panoramas:
        assert p.extras["camera_height"] == pytest.approx(1.0)
        check_se3(torch.from_numpy(p.T_world_cam), p.id)
    assert scene.panorama("pano_01").extras["ceiling_height"] == pytest.approx(2.0)
    assert scene.panorama("pano_02").extras["ceiling_height"] == pytest.approx(2.2)


def test_tiny_hand_computed_polygons() -> None:
    scene = _read(TINY)[0]
    room = scene.rooms[0]
    # complete room = floor-frame square [0, 2]^2 -> world x in [0, 4], y in [-4, 0], counter-clockwise
    expected = np.array([[0, -4], [4, -4], [4, 0], [0, 0]], dtype=float)
    np.testing.assert_allclose(room.floor_polygon, expected, atol=1e-12)
    assert room.floor_z == 0.0 and room.ceiling_z == pytest.approx(2.1)  # mean of 2.0 and 2.2
    # visible layouts: pano_01 sees the whole room, pano_02 only its partial room (hand-written)
    np.testing.assert_allclose(scene.panorama("pano_01").extras["layout_polygon_world"], expected, atol=1e-12)
    np.testing.assert_allclose(
        scene.panorama("pano_02").extras["layout_polygon_world"],
        np.array([[0, -4], [4, -4], [4, -2], [0, -2]], dtype=float),
        atol=1e-12,
    )
    raw = _read(TINY, layout="raw")[0]
    assert [r.id for r in raw.rooms] == ["partial_room_01", "partial_room_02"]
    np.testing.assert_allclose(raw.room("partial_room_01").floor_polygon, [[0, -2], [4, -2], [4, 0], [0, 0]])
    assert raw.panorama("pano_02").room == "partial_room_02"


def test_tiny_hand_computed_layout2d() -> None:
    scene = _read(TINY, image_height=8)[0]
    lay = scene.panorama("pano_01").layout
    assert (lay.height, lay.width) == (8, 16) and lay.num_corners == 4 and not lay.occluded.any()
    # corner at world (0, 0): seen from (2, -1) it lies at (-2, +1) = camera (-1, -2):
    # theta = -(pi - atan 2) -> u = 8 (2 - atan(2) / pi); distance sqrt(5) m, 1 m below and above the camera.
    u = 8 * (2 - math.atan(2) / math.pi)
    dv = 8 * math.atan(1 / math.sqrt(5)) / math.pi
    row = np.argmin(np.abs(lay.corners[:, 0] - u))
    np.testing.assert_allclose(lay.corners[row], [u, 4 - dv, 4 + dv], atol=1e-9)
    # wall order: u increases (clockwise seen from above), starting at the smallest u
    assert np.all(np.diff(lay.corners[:, 0]) > 0)
    # the straight-ahead direction of pano_01 is world -y (its centre column): the wall at y = -4
    # is 3 m away, so the corners (0, -4) and (4, -4) are symmetric about the centre column u = 8
    c = np.sort(lay.corners[:, 0])
    assert c[1] + c[2] == pytest.approx(16.0)


def test_tiny_matches_zind_pixel_formula() -> None:
    """DESIGN.md projection of the world polygon == ZInD's own azimuth formula on the local polygon."""
    data = json.loads(TINY.read_text())
    scene = _read(TINY, image_height=256)[0]
    for pano_id, partial in (("pano_01", "partial_room_01"), ("pano_02", "partial_room_02")):
        ann = data["merger"]["floor_01"]["complete_room_01"][partial][pano_id]
        local = np.asarray(ann["layout_visible"]["vertices"], dtype=float)
        u_zind = _zind_u(local, 512)
        lay = scene.panorama(pano_id).layout
        d = _circ_diff(np.sort(u_zind)[:, None], lay.corners[None, :, 0], 512).min(axis=1)
        assert d.max() < 1e-9, pano_id


def test_load_images_and_missing_image(tmp_path: Path) -> None:
    from skimage import io

    (tmp_path / "panos").mkdir()
    img = np.zeros((32, 64, 3), dtype=np.uint8)
    img[:, 32:] = 200
    for name in ("floor_01_partial_room_01_pano_01.png", "floor_01_partial_room_02_pano_02.png"):
        io.imsave(str(tmp_path / "panos" / name), img, check_contrast=False)
    scene = _read(TINY, images_root=tmp_path, load_images=True)[0]
    p = scene.panorama("pano_01")
    assert p.image is not None and p.image.shape == (32, 64, 3) and p.image.dtype == np.uint8
    assert p.image_path == tmp_path / "panos" / "floor_01_partial_room_01_pano_01.png"
    assert p.layout.height == 32  # the layout follows the loaded image size
    (tmp_path / "panos" / "floor_01_partial_room_02_pano_02.png").unlink()
    with pytest.raises(FileNotFoundError, match="floor_01_partial_room_02_pano_02.png"):
        read_zind(TINY, images_root=tmp_path, load_images=True)


def test_group_floor() -> None:
    scenes = _read(TINY, group="floor")
    assert len(scenes) == 1 and len(scenes[0].panoramas) == 2 and scenes[0].metadata["floor"] == "floor_01"


# --------------------------------------------------------------------------------------------
# malformed input
# --------------------------------------------------------------------------------------------


def _write(tmp_path: Path, data: dict) -> Path:
    path = tmp_path / "zind_data.json"
    path.write_text(json.dumps(data))
    return path


def _pano(data: dict) -> dict:
    return data["merger"]["floor_01"]["complete_room_01"]["partial_room_01"]["pano_01"]


@pytest.mark.parametrize(
    ("mutate", "match"),
    [
        (lambda d: _pano(d).pop("floor_plan_transformation"), "pano_01/floor_plan_transformation"),
        (
            lambda d: _pano(d)["floor_plan_transformation"].pop("rotation"),
            "floor_plan_transformation/rotation",
        ),
        (lambda d: _pano(d)["floor_plan_transformation"].update(scale="big"), "scale: expected a number"),
        (lambda d: _pano(d).update(camera_height=float("nan")), "NaN is not a finite number"),  # the JSON reader
        (lambda d: _pano(d)["layout_visible"].pop("vertices"), "layout_visible/vertices"),
        (lambda d: _pano(d)["layout_visible"].update(vertices=[[0, 0], [1, 0]]), "at least 3"),
        (lambda d: _pano(d)["layout_visible"].update(vertices=[[0, 0, 1]]), "layout_visible/vertices"),
        (lambda d: _pano(d).pop("is_inside"), "is_inside"),
        (lambda d: d.pop("merger"), "merger"),
        (lambda d: d["scale_meters_per_coordinate"].update(floor_01=None), "uncalibrated"),
        (lambda d: d["scale_meters_per_coordinate"].pop("floor_01"), "scale_meters_per_coordinate/floor_01"),
        (lambda d: _pano(d).update(image_path="../secret.png"), "pano_01/image_path: '../secret.png' holds '..'"),
        (lambda d: _pano(d).update(image_path="/etc/x.png"), "pano_01/image_path: '/etc/x.png' is an absolute path"),
    ],
)
def test_malformed_input(tmp_path: Path, mutate, match: str) -> None:
    data = copy.deepcopy(json.loads(TINY.read_text()))
    mutate(data)
    path = _write(tmp_path, data)
    with pytest.raises(ValueError, match=match) as info:
        read_zind(path)
    assert str(path) in str(info.value)


def test_bad_arguments(tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError, match="nope.json"):
        read_zind(tmp_path / "nope.json")
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    with pytest.raises(ValueError, match="not valid JSON"):
        read_zind(bad)
    with pytest.raises(ValueError, match="layout"):
        read_zind(TINY, layout="partial")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="group"):
        read_zind(TINY, group="tour")  # type: ignore[arg-type]


# --------------------------------------------------------------------------------------------
# ZInD's real sample tour (read from ../shared, never copied)
# --------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def real_scenes():
    if not REAL.is_file():
        pytest.skip(f"ZInD sample tour not found at {REAL}")
    with pytest.warns(UserWarning, match="is_inside false"):
        by_room = {
            kind: read_zind(REAL, layout=kind, group="floor", image_height=512)[0]
            for kind in ("visible", "complete", "raw")
        }
    return by_room


@needs_real
def test_real_counts_and_camera_height(real_scenes) -> None:
    data = json.loads(REAL.read_text())
    floor = data["merger"]["floor_01"]
    n_inside = sum(p["is_inside"] for c in floor.values() for pr in c.values() for p in pr.values())
    scene = real_scenes["visible"]
    assert len(scene.panoramas) == n_inside == 26
    for p in scene.panoramas:
        assert p.extras["camera_height"] == pytest.approx(1.435, abs=5e-4)
        assert p.T_world_cam[2, 3] == pytest.approx(1.435, abs=5e-4)
        check_se3(torch.from_numpy(p.T_world_cam), p.id, atol=1e-9)
        np.testing.assert_allclose(p.T_world_cam[:3, 2], [0, 0, 1], atol=1e-12)  # gravity-aligned yaw
    assert scene.metadata["scale_meters_per_coordinate"] == pytest.approx(3.550087732889448)


@needs_real
def test_real_group_room() -> None:
    with pytest.warns(UserWarning, match="pano_13"):
        scenes = read_zind(REAL)
    names = [s.name.rsplit("/", 1)[-1] for s in scenes]
    assert "complete_room_06" in names and "complete_room_03" not in names  # room 03 has no inside pano
    big = scenes[names.index("complete_room_06")]
    assert len(big.panoramas) == 12 and [r.id for r in big.rooms] == ["complete_room_06"]


@needs_real
def test_real_layouts_coincide_per_partial_room(real_scenes) -> None:
    groups: dict[str, list] = {}
    for p in real_scenes["visible"].panoramas:
        groups.setdefault(p.extras["zind"]["partial_room"], []).append(p.id)
    multi = {k: v for k, v in groups.items() if len(v) > 1}
    assert len(multi) >= 5
    n_diff = 0
    for ids in multi.values():
        for kind in ("complete", "raw"):
            polys = [real_scenes[kind].panorama(i).extras["layout_polygon_world"] for i in ids]
            for poly in polys[1:]:
                assert _same_polygon(polys[0], poly, 1e-6), (kind, ids)
        vis = [real_scenes["visible"].panorama(i).extras["layout_polygon_world"] for i in ids]
        n_diff += sum(not _same_polygon(vis[0], v, 1e-6) for v in vis[1:])
        # every visible layout lies inside the complete room (up to annotation noise, < 1e-3 m^2)
        complete = shapely.Polygon(real_scenes["complete"].panorama(ids[0]).extras["layout_polygon_world"])
        for v in vis:
            assert shapely.Polygon(v).buffer(0).difference(complete.buffer(1e-6)).area < 1e-3
    assert n_diff > 0  # layout_visible differs per panorama


@needs_real
def test_real_cameras_inside_their_rooms(real_scenes) -> None:
    scene = real_scenes["complete"]
    for p in scene.panoramas:
        room = shapely.Polygon(scene.room(p.room).floor_polygon)
        assert room.is_valid and room.area > 0
        assert room.buffer(0.05).contains(shapely.Point(p.position[:2])), p.id
        assert scene.room(p.room).ceiling_z > p.position[2]


@needs_real
def test_real_projection_matches_zind_formula(real_scenes) -> None:
    """Independent check: ZInD's pixel azimuth of the local vertices == DESIGN.md's world projection."""
    data = json.loads(REAL.read_text())
    scene = real_scenes["visible"]
    width, height = 1024, 512
    checked = 0
    for p in scene.panoramas:
        z = p.extras["zind"]
        ann = data["merger"][z["floor"]][z["complete_room"]][z["partial_room"]][z["pano"]]
        local = np.asarray(ann["layout_visible"]["vertices"], dtype=float)
        u_zind = _zind_u(local, width)
        # ZInD's elevation of the floor corners (local z = -camera_height) -> rows
        rho = np.sqrt((local**2).sum(-1) + ann["camera_height"] ** 2)
        v_zind = (0.5 + np.arcsin(ann["camera_height"] / rho) / math.pi) * height
        # DESIGN.md: world polygon -> camera frame -> project_points
        T = p.T_world_cam
        world = np.column_stack([p.extras["layout_polygon_world"], np.zeros(len(local))])
        cam = (world - T[:3, 3]) @ T[:3, :3]
        uv, _ = project_points(torch.from_numpy(cam), height, width)
        uv = uv.numpy()
        d = np.linalg.norm(
            np.stack(
                [_circ_diff(u_zind[:, None], uv[None, :, 0], width), v_zind[:, None] - uv[None, :, 1]],
                axis=-1,
            ),
            axis=-1,
        )
        assert d.min(axis=1).max() < 1e-6, p.id
        # the Layout2D corners are the same columns
        lay = p.layout
        assert _circ_diff(np.sort(u_zind)[:, None], lay.corners[None, :, 0], width).min(axis=1).max() < 1e-6
        assert np.all(lay.corners[:, 1] < height / 2) and np.all(lay.corners[:, 2] > height / 2)
        checked += 1
    assert checked == 26


@needs_real
def test_real_not_mirrored(real_scenes) -> None:
    """A point right of the image centre (ZInD local -x) is at camera -y in DESIGN.md's frame."""
    scene = real_scenes["visible"]
    data = json.loads(REAL.read_text())
    for p in scene.panoramas[:5]:
        z = p.extras["zind"]
        t = data["merger"][z["floor"]][z["complete_room"]][z["partial_room"]][z["pano"]]["floor_plan_transformation"]
        a = math.radians(t["rotation"])
        R = np.array([[math.cos(a), math.sin(a)], [-math.sin(a), math.cos(a)]])
        m = scene.metadata["scale_meters_per_coordinate"]
        for local, cam_dir in (([0.0, 1.0], [1, 0]), ([-1.0, 0.0], [0, -1])):  # centre, right of centre
            floor = np.asarray(local) @ R * t["scale"] + np.asarray(t["translation"])
            world = np.array([floor[0] * m, -floor[1] * m, p.T_world_cam[2, 3]])
            cam = p.T_world_cam[:3, :3].T @ (world - p.T_world_cam[:3, 3])
            np.testing.assert_allclose(cam[:2] / np.linalg.norm(cam[:2]), cam_dir, atol=1e-9)
