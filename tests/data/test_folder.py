"""Tests for layoutmvs.formats.folder (the scene folder of DESIGN.md)."""

from __future__ import annotations

import json
import math
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from PIL import Image

from layoutmvs.formats import folder
from layoutmvs.formats.folder import SceneFormatError, load_panorama, read_scene, validate_scene, write_scene
from layoutmvs.formats.scene import Panorama, Room, Scene
from layoutmvs.layout.layout2d import Layout2D

H, W = 32, 64
BOX = [[0.0, 0.0], [4.0, 0.0], [4.0, 3.0], [0.0, 3.0]]


def _pose(yaw: float, x: float, y: float, z: float) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0, x], [s, c, 0, y], [0, 0, 1, z], [0, 0, 0, 1]], dtype=np.float64)


def _scene(seed: int = 0, maps: bool = True) -> Scene:
    rng = np.random.default_rng(seed)
    panos = []
    for i, (yaw, x, y, z) in enumerate([(0.0, 1.0, 1.0, 1.45), (0.7123456789, 3.1, 2.2, 1.5)]):
        p = Panorama(
            id=f"p{i}",
            T_world_cam=_pose(yaw, x, y, z),
            room="r0",
            image=rng.integers(0, 256, (H, W, 3), dtype=np.uint8),
        )
        if maps:
            p.semantic = rng.integers(0, 7, (H, W), dtype=np.uint8)
            depth = rng.uniform(0.3, 6.0, (H, W)).astype(np.float32)
            depth[0, :5] = 0.0
            p.depth = depth
            p.layout_depth = rng.uniform(0.5, 5.0, (H, W)).astype(np.float32)
        panos.append(p)
    panos[0].layout = Layout2D(
        [[3.25, 7.0, 22.75], [19.125, 13.0, 21.0], [35.5, 8.25, 23.5], [50.75, 12.5, 21.25]], H, W
    )
    panos[0].layout_info = {"z0": 50.0, "z1": -52.25}
    room = Room(id="r0", floor_z=0.0, ceiling_z=2.8, floor_polygon=np.array(BOX))
    return Scene(name="box", panoramas=panos, rooms=[room], metadata={"seed": seed, "source": "test"})


@pytest.fixture
def scene_dir(tmp_path: Path) -> Path:
    return write_scene(_scene(), tmp_path / "scene")


