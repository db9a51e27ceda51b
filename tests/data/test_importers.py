"""Tests of :mod:`layoutmvs.importers.write`: ZInD tours, pose files and other tools' 2D layouts.

Real fixtures are read from the repository's sibling ``../shared/fixtures`` (never copied into the
repository); tests that need them skip when it is absent.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from PIL import Image
from support import PAIR_POSES, write_pair_poses

from layoutmvs.formats.folder import read_scene
from layoutmvs.formats.layout_io import read_horizonnet_json, write_horizonnet_json, write_label_cor
from layoutmvs.importers.write import (
    import_layouts,
    import_poses,
    import_zind,
    panoannotator_layout,
    read_pose_file,
    sanitise_id,
)
from layoutmvs.layout.layout2d import Layout2D

SHARED = Path(__file__).resolve().parents[2] / ".." / "shared" / "fixtures"
ZIND_JSON = SHARED / "zind" / "zind_data.json"
DEMO = SHARED / "real" / "lgtnet_demo" / "demo.json"
PAIR = SHARED / "real" / "zind_pair_1050"
ZIND_CAMERA_HEIGHT = 1.435  # the ZInD sample tour's README: every panorama's camera height in metres


def fake_tour(tmp_path: Path, drop: int = 0) -> Path:
    """A ZInD tour folder: the sample tour's annotations and small synthetic 64x32 JPEGs."""
    if not ZIND_JSON.is_file():
        pytest.skip(f"ZInD sample tour not found at {ZIND_JSON}")
    tour = tmp_path / "tour"
    (tour / "panos").mkdir(parents=True)
    data = json.loads(ZIND_JSON.read_text())
    (tour / "zind_data.json").write_text(json.dumps(data))
    rng = np.random.default_rng(0)
    paths = sorted(
        {
            pano["image_path"]
            for floor in data["merger"].values()
            for complete in floor.values()
            for partial in complete.values()
            for pano in partial.values()
        }
    )
    for rel in paths[drop:]:
        Image.fromarray(rng.integers(0, 255, (32, 64, 3), dtype=np.uint8)).save(tour / rel, quality=90)
    return tour


def pano(path: Path, h: int = 32, w: int | None = None) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(np.full((h, w or 2 * h, 3), 128, np.uint8)).save(path)
    return path


@pytest.mark.parametrize("group", ["room", "floor"])
def test_zind_import(tmp_path: Path, group: str) -> None:
    tour = fake_tour(tmp_path)
    with pytest.warns(UserWarning, match="is_inside"):
        from layoutmvs.importers.zind import read_zind

        expected = read_zind(tour / "zind_data.json", group=group)
    paths, notes = import_zind(tour, tmp_path / "out", group=group)
    assert any("is_inside" in n for n in notes)
    assert len(paths) == len(expected)
    if group == "floor":
        assert [p.name for p in paths] == ["floor_01"]
    for path in paths:
        scene = read_scene(path)
        assert scene.rooms
        for p in scene.panoramas:
            assert p.image is not None and p.image.shape == (32, 64, 3)
            assert isinstance(p.layout, Layout2D)
            assert p.layout.height == 32
            room = scene.room(p.room)
            assert p.T_world_cam[2, 3] - room.floor_z == pytest.approx(ZIND_CAMERA_HEIGHT, abs=1e-3)


def test_zind_missing_images(tmp_path: Path) -> None:
    tour = fake_tour(tmp_path, drop=1)
    with pytest.raises(FileNotFoundError, match=r"panos/floor_01_partial_room_01_pano_14\.jpg"):
        import_zind(tour, tmp_path / "out")
    assert not (tmp_path / "out").exists() or not any((tmp_path / "out").iterdir())
    paths, notes = import_zind(tour, tmp_path / "out", skip_missing=True)
    assert any("pano_14" in n and "not found" in n for n in notes)
    assert paths


def test_zind_checks_every_target_first(tmp_path: Path) -> None:
    tour = fake_tour(tmp_path)
    out = tmp_path / "out"
    (out / "floor_01_complete_room_15").mkdir(parents=True)
    (out / "floor_01_complete_room_15" / "mine.txt").write_text("x")
    with pytest.raises(FileExistsError, match="complete_room_15"):
        import_zind(tour, out)
    assert sorted(p.name for p in out.iterdir()) == ["floor_01_complete_room_15"]
    with pytest.raises(FileExistsError, match="input"):
        import_zind(tour, tour / "scenes")


