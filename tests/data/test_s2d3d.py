"""Tests of the 2D-3D-S reader on hand-made fixtures written from the published format.

``fixtures/s2d3d/`` holds a label list and two pose JSONs; the small PNGs (8x16 maps, and 64x128
panoramas: an 8x16 design blown up 8 times, a panorama must be at least 64x32) are written by the tests
into a copy of that tree.
"""

from __future__ import annotations

import json
import math
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch
from skimage import io

from layoutmvs.geometry import check_se3, project_points
from layoutmvs.importers.s2d3d import (
    R_CV_CAM,
    read_s2d3d_area,
    read_s2d3d_depth,
    read_s2d3d_labels,
    read_s2d3d_pose,
    read_s2d3d_semantic,
)

FIX = Path(__file__).resolve().parent / "fixtures" / "s2d3d"
UUID_A = "0123456789abcdef0123456789abcdef"
UUID_B = "fedcba9876543210fedcba9876543210"
ID_A = f"camera_{UUID_A}_office_1"
ID_B = f"camera_{UUID_B}_office_1"
SUFFIX = "_frame_equirectangular_domain"


def _pose_path(root: Path, pano_id: str) -> Path:
    return root / "area_1" / "pano" / "pose" / f"{pano_id}{SUFFIX}_pose.json"


def _png(path: Path, arr: np.ndarray) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    io.imsave(str(path), arr, check_contrast=False)


def _x8(arr: np.ndarray) -> np.ndarray:
    """Each pixel an 8x8 block (an 8x16 design as a 64x128 panorama)."""
    return np.repeat(np.repeat(arr, 8, axis=0), 8, axis=1)


# index -> RGB of a semantic pixel (base 256)
def _color(index: int) -> tuple[int, int, int]:
    return (index >> 16) & 255, (index >> 8) & 255, index & 255


@pytest.fixture()
def area(tmp_path: Path) -> Path:
    """A copy of the fixture tree with RGB for both panoramas and semantic + depth for the first."""
    root = tmp_path / "s2d3d"
    shutil.copytree(FIX, root)
    pano = root / "area_1" / "pano"
    rgb = np.zeros((8, 16, 4), dtype=np.uint8)  # RGBA, as some 2D-3D-S PNGs are
    rgb[..., 0] = np.arange(16, dtype=np.uint8)[None, :] * 10
    rgb[..., 3] = 255
    _png(pano / "rgb" / f"{ID_A}{SUFFIX}_rgb.png", _x8(rgb))
    _png(pano / "rgb" / f"{ID_B}{SUFFIX}_rgb.png", _x8(rgb[..., :3]))
    sem = np.zeros((8, 16, 3), dtype=np.uint8)
    sem[:2] = _color(4)  # ceiling_1_office_1_1
    sem[2:6, :8] = _color(12)  # wall
    sem[2:6, 8:12] = _color(8)  # door
    sem[2:6, 12:] = _color(7)  # column -> wall
    sem[6:] = _color(9)  # floor
    sem[7, 0] = (13, 13, 13)  # missing
    sem[7, 1] = _color(5)  # chair -> object
    _png(pano / "semantic" / f"{ID_A}{SUFFIX}_semantic.png", _x8(sem))
    depth = np.full((8, 16), 1024, dtype=np.uint16)  # 2 m
    depth[0, 0] = 65535
    _png(pano / "depth" / f"{ID_A}{SUFFIX}_depth.png", _x8(depth))
    return root / "area_1"


# --------------------------------------------------------------------------------------------
# poses
# --------------------------------------------------------------------------------------------