def _files(root: Path) -> dict[str, bytes]:
    return {p.relative_to(root).as_posix(): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def _edit_json(root: Path, fn: Callable[[dict[str, Any]], None]) -> None:
    sj = root / "scene.json"
    data = json.loads(sj.read_text())
    fn(data)
    sj.write_text(json.dumps(data))


def _siblings(path: Path) -> list[str]:
    return sorted(os.listdir(path.parent))


# ---------------------------------------------------------------- round trips


def test_round_trip(scene_dir: Path) -> None:
    src = _scene()
    got = read_scene(scene_dir)
    assert got.name == "box" and got.metadata == {"seed": 0, "source": "test"}
    assert [p.id for p in got.panoramas] == ["p0", "p1"]
    for a, b in zip(src.panoramas, got.panoramas, strict=True):
        np.testing.assert_allclose(b.T_world_cam, a.T_world_cam, atol=1e-12, rtol=0)
        assert b.room == a.room
        assert b.image is not None and b.image.dtype == np.uint8 and b.image.shape == (H, W, 3)
        np.testing.assert_array_equal(b.image, a.image)
        np.testing.assert_array_equal(b.semantic, a.semantic)
        assert b.depth is not None and b.depth.dtype == np.float32
        np.testing.assert_allclose(b.depth, a.depth, atol=1e-3, rtol=0)
        np.testing.assert_allclose(b.layout_depth, a.layout_depth, atol=1e-3, rtol=0)
        assert (b.depth == 0).sum() == (a.depth == 0).sum()
        assert b.image_path == scene_dir / "rgb" / f"{a.id}.png"
    lay = got.panoramas[0].layout
    assert isinstance(lay, Layout2D)
    np.testing.assert_allclose(lay.corners, src.panoramas[0].layout.corners, atol=1e-6, rtol=0)
    assert got.panoramas[0].layout_info["z1"] == -52.25
    assert "layout" not in got.panoramas[1].extras
    (room,) = got.rooms
    assert room.id == "r0" and room.floor_z == 0.0 and room.ceiling_z == 2.8
    np.testing.assert_array_equal(room.floor_polygon, np.array(BOX))


def test_scene_json_layout(scene_dir: Path) -> None:
    data = json.loads((scene_dir / "scene.json").read_text())
    assert list(data) == ["version", "units", "name", "metadata", "panoramas", "rooms"]
    assert data["version"] == 2 and data["units"] == "m"
    assert data["panoramas"][0] == {
        "id": "p0",
        "image": "rgb/p0.png",
        "T_world_cam": _pose(0.0, 1.0, 1.0, 1.45).tolist(),
        "room": "r0",
    }
    assert sorted(_files(scene_dir)) == [
        ".layoutmvs-output.json", "depth/p0.png", "depth/p1.png", "layout/p0.json", "layout_depth/p0.png",
        "layout_depth/p1.png", "rgb/p0.png", "rgb/p1.png", "scene.json", "semantic/p0.png", "semantic/p1.png",
    ]  # fmt: skip
    with Image.open(scene_dir / "depth" / "p0.png") as im:
        assert im.mode.startswith("I;16")


def test_deterministic_bytes(tmp_path: Path) -> None:
    a = write_scene(_scene(), tmp_path / "a")
    b = write_scene(_scene(), tmp_path / "b")
    fa, fb = _files(a), _files(b)
    assert fa.keys() == fb.keys()
    for k in fa:
        assert fa[k] == fb[k], k
    # reading and writing again reproduces the same bytes
    c = write_scene(read_scene(a), tmp_path / "c")
    assert _files(c) == fa


def test_lazy_read_and_load(scene_dir: Path, tmp_path: Path) -> None:
    lazy = read_scene(scene_dir, load_images=False)
    p = lazy.panoramas[1]
    assert p.image is None and p.depth is None and p.semantic is None
    assert p.image_path == scene_dir / "rgb" / "p1.png"
    assert set(p.files) == {"semantic", "depth", "layout_depth"}
    assert isinstance(lazy.panoramas[0].layout, Layout2D)
    full = read_scene(scene_dir)
    load_panorama(p)
    np.testing.assert_array_equal(p.image, full.panoramas[1].image)
    np.testing.assert_array_equal(p.depth, full.panoramas[1].depth)
    # writing a lazily read scene decodes from the source files
    out = write_scene(read_scene(scene_dir, load_images=False), tmp_path / "copy")
    assert _files(out) == _files(scene_dir)


def test_scene_without_rooms_or_maps(tmp_path: Path) -> None:
    s = _scene(maps=False)
    s.rooms = []
    for p in s.panoramas:
        p.room = None
        p.extras.clear()
        p.layout, p.layout_info = None, {}
    s.metadata = {}
    out = write_scene(s, tmp_path / "bare")
    assert sorted(_files(out)) == [".layoutmvs-output.json", "rgb/p0.png", "rgb/p1.png", "scene.json"]
    got = read_scene(out)
    assert got.rooms == [] and got.panoramas[0].room is None and got.panoramas[0].depth is None
    assert "room" not in json.loads((out / "scene.json").read_text())["panoramas"][0]


def test_depth_encoding(tmp_path: Path) -> None:
    s = _scene()
    d = np.full((H, W), 2.0, dtype=np.float32)
    d[0, :6] = [-1.0, np.nan, np.inf, 70.0, 1.2344, 1.2346]
    s.panoramas[0].depth = d
    out = write_scene(s, tmp_path / "d")
    with Image.open(out / "depth" / "p0.png") as im:
        mm = np.asarray(im)
    assert mm.dtype == np.uint16
    assert mm[0, :6].tolist() == [0, 0, 0, 65535, 1234, 1235]
    assert mm[1, 0] == 2000
    back = read_scene(out).panoramas[0].depth
    assert back[0, :6].tolist() == pytest.approx([0, 0, 0, 65.535, 1.234, 1.235])


def test_grey_and_rgba_images_become_rgb(scene_dir: Path) -> None:
    grey = np.arange(H * W, dtype=np.uint8).reshape(H, W)
    Image.fromarray(grey).save(scene_dir / "rgb" / "p0.png")
    rgba = np.dstack([_scene().panoramas[1].image, np.full((H, W), 7, np.uint8)])
    Image.fromarray(rgba).save(scene_dir / "rgb" / "p1.png")
    got = read_scene(scene_dir)
    assert got.panoramas[0].image.shape == (H, W, 3)
    np.testing.assert_array_equal(got.panoramas[0].image, np.dstack([grey] * 3))
    np.testing.assert_array_equal(got.panoramas[1].image, rgba[..., :3])


def test_clockwise_polygon_is_stored_ccw(scene_dir: Path) -> None:
    cw = [[0, 0], [0, 3], [4, 3], [4, 0]]
    _edit_json(scene_dir, lambda d: d["rooms"][0].__setitem__("floor_polygon", cw))
    poly = read_scene(scene_dir).rooms[0].floor_polygon
    np.testing.assert_array_equal(poly, [[0, 0], [4, 0], [4, 3], [0, 3]])
    x, y = poly[:, 0], poly[:, 1]
    assert np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y) > 0


