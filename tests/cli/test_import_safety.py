"""``layoutmvs import``: hostile inputs end in exit 2, one stderr line and no output folder.

Bad cases (each ``import poses`` unless named): an image path with ``..``, an absolute one, a symbolic
link out of PANOS_DIR, a truncated image, a PNG header claiming 100000 x 50000, a tiny image, a 2 x 1
image, not an image at all, a top-level JSON list, JSON nested 100000 deep, a CSV field over the csv
module's limit, a bad ``--max-width``; ``import zind`` with an ``image_path`` out of the tour folder.
Good cases still import: a link that stays inside, ``--max-width``, an image wider than 8192.
"""

from __future__ import annotations

import json
import struct
import zlib
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from layoutmvs.cli.main import main
from layoutmvs.formats.folder import read_scene
from layoutmvs.io.images import MAX_WIDTH

TINY_ZIND = Path(__file__).resolve().parents[1] / "data" / "fixtures" / "zind_tiny.json"


def _pano(path: Path, h: int = 32, w: int | None = None) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(np.full((h, w or 2 * h, 3), 90, np.uint8)).save(path)
    return path


def _png_header_only(path: Path, width: int, height: int) -> Path:
    def chunk(kind: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)

    ihdr = struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0)
    path.write_bytes(b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IEND", b""))
    return path


def _one_error(capsys: pytest.CaptureFixture) -> str:
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and err.endswith("\n"), err
    assert lines[0].startswith("layoutmvs import: error: "), lines[0]
    return lines[0]


def _no_output(out: Path) -> None:
    assert not out.exists()
    assert not [p for p in out.parent.iterdir() if p.name.startswith(f".{out.name}")], list(out.parent.iterdir())


@pytest.fixture()
def site(tmp_path: Path) -> Path:
    """``panos/`` with a good panorama ``a.png``, and ``secret/x.png`` beside it (a valid panorama too)."""
    _pano(tmp_path / "panos" / "a.png")
    _pano(tmp_path / "secret" / "x.png")
    return tmp_path


def _poses(site: Path, image: str, name: str = "poses.json") -> Path:
    path = site / name
    path.write_text(
        json.dumps(
            {
                "panoramas": [{"image": "a.png", "x": 0, "y": 0, "z": 1.5, "yaw_deg": 0}]
                + [{"image": image, "id": "b", "x": 1, "y": 0, "z": 1.5, "yaw_deg": 0}]
            }
        )
    )
    return path


def _run(site: Path, poses: Path, *extra: str) -> int:
    return main(["import", "poses", str(site / "panos"), str(poses), "--out", str(site / "out"), *extra])


def _bad_images(site: Path) -> dict[str, tuple[str, str]]:
    """case -> (the image name in the pose file, what the error line must say)."""
    panos = site / "panos"
    (panos / "link.png").symlink_to(site / "secret" / "x.png")
    (panos / "linkdir").symlink_to(site / "secret")
    rng = np.random.default_rng(0)
    Image.fromarray(rng.integers(0, 255, (64, 128, 3), dtype=np.uint8)).save(panos / "full.jpg")
    data = (panos / "full.jpg").read_bytes()
    (panos / "cut.jpg").write_bytes(data[: len(data) // 2])
    _png_header_only(panos / "bomb.png", 100000, 50000)
    _pano(panos / "tiny.png", 1, 2)
    _pano(panos / "small.png", 32, 63)
    (panos / "notes.png").write_bytes(b"not an image at all\n" * 20)
    return {
        "dotdot": ("../secret/x.png", "panoramas[1].image: '../secret/x.png' holds '..'"),
        "absolute": (str(site / "secret" / "x.png"), "panoramas[1].image: "),
        "symlink": ("link.png", "panoramas[1].image: 'link.png' resolves to"),
        "symlinked-folder": ("linkdir/x.png", "outside PANOS_DIR"),
        "truncated": ("cut.jpg", "cut.jpg: the panorama image is truncated or corrupt"),
        "bomb": ("bomb.png", "bomb.png: image header claims too many pixels"),
        "2x1": ("tiny.png", "tiny.png: image is 2x1, smaller than the 64x32"),
        "63x32": ("small.png", "small.png: "),
        "not-an-image": ("notes.png", "notes.png: not an image this tool reads"),
    }


@pytest.mark.parametrize(
    "case", ["dotdot", "absolute", "symlink", "symlinked-folder", "truncated", "bomb", "2x1", "63x32", "not-an-image"]
)
def test_bad_images_are_refused(site: Path, capsys: pytest.CaptureFixture, case: str) -> None:
    image, says = _bad_images(site)[case]
    poses = _poses(site, image)
    assert _run(site, poses) == 2
    line = _one_error(capsys)
    assert says in line and "poses.json" in line, line
    if case == "absolute":
        assert "absolute path" in line
    if case in ("dotdot", "absolute", "symlink", "symlinked-folder"):
        assert "PANOS_DIR" in line
    _no_output(site / "out")
    # the same image names in a CSV pose file: the row is named
    (site / "poses.csv").write_text(f"image,x,y,z,yaw_deg\na.png,0,0,1.5,0\n{image},1,0,1.5,0\n")
    assert _run(site, site / "poses.csv") == 2
    line = _one_error(capsys)
    assert "poses.csv: row 3: image: " in line, line
    _no_output(site / "out")


@pytest.mark.parametrize(
    ("text", "says"),
    [
        ('[{"image": "a.png", "x": 0, "y": 0, "z": 1, "yaw_deg": 0}]', "expected an object with 'panoramas'"),
        ("[" * 100000 + "]" * 100000, "nested deeper than 64"),
        ('{"panoramas": ' + '{"a": ' * 100000 + "1" + "}" * 100001, "nested deeper than 64"),
        ('{"panoramas": [{"image": "a.png", "x": NaN, "y": 0, "z": 1, "yaw_deg": 0}]}', "NaN"),
        ('{"panoramas": [], "units": "m"}', "no panoramas"),
        ('"just a string"', "expected an object with 'panoramas'"),
    ],
)
@pytest.mark.parametrize("suffix", [".json", ".txt"])
def test_bad_json_pose_files(site: Path, capsys: pytest.CaptureFixture, text: str, says: str, suffix: str) -> None:
    if suffix == ".txt" and text.startswith('"'):  # neither { nor [ first, no .json suffix: read as CSV
        says = "row 1 (header): missing column(s)"
    poses = site / f"poses{suffix}"
    poses.write_text(text)
    assert _run(site, poses) == 2
    line = _one_error(capsys)
    assert says in line and poses.name in line, line
    assert len(line) < 600
    _no_output(site / "out")


def test_bad_csv_pose_files(site: Path, capsys: pytest.CaptureFixture) -> None:
    poses = site / "poses.csv"
    poses.write_text("image,x,y,z,yaw_deg\na.png,0,0,1,0\n" + '"' + "x" * 200000 + '",0,0,1,0\n')
    assert _run(site, poses) == 2
    assert "poses.csv: row " in _one_error(capsys)
    poses.write_bytes(b"image,x,y,z,yaw_deg\n\xff\xfe,0,0,1,0\n")
    assert _run(site, poses) == 2
    assert "not a UTF-8 text file" in _one_error(capsys)
    _no_output(site / "out")


@pytest.mark.parametrize("width", ["1001", "32", "16384", "0", "-8192"])
def test_bad_max_width(site: Path, capsys: pytest.CaptureFixture, width: str) -> None:
    poses = site / "poses.json"
    poses.write_text(json.dumps({"panoramas": [{"image": "a.png", "x": 0, "y": 0, "z": 1.5, "yaw_deg": 0}]}))
    assert _run(site, poses, f"--max-width={width}") == 2
    assert "--max-width: expected an even width from 64 to 8192" in _one_error(capsys)
    _no_output(site / "out")


def test_good_cases_still_import(site: Path, capsys: pytest.CaptureFixture) -> None:
    panos = site / "panos"
    (panos / "sub").mkdir()
    _pano(panos / "sub" / "b.png", 512)  # 1024 x 512
    (panos / "inner.png").symlink_to(panos / "sub" / "b.png")  # a link that stays inside PANOS_DIR
    poses = site / "poses.json"
    poses.write_text(
        json.dumps(
            {
                "panoramas": [
                    {"image": "a.png", "x": 0, "y": 0, "z": 1.5, "yaw_deg": 0},
                    {"image": "./sub/b.png", "x": 1, "y": 0, "z": 1.5, "yaw_deg": 0},
                    {"image": "inner.png", "id": "c", "x": 2, "y": 0, "z": 1.5, "yaw_deg": 0},
                ]
            }
        )
    )
    assert _run(site, poses, "--max-width", "256") == 0, capsys.readouterr().err
    scene = read_scene(site / "out")
    assert [p.image.shape for p in scene.panoramas] == [(32, 64, 3), (128, 256, 3), (128, 256, 3)]
    sources = scene.metadata["image_sources"]
    assert sources["a"] == {"path": str(panos / "a.png"), "width": 64, "height": 32, "resized_to": None}
    assert sources["b"]["resized_to"] == [256, 128] and (sources["b"]["width"], sources["b"]["height"]) == (1024, 512)
    assert sources["c"]["path"] == str(panos / "inner.png")
    # the default keeps everything up to 8192 wide
    assert _run(site, poses, "--overwrite") == 0
    assert read_scene(site / "out").panoramas[1].image.shape == (512, 1024, 3)


def test_default_max_width_is_the_scene_folder_limit() -> None:
    from layoutmvs.cli.main import build_parser

    args = build_parser().parse_args(["import", "poses", "p", "q", "--out", "o"])
    assert args.max_width == MAX_WIDTH
    for source in (["zind", "t"], ["s2d3d", "a"]):
        assert build_parser().parse_args(["import", *source, "--out", "o"]).max_width == MAX_WIDTH


def _tour(tmp_path: Path) -> tuple[Path, dict]:
    data = json.loads(TINY_ZIND.read_text())
    tour = tmp_path / "tour"
    tour.mkdir()
    for floor in data["merger"].values():
        for complete in floor.values():
            for partial in complete.values():
                for pano in partial.values():
                    _pano(tour / pano["image_path"], 64)
    return tour, data


def _first_pano(data: dict) -> dict:
    return data["merger"]["floor_01"]["complete_room_01"]["partial_room_01"]["pano_01"]


@pytest.mark.parametrize("how", ["dotdot", "absolute", "symlink"])
def test_zind_images_must_stay_inside_the_tour(tmp_path: Path, capsys: pytest.CaptureFixture, how: str) -> None:
    tour, data = _tour(tmp_path)
    secret = _pano(tmp_path / "secret.png", 64)
    if how == "dotdot":
        _first_pano(data)["image_path"] = "../secret.png"
    elif how == "absolute":
        _first_pano(data)["image_path"] = str(secret)
    else:
        link = tour / _first_pano(data)["image_path"]
        link.unlink()
        link.symlink_to(secret)
    (tour / "zind_data.json").write_text(json.dumps(data))
    out = tmp_path / "out"
    assert main(["import", "zind", str(tour), "--out", str(out)]) == 2
    line = _one_error(capsys)
    assert "zind_data.json: merger/floor_01/complete_room_01/partial_room_01/pano_01/image_path: " in line, line
    assert "the tour folder" in line
    assert not out.exists() or not any(out.iterdir())


def test_zind_max_width(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    tour, data = _tour(tmp_path)
    (tour / "zind_data.json").write_text(json.dumps(data))
    out = tmp_path / "out"
    assert main(["import", "zind", str(tour), "--out", str(out), "--max-width", "64"]) == 0, capsys.readouterr().err
    (scene_dir,) = [p for p in out.iterdir() if (p / "scene.json").is_file()]
    scene = read_scene(scene_dir)
    for p in scene.panoramas:
        assert p.image.shape == (32, 64, 3) and p.layout.height == 32
        src = scene.metadata["image_sources"][p.id]
        assert (src["width"], src["height"], src["resized_to"]) == (128, 64, [64, 32])