def test_pose_hand_computed() -> None:
    # pano A: a level camera at (1, 2, 1.5) looking along world +y. OpenCV axes in the world:
    # right x_cv = (1, 0, 0), down y_cv = (0, 0, -1), forward z_cv = (0, 1, 0); camera_rt_matrix = world->cv.
    # DESIGN.md: +x = forward = (0, 1, 0), +y = left = -x_cv = (-1, 0, 0), +z = up = (0, 0, 1): yaw +90 deg.
    T_a = np.array([[0, -1, 0, 1], [1, 0, 0, 2], [0, 0, 1, 1.5], [0, 0, 0, 1]], dtype=float)
    np.testing.assert_allclose(read_s2d3d_pose(_pose_path(FIX, ID_A)), T_a, atol=1e-12)
    # pano B: at (3, -1, 1.2) looking along world +x: identity rotation.
    T_b = np.array([[1, 0, 0, 3], [0, 1, 0, -1], [0, 0, 1, 1.2], [0, 0, 0, 1]], dtype=float)
    np.testing.assert_allclose(read_s2d3d_pose(_pose_path(FIX, ID_B)), T_b, atol=1e-12)


@pytest.mark.parametrize("pano_id", [ID_A, ID_B])
def test_pose_world_to_camera_direction(pano_id: str) -> None:
    """camera_rt_matrix is world->camera: its camera centre -R^T t is camera_location; the pose is SE(3)."""
    data = json.loads(_pose_path(FIX, pano_id).read_text())
    rt = np.asarray(data["camera_rt_matrix"])
    np.testing.assert_allclose(-rt[:, :3].T @ rt[:, 3], data["camera_location"], atol=1e-12)
    T = read_s2d3d_pose(_pose_path(FIX, pano_id))
    check_se3(torch.from_numpy(T), "T", atol=1e-12)
    np.testing.assert_allclose(T[:3, 3], data["camera_location"], atol=1e-12)
    np.testing.assert_allclose(T[:3, 2], [0, 0, 1], atol=1e-12)  # level camera -> yaw pose
    # The same orientation from final_camera_rotation read as a Blender XYZ Euler of a Blender camera
    # (x right, y up, looking along -z): the OpenCV axes are its (x, -y, -z).
    rx, ry, rz = data["final_camera_rotation"]
    Rx = np.array([[1, 0, 0], [0, math.cos(rx), -math.sin(rx)], [0, math.sin(rx), math.cos(rx)]])
    Ry = np.array([[math.cos(ry), 0, math.sin(ry)], [0, 1, 0], [-math.sin(ry), 0, math.cos(ry)]])
    Rz = np.array([[math.cos(rz), -math.sin(rz), 0], [math.sin(rz), math.cos(rz), 0], [0, 0, 1]])
    R_world_cv = Rz @ Ry @ Rx @ np.diag([1.0, -1.0, -1.0])
    np.testing.assert_allclose(R_world_cv, rt[:, :3].T, atol=1e-12)
    np.testing.assert_allclose(T[:3, :3], R_world_cv @ R_CV_CAM, atol=1e-12)


@pytest.mark.parametrize("pano_id", [ID_A, ID_B])
def test_pose_projection_known_points(pano_id: str) -> None:
    """A point straight ahead of the OpenCV camera (+z_cv) is on the centre column; one to its right (+x_cv)
    is right of centre (u = 3W/4); one above (-y_cv) is at the top row."""
    data = json.loads(_pose_path(FIX, pano_id).read_text())
    rt = np.asarray(data["camera_rt_matrix"])
    R, c = rt[:, :3], np.asarray(data["camera_location"])
    T = read_s2d3d_pose(_pose_path(FIX, pano_id))
    H, W = 64, 128
    for d_cv, (u, v) in (
        ([0, 0, 2.0], (W / 2, H / 2)),
        ([2.0, 0, 0], (3 * W / 4, H / 2)),
        ([0, -2.0, 0], (None, 0)),
    ):
        world = c + R.T @ np.asarray(d_cv)
        cam = T[:3, :3].T @ (world - T[:3, 3])
        uv, rng = project_points(torch.from_numpy(cam)[None], H, W)
        if u is not None:
            assert float(uv[0, 0]) == pytest.approx(u, abs=1e-9)
        assert float(uv[0, 1]) == pytest.approx(v, abs=1e-9)
        assert float(rng[0]) == pytest.approx(2.0)
    # the OpenCV pinhole of the same [R | t] sees the straight-ahead point at its principal point
    K = np.asarray(data["camera_k_matrix"])
    p = K @ (R @ (c + R.T @ np.array([0, 0, 2.0])) + rt[:, 3])
    np.testing.assert_allclose(p[:2] / p[2], K[:2, 2], atol=1e-9)