def test_write_clockwise_room_writes_ccw(tmp_path: Path) -> None:
    s = _scene()
    s.rooms[0].floor_polygon = np.array(BOX[::-1])
    out = write_scene(s, tmp_path / "s")
    written = json.loads((out / "scene.json").read_text())["rooms"][0]["floor_polygon"]
    assert written == [[0.0, 3.0], [0.0, 0.0], [4.0, 0.0], [4.0, 3.0]]  # CCW, first corner kept
    np.testing.assert_array_equal(s.rooms[0].floor_polygon, np.array(BOX[::-1]))  # input untouched


# ---------------------------------------------------------------- bad folders


def _rot_scaled(d: dict[str, Any]) -> None:
    d["panoramas"][1]["T_world_cam"][0][0] = 1.5


BAD_JSON_EDITS: list[tuple[str, Callable[[dict[str, Any]], None], str]] = [
    ("version", lambda d: d.__setitem__("version", 3), r"scene\.json: version: unsupported version 3"),
    ("units", lambda d: d.__setitem__("units", "mm"), r"scene\.json: units"),
    ("pose", _rot_scaled, r"scene\.json: panoramas\[1\]\.T_world_cam: not an SE\(3\) pose.*orthonormal"),
    (
        "pose-shape",
        lambda d: d["panoramas"][0].__setitem__("T_world_cam", [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 1]]),
        r"panoramas\[0\]\.T_world_cam: expected a 4x4",
    ),
    (
        "pose-row",
        lambda d: d["panoramas"][0]["T_world_cam"].__setitem__(3, [0, 0, 0.5, 1]),
        r"panoramas\[0\]\.T_world_cam: not an SE\(3\) pose.*last row",
    ),
    (
        "reflection",
        lambda d: d["panoramas"][0]["T_world_cam"][2].__setitem__(2, -1),
        r"panoramas\[0\]\.T_world_cam: .*determinant",
    ),
    (
        "dup-pano",
        lambda d: d["panoramas"][1].__setitem__("id", "p0"),
        r"panoramas\[1\]\.id: duplicate panorama id 'p0'",
    ),
    ("case-pano", lambda d: d["panoramas"][1].__setitem__("id", "P0"), r"panoramas\[1\]\.id: .*case"),
    (
        "dup-room",
        lambda d: d["rooms"].append(dict(d["rooms"][0])),
        r"scene\.json: rooms\[1\]\.id: duplicate room id 'r0'",
    ),
    (
        "unknown-room",
        lambda d: d["panoramas"][1].__setitem__("room", "kitchen"),
        r"panoramas\[1\]\.room: unknown room 'kitchen'",
    ),
    (
        "two-corners",
        lambda d: d["rooms"][0].__setitem__("floor_polygon", [[0, 0], [4, 0]]),
        r"rooms\[0\]\.floor_polygon: .*at least 3 corners",
    ),
    (
        "bowtie",
        lambda d: d["rooms"][0].__setitem__("floor_polygon", [[0, 0], [4, 3], [4, 0], [0, 3]]),
        r"rooms\[0\]\.floor_polygon: .*self-intersects",
    ),
    (
        "ceiling-low",
        lambda d: d["rooms"][0].__setitem__("ceiling_z", 0.0),
        r"rooms\[0\]\.ceiling_z: ceiling_z = 0\.0 must be above floor_z",
    ),
    (
        "cam-xy",
        lambda d: d["panoramas"][1]["T_world_cam"][0].__setitem__(3, 5.0),
        r"panoramas\[1\]: camera at .* outside its room 'r0': xy is not inside",
    ),
    (
        "cam-z",
        lambda d: d["panoramas"][0]["T_world_cam"][2].__setitem__(3, 2.8),
        r"panoramas\[0\]: camera at .* outside its room 'r0': z is not strictly between",
    ),
    (
        "bad-id",
        lambda d: d["panoramas"][0].__setitem__("id", "a/b"),
        r"panoramas\[0\]\.id: invalid panorama id",
    ),
    ("dotdot-id", lambda d: d["panoramas"][0].__setitem__("id", ".."), r"panoramas\[0\]\.id: invalid"),
    ("space-id", lambda d: d["panoramas"][0].__setitem__("id", "p 0"), r"panoramas\[0\]\.id: invalid"),
    ("no-panos", lambda d: d.pop("panoramas"), r"scene\.json: panoramas: missing"),
    (
        "image-escape",
        lambda d: d["panoramas"][0].__setitem__("image", "../x.png"),
        r"panoramas\[0\]\.image: .*inside the scene folder",
    ),
    (
        "repeated-corner",
        lambda d: d["rooms"][0].__setitem__("floor_polygon", [[0, 0], [4, 0], [4, 0], [4, 3], [0, 3]]),
        r"rooms\[0\]\.floor_polygon: .*repeats a corner",
    ),
    (
        "floor-z-type",
        lambda d: d["rooms"][0].__setitem__("floor_z", "low"),
        r"rooms\[0\]\.floor_z: expected a finite number",
    ),
]