def test_pose_file_json_and_csv(tmp_path: Path) -> None:
    for name in ("a b.png", "c.png"):
        pano(tmp_path / "panos" / name)
    js = tmp_path / "poses.json"
    T = [[0, -1, 0, 100], [1, 0, 0, 0], [0, 0, 1, 150], [0, 0, 0, 1]]
    js.write_text(
        json.dumps(
            {
                "units": "cm",
                "panoramas": [
                    {"image": "a b.png", "x": 0, "y": 0, "z": 150, "yaw_deg": 90, "room": "r0"},
                    {"image": "c.png", "id": "cam-2", "T_world_cam": T},
                ],
            }
        )
    )
    scene = read_scene(import_poses(tmp_path / "panos", js, tmp_path / "s1"))
    assert [p.id for p in scene.panoramas] == ["a_b", "cam-2"]
    np.testing.assert_allclose(scene.panoramas[0].T_world_cam[:3, 3], [0, 0, 1.5])
    np.testing.assert_allclose(scene.panoramas[0].T_world_cam[:2, 0], [0, 1], atol=1e-12)
    np.testing.assert_allclose(scene.panoramas[1].T_world_cam[:3, 3], [1.0, 0, 1.5])
    assert (
        scene.units == "m" and scene.metadata["source_units"] == "cm" and scene.metadata["pano_rooms"] == {"a_b": "r0"}
    )
    assert scene.rooms == []

    cs = tmp_path / "poses.csv"
    cs.write_text("image,x,y,z,yaw_deg,id\na b.png,0,0,5,0,\nc.png,10,0,5,-30,c\n")
    scene = read_scene(import_poses(tmp_path / "panos", cs, tmp_path / "s2", units="ft"))
    np.testing.assert_allclose(scene.panoramas[1].T_world_cam[:3, 3], [3.048, 0, 1.524])
    assert scene.panoramas[1].T_world_cam[1, 0] == pytest.approx(math.sin(math.radians(-30)))
    scene = read_scene(import_poses(tmp_path / "panos", cs, tmp_path / "s3", units="camera-heights"))
    np.testing.assert_allclose(scene.panoramas[1].T_world_cam[:3, 3], [10, 0, 5])
    assert "camera heights" in scene.metadata["units_note"]


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("image,x,y,z,yaw_deg\na.png,0,0,1,0\nb.png,1,zero,1,0\n", r"poses\.csv: row 3: y: expected a number"),
        ("image,x,y,z\na.png,0,0,1\n", r"row 1 \(header\): missing column\(s\) yaw_deg"),
        ("image,x,y,z,yaw_deg\na.png,0,0,1,0\na.png,1,0,1,0\n", r"row 3: id 'a' is already used by row 2"),
    ],
)
def test_pose_file_errors_csv(tmp_path: Path, text: str, match: str) -> None:
    (tmp_path / "poses.csv").write_text(text)
    with pytest.raises(ValueError, match=match):
        read_pose_file(tmp_path / "poses.csv")


def test_pose_file_errors_json(tmp_path: Path) -> None:
    path = tmp_path / "p.json"
    path.write_text(json.dumps({"panoramas": [{"image": "a.png", "x": 0, "y": 0, "z": 1}]}))
    with pytest.raises(ValueError, match=r"p\.json: panoramas\[0\]\.yaw_deg: missing"):
        read_pose_file(path)
    path.write_text(json.dumps({"panoramas": [{"image": "a.png", "T_world_cam": np.ones((4, 4)).tolist()}]}))
    with pytest.raises(ValueError, match=r"panoramas\[0\]\.T_world_cam: not an SE\(3\) pose"):
        read_pose_file(path)
    path.write_text(json.dumps({"units": "yards", "panoramas": []}))
    with pytest.raises(ValueError, match="units: expected one of"):
        read_pose_file(path)


def test_pose_file_json_or_csv(tmp_path: Path) -> None:
    """The suffix decides (.json / .csv); otherwise the first non-space character ({ or [: JSON)."""
    entry = {"image": "a.png", "x": 0, "y": 0, "z": 1, "yaw_deg": 0}
    for name, text in [
        ("p.txt", "  \n" + json.dumps({"panoramas": [entry]})),
        ("p", json.dumps({"panoramas": [entry]})),
        ("p.dat", "image,x,y,z,yaw_deg\na.png,0,0,1,0\n"),
        ("p.CSV", "image,x,y,z,yaw_deg\na.png,0,0,1,0\n"),
    ]:
        (tmp_path / name).write_text(text)
        entries, _ = read_pose_file(tmp_path / name)
        assert [e.image for e in entries] == ["a.png"], name
    for name in ("p.json", "p.txt"):  # a top-level list is JSON, refused as such (never read as CSV)
        (tmp_path / name).write_text(json.dumps([entry]))
        with pytest.raises(ValueError, match=rf"{name}: expected an object with 'panoramas'.*got a list"):
            read_pose_file(tmp_path / name)
    (tmp_path / "deep.json").write_text("[" * 100000 + "]" * 100000)
    with pytest.raises(ValueError, match="deep.json: JSON nested deeper than 64"):
        read_pose_file(tmp_path / "deep.json")
    (tmp_path / "nan.json").write_text('{"panoramas": [{"image": "a.png", "x": NaN, "y": 0, "z": 1, "yaw_deg": 0}]}')
    with pytest.raises(ValueError, match="nan.json: not valid JSON .*NaN"):
        read_pose_file(tmp_path / "nan.json")