def _bad_pose(tmp_path: Path, **changes: object) -> Path:
    data = json.loads(_pose_path(FIX, ID_A).read_text())
    for key, val in changes.items():
        if val is None:
            data.pop(key)
        else:
            data[key] = val
    path = tmp_path / "bad_pose.json"
    path.write_text(json.dumps(data))
    return path


@pytest.mark.parametrize(
    ("changes", "match"),
    [
        ({"camera_rt_matrix": None}, "missing field 'camera_rt_matrix'"),
        ({"camera_rt_matrix": [[1, 0, 0], [0, 1, 0]]}, "camera_rt_matrix: expected shape"),
        ({"camera_rt_matrix": "abc"}, "camera_rt_matrix"),
        ({"camera_rt_matrix": [[2, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0]]}, "not a rotation"),
        ({"camera_rt_matrix": [[-1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0]]}, "not a rotation"),
        ({"camera_location": [9.0, 9.0, 9.0]}, "not the world->camera transform"),
        ({"camera_location": [1.0, float("nan"), 1.0]}, "NaN is not a finite number"),  # the JSON reader
        ({"camera_rt_matrix": [[1, 0, 0, 1], [0, 0, -1, 2], [0, 1, 0, 1.5]]}, "looks camera-to-world"),
    ],
)
def test_pose_malformed(tmp_path: Path, changes: dict, match: str) -> None:
    path = _bad_pose(tmp_path, **changes)
    with pytest.raises(ValueError, match=match) as info:
        read_s2d3d_pose(path)
    assert str(path) in str(info.value)


def test_pose_missing_and_invalid_json(tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError, match="nope_pose.json"):
        read_s2d3d_pose(tmp_path / "nope_pose.json")
    bad = tmp_path / "x_pose.json"
    bad.write_text("[1, 2")
    with pytest.raises(ValueError, match="not valid JSON"):
        read_s2d3d_pose(bad)


def test_pose_without_location_is_accepted(tmp_path: Path) -> None:
    T = read_s2d3d_pose(_bad_pose(tmp_path, camera_location=None))
    np.testing.assert_allclose(T[:3, 3], [1, 2, 1.5], atol=1e-12)


# --------------------------------------------------------------------------------------------
# semantic and depth images
# --------------------------------------------------------------------------------------------


def test_semantic_mapping(tmp_path: Path) -> None:
    labels = read_s2d3d_labels(FIX / "assets" / "semantic_labels.json")
    expected = {
        "<UNK>": 0, "beam": 3, "board": 6, "bookcase": 6, "ceiling": 1, "chair": 6, "clutter": 6,
        "column": 3, "door": 4, "floor": 2, "sofa": 6, "table": 6, "wall": 3, "window": 5,
    }  # fmt: skip
    img = np.zeros((8, 16, 3), dtype=np.uint8)
    for i in range(len(labels)):
        img[0, i] = _color(i)
    img[1, :] = (13, 13, 13)  # 0x0D0D0D: missing
    img[2, 0] = _color(len(labels))  # past the list
    path = tmp_path / "sem.png"
    _png(path, img)
    sem = read_s2d3d_semantic(path, labels)
    assert sem.shape == (8, 16) and sem.dtype == np.uint8
    assert [int(s) for s in sem[0, : len(labels)]] == [expected[s.split("_")[0]] for s in labels]
    assert (sem[1] == 0).all() and sem[2, 0] == 0
    # also from the label file's path
    np.testing.assert_array_equal(read_s2d3d_semantic(path, FIX / "assets" / "semantic_labels.json"), sem)


def test_semantic_base256(tmp_path: Path) -> None:
    labels = [f"clutter_{i}_office_1_1" for i in range(70000)]
    labels[0] = "<UNK>_0_<UNK>_0_0"
    labels[257] = "door_1_office_1_1"  # RGB (0, 1, 1)
    labels[65536 + 2] = "window_1_office_1_1"  # RGB (1, 0, 2)
    img = np.zeros((8, 16, 3), dtype=np.uint8)
    img[0, 0] = (0, 1, 1)
    img[0, 1] = (1, 0, 2)
    img[0, 2] = (0, 0, 5)
    path = tmp_path / "sem.png"
    _png(path, img)
    sem = read_s2d3d_semantic(path, labels)
    assert sem[0, :3].tolist() == [4, 5, 6] and sem[1, 0] == 0