@pytest.mark.parametrize(
    ("edit", "match"), [(e, m) for _, e, m in BAD_JSON_EDITS], ids=[n for n, _, _ in BAD_JSON_EDITS]
)
def test_bad_scene_json(scene_dir: Path, edit: Callable[[dict[str, Any]], None], match: str) -> None:
    _edit_json(scene_dir, edit)
    with pytest.raises(SceneFormatError, match=match):
        read_scene(scene_dir, load_images=False)


def test_missing_and_broken_scene_json(tmp_path: Path, scene_dir: Path) -> None:
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(SceneFormatError, match=r"scene\.json: missing"):
        read_scene(empty)
    (scene_dir / "scene.json").write_text('{"version": 1,')
    with pytest.raises(SceneFormatError, match=r"scene\.json: not valid JSON"):
        read_scene(scene_dir)
    with pytest.raises(SceneFormatError, match="not a directory"):
        read_scene(tmp_path / "nope")


@pytest.mark.parametrize("load_images", [True, False])
def test_missing_image(scene_dir: Path, load_images: bool) -> None:
    (scene_dir / "rgb" / "p1.png").unlink()
    with pytest.raises(SceneFormatError, match=r"rgb/p1\.png: image file not found"):
        read_scene(scene_dir, load_images=load_images)


@pytest.mark.parametrize("load_images", [True, False])
def test_image_not_2_to_1(scene_dir: Path, load_images: bool) -> None:
    Image.fromarray(np.zeros((60, 128, 3), np.uint8)).save(scene_dir / "rgb" / "p1.png")
    with pytest.raises(SceneFormatError, match=r"rgb/p1\.png: .*must be 2:1, got 128x60"):
        read_scene(scene_dir, load_images=load_images)


@pytest.mark.parametrize("load_images", [True, False])
@pytest.mark.parametrize("size", [(1, 2), (16, 32), (31, 62)])
def test_images_smaller_than_64_by_32_are_refused(scene_dir: Path, load_images: bool, size: tuple[int, int]) -> None:
    # a 2 x 1 panorama in a scene folder used to reconstruct with exit 0 (issue 20)
    Image.fromarray(np.zeros((*size, 3), np.uint8)).save(scene_dir / "rgb" / "p1.png")
    with pytest.raises(SceneFormatError, match=rf"rgb/p1\.png: image is {size[1]}x{size[0]}, smaller than the 64x32"):
        read_scene(scene_dir, load_images=load_images)


@pytest.mark.parametrize("load_images", [True, False])
@pytest.mark.parametrize("kind", ["semantic", "depth", "layout_depth"])
def test_map_size_mismatch(scene_dir: Path, kind: str, load_images: bool) -> None:
    dtype = np.uint8 if kind == "semantic" else np.uint16
    Image.fromarray(np.zeros((16, 32), dtype)).save(scene_dir / kind / "p0.png")
    with pytest.raises(SceneFormatError, match=rf"{kind}/p0\.png: map is 32x16 but the image is 64x32"):
        read_scene(scene_dir, load_images=load_images)