@pytest.mark.parametrize(
    ("image", "match"),
    [
        ("../secret/x.png", r"panoramas\[0\]\.image: '\.\./secret/x\.png' holds '\.\.'"),
        ("/etc/x.png", r"panoramas\[0\]\.image: '/etc/x\.png' is an absolute path"),
        ("C:\\x.png", r"panoramas\[0\]\.image: .* is an absolute path"),
        ("sub\\x.png", r"panoramas\[0\]\.image: .* holds a backslash"),
    ],
)
def test_pose_file_refuses_paths_out_of_panos_dir(tmp_path: Path, image: str, match: str) -> None:
    path = tmp_path / "p.json"
    path.write_text(json.dumps({"panoramas": [{"image": image, "x": 0, "y": 0, "z": 1, "yaw_deg": 0}]}))
    with pytest.raises(ValueError, match=match):
        read_pose_file(path)
    (tmp_path / "p.csv").write_text(f"image,x,y,z,yaw_deg\n{image},0,0,1,0\n")
    with pytest.raises(ValueError, match=r"p\.csv: row 2: image: "):
        read_pose_file(tmp_path / "p.csv")


def test_poses_refuse_a_link_out_of_panos_dir(tmp_path: Path) -> None:
    pano(tmp_path / "secret" / "x.png")
    (tmp_path / "panos").mkdir()
    (tmp_path / "panos" / "x.png").symlink_to(tmp_path / "secret" / "x.png")
    (tmp_path / "poses.csv").write_text("image,x,y,z,yaw_deg\nx.png,0,0,1,0\n")
    with pytest.raises(ValueError, match=r"row 2: image: 'x\.png' resolves to .*outside PANOS_DIR"):
        import_poses(tmp_path / "panos", tmp_path / "poses.csv", tmp_path / "out")
    assert not (tmp_path / "out").exists()


def test_poses_record_image_sources(tmp_path: Path) -> None:
    pano(tmp_path / "panos" / "a.png", 64)
    (tmp_path / "poses.csv").write_text("image,x,y,z,yaw_deg\na.png,0,0,1,0\n")
    scene = read_scene(import_poses(tmp_path / "panos", tmp_path / "poses.csv", tmp_path / "s", max_width=64))
    assert scene.panoramas[0].image.shape == (32, 64, 3)
    assert scene.metadata["image_sources"] == {
        "a": {"path": str(tmp_path / "panos" / "a.png"), "width": 128, "height": 64, "resized_to": [64, 32]}
    }
    with pytest.raises(ValueError, match="--max-width: expected an even width"):
        import_poses(tmp_path / "panos", tmp_path / "poses.csv", tmp_path / "t", max_width=100000)


def test_poses_refuse_non_equirect_image(tmp_path: Path) -> None:
    pano(tmp_path / "p" / "a.png", 32, 80)
    (tmp_path / "poses.csv").write_text("image,x,y,z,yaw_deg\na.png,0,0,1,0\n")
    with pytest.raises(ValueError, match=r"row 2: image: .*a\.png: an equirectangular panorama must be 2:1, got 80x32"):
        import_poses(tmp_path / "p", tmp_path / "poses.csv", tmp_path / "out")
    assert not (tmp_path / "out").exists()


def test_sanitise_id() -> None:
    assert sanitise_id("my pano (1)") == "my_pano_1_"
    assert sanitise_id("..") == "pano"


def _box_layout(h: int = 64) -> Layout2D:
    u = np.array([0.1, 0.35, 0.6, 0.85]) * 2 * h
    return Layout2D(np.column_stack([u, np.full(4, 0.3 * h), np.full(4, 0.75 * h)]), h, 2 * h, np.zeros(4, bool))