def test_depth(tmp_path: Path) -> None:
    raw = np.array([[512, 256, 65535, 0], [1, 65534, 1024, 2560]], dtype=np.uint16)
    raw = np.tile(raw, (4, 4))
    path = tmp_path / "depth.png"
    _png(path, raw)
    depth = read_s2d3d_depth(path)
    assert depth.dtype == np.float32 and depth.shape == (8, 16)
    np.testing.assert_allclose(depth[:2, :4], [[1.0, 0.5, 0.0, 0.0], [1 / 512, 65534 / 512, 2.0, 5.0]], rtol=1e-6)
    bad = tmp_path / "depth8.png"
    _png(bad, np.zeros((8, 16), dtype=np.uint8))
    with pytest.raises(ValueError, match="uint16"):
        read_s2d3d_depth(bad)
    with pytest.raises(FileNotFoundError, match="nothere.png"):
        read_s2d3d_depth(tmp_path / "nothere.png")


# --------------------------------------------------------------------------------------------
# an area
# --------------------------------------------------------------------------------------------


def test_area_with_images(area: Path) -> None:
    scene = read_s2d3d_area(area)
    assert scene.name == "area_1" and scene.rooms == [] and scene.metadata["source"] == "s2d3d"
    assert [p.id for p in scene.panoramas] == [ID_A, ID_B]
    a, b = scene.panoramas
    assert a.image.shape == (64, 128, 3) and a.image.dtype == np.uint8  # alpha dropped
    assert b.image.shape == (64, 128, 3)
    sem, depth = a.semantic[::8, ::8], a.depth[::8, ::8]  # the 8x16 design
    assert sem[0, 0] == 1 and sem[4, 0] == 3 and sem[4, 9] == 4 and sem[4, 13] == 3
    assert sem[7, 3] == 2 and sem[7, 0] == 0 and sem[7, 1] == 6
    assert depth[0, 0] == 0.0 and depth[3, 3] == pytest.approx(2.0)
    assert scene.metadata["image_sources"][ID_A] == {
        "path": str(area / "pano" / "rgb" / f"{ID_A}{SUFFIX}_rgb.png"),
        "width": 128,
        "height": 64,
        "resized_to": None,
    }
    assert b.semantic is None and b.depth is None
    assert a.extras["camera_uuid"] == UUID_A and a.extras["s2d3d_room"] == "office_1_1"
    np.testing.assert_allclose(b.T_world_cam[:3, 3], [3, -1, 1.2])


def test_area_filters_and_no_images(area: Path) -> None:
    scene = read_s2d3d_area(area, pano_ids=[UUID_B], load_images=False)
    assert [p.id for p in scene.panoramas] == [ID_B] and scene.panoramas[0].image is None
    assert scene.panoramas[0].image_path.name == f"{ID_B}{SUFFIX}_rgb.png"
    assert [p.id for p in read_s2d3d_area(area, pano_ids=[ID_A], load_images=False).panoramas] == [ID_A]
    with pytest.raises(ValueError, match="camera_nothere"):
        read_s2d3d_area(area, pano_ids=["camera_nothere"], load_images=False)