def test_depth_must_be_16_bit(scene_dir: Path) -> None:
    Image.fromarray(np.zeros((H, W), np.uint8)).save(scene_dir / "depth" / "p0.png")
    with pytest.raises(SceneFormatError, match=r"depth/p0\.png: expected a 16-bit greyscale PNG"):
        read_scene(scene_dir)


def test_bad_layout_file(scene_dir: Path) -> None:
    (scene_dir / "layout" / "p0.json").write_text(json.dumps({"uv": [[0.1, 0.2], [0.1, 0.8], [0.5, 0.3]]}))
    with pytest.raises(SceneFormatError, match=r"layout/p0\.json: odd number of points"):
        read_scene(scene_dir, load_images=False)


# ---------------------------------------------------------------- bad scenes on write


def _bad_pose(s: Scene) -> None:
    s.panoramas[1].T_world_cam[:3, :3] *= 1.01


BAD_SCENES: list[tuple[str, Callable[[Scene], None], str]] = [
    ("pose", _bad_pose, r"scene\.json: panoramas\[1\]\.T_world_cam: not an SE\(3\) pose"),
    ("dup", lambda s: setattr(s.panoramas[1], "id", "p0"), r"panoramas\[1\]\.id: duplicate"),
    ("sep", lambda s: setattr(s.panoramas[1], "id", "x\\y"), r"panoramas\[1\]\.id: invalid"),
    ("room", lambda s: setattr(s.panoramas[1], "room", "r9"), r"panoramas\[1\]\.room: unknown room"),
    ("heights", lambda s: setattr(s.rooms[0], "ceiling_z", -1.0), r"rooms\[0\]\.ceiling_z"),
    ("outside", lambda s: s.panoramas[0].T_world_cam.__setitem__((1, 3), -0.5), r"panoramas\[0\]: camera at"),
    (
        "image-size",
        lambda s: setattr(s.panoramas[1], "image", np.zeros((32, 60, 3), np.uint8)),
        r"rgb/p1\.png: image is 60x32, an equirectangular panorama must be 2:1",
    ),
    (
        "image-dtype",
        lambda s: setattr(s.panoramas[1], "image", np.zeros((H, W, 3), np.float32)),
        r"rgb/p1\.png: image must be \(H, W, 3\) uint8",
    ),
    (
        "depth-size",
        lambda s: setattr(s.panoramas[1], "depth", np.zeros((H, W + 2), np.float32)),
        r"depth/p1\.png: map is",
    ),
    (
        "semantic-float",
        lambda s: setattr(s.panoramas[0], "semantic", np.zeros((H, W), np.float32)),
        r"semantic/p0\.png: class ids must be integers",
    ),
    (
        "layout-size",
        lambda s: s.panoramas[1].__setattr__("layout", s.panoramas[0].layout.resized(64)),
        r"layout/p1\.json: the layout is for a 128x64 image",
    ),
    (
        "metadata",
        lambda s: s.metadata.__setitem__("arr", np.zeros(2)),
        r"scene\.json: metadata: not JSON-serialisable",
    ),
    (
        "no-image",
        lambda s: setattr(s.panoramas[1], "image", None),
        r"rgb/p1\.png: panorama 'p1' has no image",
    ),
]


@pytest.mark.parametrize(("mutate", "match"), [(m, r) for _, m, r in BAD_SCENES], ids=[n for n, _, _ in BAD_SCENES])
def test_bad_scene_on_write(tmp_path: Path, mutate: Callable[[Scene], None], match: str) -> None:
    s = _scene()
    mutate(s)
    target = tmp_path / "out"
    with pytest.raises(SceneFormatError, match=match):
        write_scene(s, target)
    assert _siblings(target) == []


def test_validate_scene_accepts_good_scene() -> None:
    validate_scene(_scene())


# ---------------------------------------------------------------- atomicity and overwrite