def test_layouts_horizonnet_round_trip(tmp_path: Path) -> None:
    src = tmp_path / "src"
    src.mkdir()
    lay = _box_layout()
    write_horizonnet_json(lay, src / "a.json", z0=50.0, z1=-40.0)
    write_label_cor(_box_layout(512), src / "b.txt")
    paths = import_layouts("horizonnet", src, tmp_path / "out")
    assert sorted(p.name for p in paths) == ["a.json", "b.json"]
    for name in ("a", "b"):
        back, info = read_horizonnet_json(tmp_path / "out" / f"{name}.json", 64, 128)
        np.testing.assert_allclose(back.corners, lay.corners, atol=1e-9)
    assert info.get("z0") is None and read_horizonnet_json(tmp_path / "out" / "a.json", 64, 128)[1]["z0"] == 50
    with pytest.raises(FileExistsError, match="not empty"):
        import_layouts("horizonnet", src, tmp_path / "out")
    import_layouts("horizonnet", src / "a.json", tmp_path / "out", overwrite=True, pano_id="p0")
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == [".layoutmvs-output.json", "p0.json"]
    with pytest.raises(FileExistsError, match="inside the input"):
        import_layouts("horizonnet", src, src / "out")


def test_panoannotator_synthetic_box() -> None:
    # a 4 x 2 m room, camera 1.5 m high, 2.5 m ceiling; PanoAnnotator axes: x_cam = -z, y_cam = -x
    data = {
        "cameraHeight": 1.5,
        "layoutHeight": 2.5,
        "layoutPoints": {"points": [{"xyz": [x, 0.0, z]} for x, z in [(-1, -2), (1, -2), (1, 2), (-1, 2)]]},
    }
    lay = panoannotator_layout(data, 256)
    r = math.hypot(1, 2)
    np.testing.assert_allclose(lay.corners[:, 2], 256 * (0.5 + math.atan2(1.5, r) / math.pi))
    np.testing.assert_allclose(lay.corners[:, 1], 256 * (0.5 - math.atan2(1.0, r) / math.pi))
    # the corner in front (x_cam = 2, y_cam = 1: front-left) sits left of the centre column
    u_front_left = 512 * (1 - math.atan2(1, 2) / math.pi) / 2
    assert np.min(np.abs(lay.corners[:, 0] - u_front_left)) < 1e-9


def test_panoannotator_real_demo(tmp_path: Path) -> None:
    if not DEMO.is_file():
        pytest.skip(f"LGT-Net demo not found at {DEMO}")
    data = json.loads(DEMO.read_text())
    coords = np.array([p["coords"] for p in data["layoutPoints"]["points"]])
    for fmt in ("panoannotator", "lgtnet"):
        import_layouts(fmt, DEMO, tmp_path / fmt)
        lay, _ = read_horizonnet_json(tmp_path / fmt / "demo.json", 512, 1024)
        assert len(lay.corners) == len(coords) == 6
        # the u of every corner is PanoAnnotator's own `coords` u (checks the axis convention)
        d = np.abs((lay.corners[:, 0][:, None] / 1024 - coords[None, :, 0] + 0.5) % 1 - 0.5)
        assert d.min(axis=1).max() < 1e-9
        assert (lay.corners[:, 2] > 256).all() and (lay.corners[:, 1] < 256).all()
        # farther corners are closer to the horizon; rows from xyz and the heights
        xyz = np.array([p["xyz"] for p in data["layoutPoints"]["points"]])
        r = np.hypot(xyz[:, 0], xyz[:, 2])
        v_floor = 512 * (0.5 + np.arctan2(data["cameraHeight"], r) / math.pi)
        np.testing.assert_allclose(np.sort(lay.corners[:, 2]), np.sort(v_floor), atol=1e-6)


def test_pair_1050_poses(tmp_path: Path) -> None:
    if not (PAIR / "pair.json").is_file():
        pytest.skip(f"ZInD pair 1050 not found at {PAIR}")
    pair = json.loads((PAIR / "pair.json").read_text())
    (zx, zy), rot = pair["pano2_coordinates_relative_to_pano1"][0], pair["pano2_rotation_relative_to_pano1"]
    x, y = zy, zx  # ZInD (x, y) is (y, x) in docs/design.md's frame (the fixture's README)
    assert (x, y) == pytest.approx((3.5898, -0.0316), abs=1e-4)
    assert ((rot + 180) % 360 - 180) == pytest.approx(-0.505, abs=1e-3)
    second = PAIR_POSES["panoramas"][1]  # the pose file the other tests and the README use is this one
    assert (second["x"], second["y"], second["yaw_deg"]) == pytest.approx((x, y, (rot + 180) % 360 - 180), abs=1e-3)
    write_pair_poses(tmp_path / "poses.json")
    scene = read_scene(import_poses(PAIR, tmp_path / "poses.json", tmp_path / "pair"), load_images=False)
    a, b = scene.panoramas
    assert a.id == "floor_01_partial_room_08_pano_18"
    assert np.linalg.norm(b.position - a.position) == pytest.approx(3.59, abs=5e-3)
    assert scene.units == "camera-heights"