def test_area_errors(area: Path, tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError, match="pose folder"):
        read_s2d3d_area(tmp_path / "area_9")
    (area / "pano" / "rgb" / f"{ID_B}{SUFFIX}_rgb.png").unlink()
    with pytest.raises(FileNotFoundError, match=f"{ID_B}{SUFFIX}_rgb.png"):
        read_s2d3d_area(area)
    # a semantic image but no label file anywhere
    (area.parent / "assets" / "semantic_labels.json").unlink()
    with pytest.raises(FileNotFoundError, match="semantic_labels.json"):
        read_s2d3d_area(area, pano_ids=[ID_A])
    labels = read_s2d3d_labels(FIX / "assets" / "semantic_labels.json")
    assert read_s2d3d_area(area, pano_ids=[ID_A], labels=labels).panoramas[0].semantic is not None
    # a panorama that is not 2:1
    _png(area / "pano" / "rgb" / f"{ID_A}{SUFFIX}_rgb.png", np.zeros((40, 64, 3), dtype=np.uint8))
    with pytest.raises(ValueError, match="2:1"):
        read_s2d3d_area(area, pano_ids=[ID_A], labels=labels)
    # too small, and a map of another size than its panorama
    _png(area / "pano" / "rgb" / f"{ID_A}{SUFFIX}_rgb.png", np.zeros((16, 32, 3), dtype=np.uint8))
    with pytest.raises(ValueError, match="smaller than the 64x32"):
        read_s2d3d_area(area, pano_ids=[ID_A], labels=labels)
    _png(area / "pano" / "rgb" / f"{ID_A}{SUFFIX}_rgb.png", np.zeros((32, 64, 3), dtype=np.uint8))
    with pytest.raises(ValueError, match=r"semantic\.png: size \(64, 128\) differs"):
        read_s2d3d_area(area, pano_ids=[ID_A], labels=labels)


def test_area_downscaled_with_its_maps(area: Path) -> None:
    """max_width 64: the 128x64 panoramas become 64x32, their maps nearest-neighbour (ids never averaged)."""
    scene = read_s2d3d_area(area, max_width=64)
    a = scene.panoramas[0]
    assert a.image.shape == (32, 64, 3) and a.semantic.shape == (32, 64) and a.depth.shape == (32, 64)
    full = read_s2d3d_area(area)
    np.testing.assert_array_equal(a.semantic, full.panoramas[0].semantic[::2, ::2])
    np.testing.assert_array_equal(a.depth, full.panoramas[0].depth[::2, ::2])
    assert set(np.unique(a.semantic)) <= set(np.unique(full.panoramas[0].semantic))
    assert scene.metadata["image_sources"][ID_A]["resized_to"] == [64, 32]
    assert scene.metadata["image_sources"][ID_A]["width"] == 128


def test_area_files_must_stay_inside(area: Path, tmp_path: Path) -> None:
    """A panorama (or map, or pose file) that is a symbolic link out of the area folder is refused."""
    outside = tmp_path / "elsewhere.png"
    _png(outside, np.zeros((64, 128, 3), dtype=np.uint8))
    rgb = area / "pano" / "rgb" / f"{ID_B}{SUFFIX}_rgb.png"
    rgb.unlink()
    rgb.symlink_to(outside)
    with pytest.raises(ValueError, match=r"outside AREA_DIR .*symbolic link"):
        read_s2d3d_area(area)
    with pytest.raises(ValueError, match=r"outside AREA_DIR"):
        read_s2d3d_area(area, load_images=False)


def test_labels_malformed(tmp_path: Path) -> None:
    path = tmp_path / "semantic_labels.json"
    path.write_text(json.dumps({"a": 1}))
    with pytest.raises(ValueError, match="list of label strings"):
        read_s2d3d_labels(path)
    with pytest.raises(FileNotFoundError, match="missing.json"):
        read_s2d3d_labels(tmp_path / "missing.json")


def test_import_s2d3d_cli(area: Path, tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    from layoutmvs.cli.main import main
    from layoutmvs.formats.folder import read_scene
    from layoutmvs.importers.s2d3d import read_s2d3d_area

    out = tmp_path / "scene"
    assert main(["import", "s2d3d", str(area), "--out", str(out)]) == 0
    scene, want = read_scene(out), read_s2d3d_area(area)
    assert [p.id for p in scene.panoramas] == [p.id for p in want.panoramas]
    for p, q in zip(scene.panoramas, want.panoramas, strict=True):
        np.testing.assert_allclose(p.T_world_cam, q.T_world_cam, atol=1e-12)
    assert main(["import", "s2d3d", str(area), "--out", str(area / "inside")]) == 2
    assert "inside the input" in capsys.readouterr().err