def test_failed_write_leaves_nothing(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    real = folder.write_png
    calls = {"n": 0}

    def flaky(path: Path, arr: np.ndarray) -> None:
        calls["n"] += 1
        if calls["n"] == 4:
            path.write_bytes(b"\x89PNG half")
            raise OSError("disk full")
        real(path, arr)

    monkeypatch.setattr(folder, "write_png", flaky)
    target = tmp_path / "out"
    with pytest.raises(OSError, match="disk full"):
        write_scene(_scene(), target)
    assert calls["n"] == 4
    assert not target.exists()
    assert _siblings(target) == []


def test_failed_overwrite_keeps_old(scene_dir: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    before = _files(scene_dir)

    def boom(path: Path, arr: np.ndarray) -> None:
        raise OSError("disk full")

    monkeypatch.setattr(folder, "write_png", boom)
    with pytest.raises(OSError, match="disk full"):
        write_scene(_scene(seed=1), scene_dir, overwrite=True)
    assert _files(scene_dir) == before
    assert _siblings(scene_dir) == ["scene"]


def test_existing_folder_needs_overwrite(scene_dir: Path) -> None:
    before = _files(scene_dir)
    with pytest.raises(FileExistsError, match=str(scene_dir)):
        write_scene(_scene(seed=1), scene_dir)
    assert _files(scene_dir) == before
    (scene_dir / "stale.txt").write_text("old file")  # a file layoutmvs did not write: never deleted
    with pytest.raises(FileExistsError, match="stale.txt"):
        write_scene(_scene(seed=1), scene_dir, overwrite=True)
    assert (scene_dir / "stale.txt").read_text() == "old file"
    (scene_dir / "stale.txt").unlink()
    write_scene(_scene(seed=1), scene_dir, overwrite=True)
    assert _files(scene_dir) != before
    np.testing.assert_array_equal(read_scene(scene_dir).panoramas[0].image, _scene(seed=1).panoramas[0].image)
    assert _siblings(scene_dir) == ["scene"]


def test_overwrite_refuses_non_scene_folder(tmp_path: Path) -> None:
    other = tmp_path / "docs"
    other.mkdir()
    (other / "notes.txt").write_text("precious")
    with pytest.raises(FileExistsError, match="was not written by layoutmvs"):
        write_scene(_scene(), other, overwrite=True)
    assert (other / "notes.txt").read_text() == "precious"
    empty = tmp_path / "empty"
    empty.mkdir()
    write_scene(_scene(), empty, overwrite=True)
    assert (empty / "scene.json").is_file()


# ---------------------------------------------------------------- bounds (issue 20)


@pytest.mark.parametrize(
    ("edit", "match"),
    [
        (
            lambda d: d["rooms"][0].__setitem__(
                "floor_polygon", [[np.cos(a) + 2, np.sin(a) + 1.5] for a in np.linspace(0, 6.28, 300, endpoint=False)]
            ),
            r"rooms\[0\]\.floor_polygon: 300 corners, more than the 256",
        ),
        (lambda d: d["rooms"][0].__setitem__("floor_z", 1e300), r"rooms\[0\]\.floor_z: 1e\+300 is beyond 1e\+06 m"),
        (
            lambda d: d["rooms"][0].__setitem__("floor_polygon", [[0, 0], [4e6, 0], [4e6, 3], [0, 3]]),
            r"rooms\[0\]\.floor_polygon: coordinates beyond",
        ),
        (lambda d: d["panoramas"][0].__setitem__("id", "p" * 201), r"panoramas\[0\]\.id: .*201 characters"),
        (lambda d: d["rooms"][0].__setitem__("id", "r" * 201), r"rooms\[0\]\.id: expected a string of 1 to 200"),
        (
            lambda d: d["panoramas"][0]["T_world_cam"][0].__setitem__(3, 2e6),
            r"panoramas\[0\]\.T_world_cam: the camera position is beyond",
        ),
    ],
    ids=["many-corners", "huge-z", "huge-xy", "long-id", "long-room-id", "far-camera"],
)
def test_scene_json_bounds(scene_dir: Path, edit: Callable[[dict[str, Any]], None], match: str) -> None:
    _edit_json(scene_dir, edit)
    with pytest.raises(SceneFormatError, match=match):
        read_scene(scene_dir, load_images=False)


def test_scene_json_integers_beyond_floats_are_input_errors(scene_dir: Path) -> None:
    sj = scene_dir / "scene.json"
    text = json.dumps(json.loads(sj.read_text()))
    sj.write_text(text.replace('"floor_z": 0.0', '"floor_z": 1' + "0" * 400, 1))
    with pytest.raises(SceneFormatError, match=r"rooms\[0\]\.floor_z: expected a finite number"):
        read_scene(scene_dir, load_images=False)
