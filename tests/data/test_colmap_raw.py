"""A bad COLMAP model is refused before pycolmap reads it (:mod:`layoutmvs.importers.colmap_check`), text and binary.

Every case: ``layoutmvs import colmap`` exits 2 with one line naming the model's file and the record, and
writes nothing. Models are the tours of ``test_colmap`` (text written from known poses, binary converted by
pycolmap), then damaged by hand: quaternions of zero or non-unit norm (images, frames, rig sensors), an image
on an undefined camera, counts that do not fit the file, negative camera sizes, a translation out of range.
"""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np
import pytest
from test_colmap import Tour, refused, to_binary, write_equirect_text, write_rig_model

from layoutmvs.importers import colmap as colmap_mod

pycolmap = pytest.importorskip("pycolmap", reason="the 'colmap' extra (pycolmap) is not installed")


@pytest.fixture
def setup(tmp_path: Path):
    tour = Tour(11, n=3)
    panos = tour.images(tmp_path / "panos")
    out = tmp_path / "scene"

    def run(model: Path) -> list[str]:
        return ["import", "colmap", str(model), "--images", str(panos), "--out", str(out)]

    return tour, run, out


def _edit_image_line(model: Path, image_id: int, fields: dict[int, str]) -> Path:
    """Set tokens of image ``image_id``'s first line in ``model/images.txt`` (token index -> text)."""
    lines = (model / "images.txt").read_text().split("\n")
    for k, line in enumerate(lines):
        tok = line.split()
        if tok and not line.startswith("#") and tok[0] == str(image_id) and len(tok) >= 10:
            for i, v in fields.items():
                tok[i] = v
            lines[k] = " ".join(tok)
            break
    (model / "images.txt").write_text("\n".join(lines))
    return model


def _binary_image_offset(path: Path, image_id: int) -> int:
    """The byte offset of image ``image_id``'s record in ``images.bin``."""
    data = path.read_bytes()
    (n,) = struct.unpack_from("<Q", data, 0)
    pos = 8
    for _ in range(n):
        if struct.unpack_from("<I", data, pos)[0] == image_id:
            return pos
        end = data.index(b"\0", pos + 64)
        (npts,) = struct.unpack_from("<Q", data, end + 1)
        pos = end + 9 + 24 * npts
    raise AssertionError(image_id)


@pytest.mark.parametrize("quat", [["0", "0", "0", "0"], ["2", "0", "0", "0"], ["1.00001", "0", "0", "0"]])
def test_a_non_unit_quaternion_of_an_image_is_refused_text_and_binary(setup, tmp_path: Path, capsys, quat) -> None:
    tour, run, out = setup
    text = _edit_image_line(write_equirect_text(tour, tmp_path / "t"), 2, dict(enumerate(quat, 1)))
    refused(capsys, run(text), out, "images.txt: image 2 'pano_01.png': the rotation quaternion")
    binary = to_binary(text, tmp_path / "b")
    refused(capsys, run(binary), out, "images.bin: image 2 'pano_01.png': the rotation quaternion")
    assert "not 1 (within 1e-06)" in _last_error(capsys, run(binary))


def _last_error(capsys, args: list[str]) -> str:
    from layoutmvs.cli.main import main

    assert main(args) == 2
    return capsys.readouterr().err


def test_a_unit_quaternion_within_the_tolerance_is_read(setup, tmp_path: Path, capsys) -> None:
    from layoutmvs.cli.main import main

    tour, run, out = setup
    model = write_equirect_text(tour, tmp_path / "t")
    tok = next(ln.split() for ln in (model / "images.txt").read_text().split("\n") if ln.startswith("1 "))
    q = np.array([float(t) for t in tok[1:5]]) * (1 + 1e-8)
    _edit_image_line(model, 1, {i + 1: repr(float(v)) for i, v in enumerate(q)})
    assert main(run(model)) == 0 and out.is_dir()


@pytest.mark.parametrize("fmt", ["txt", "bin"])
def test_a_zero_quaternion_of_a_frame_or_a_rig_sensor_is_refused(setup, tmp_path: Path, capsys, fmt) -> None:
    tour, run, out = setup
    text = write_rig_model(tour, tmp_path / "rig", (0.0,), "txt")
    lines = (text / "frames.txt").read_text().split("\n")
    k = next(i for i, ln in enumerate(lines) if ln.startswith("2 "))
    tok = lines[k].split()
    tok[2:6] = ["0", "0", "0", "0"]
    lines[k] = " ".join(tok)
    if fmt == "txt":
        (text / "frames.txt").write_text("\n".join(lines))
        model = text
    else:  # frame 2's rig_from_world zeroed in frames.bin (frame: id, rig id, 7 doubles, n, n data ids)
        model = to_binary(text, tmp_path / "rig_bin")
        data = bytearray((model / "frames.bin").read_bytes())
        (n,) = struct.unpack_from("<I", data, 8 + 64)
        struct.pack_into("<4d", data, 8 + 68 + 16 * n + 8, 0.0, 0.0, 0.0, 0.0)
        (model / "frames.bin").write_bytes(bytes(data))
    refused(capsys, run(model), out, f"frames.{fmt}: frame 2: the rotation quaternion (0, 0, 0, 0) has norm 0")
    # a rig sensor's sensor_from_rig
    rig = write_rig_model(tour, tmp_path / "rig2", (0.0,), "txt")
    tok = (rig / "rigs.txt").read_text().split("\n")
    k = next(i for i, ln in enumerate(tok) if ln.startswith("1 "))
    parts = tok[k].split()
    parts[7:11] = ["0", "0", "0", "0"]  # CAMERA 2 1 <qw qx qy qz ...>
    tok[k] = " ".join(parts)
    (rig / "rigs.txt").write_text("\n".join(tok))
    if fmt == "txt":
        refused(capsys, run(rig), out, "rigs.txt: rig 1: sensor 2: the rotation quaternion (0, 0, 0, 0)")


@pytest.mark.parametrize("fmt", ["txt", "bin"])
def test_an_image_on_an_undefined_camera_is_refused(setup, tmp_path: Path, capsys, fmt) -> None:
    tour, run, out = setup
    text = _edit_image_line(write_equirect_text(tour, tmp_path / "t"), 3, {8: "2"})
    if fmt == "bin":  # pycolmap cannot write such a model: write it right, then point image 3 at camera 9
        good = write_equirect_text(tour, tmp_path / "good")
        model = to_binary(good, tmp_path / "b")
        path = model / "images.bin"
        data = bytearray(path.read_bytes())
        struct.pack_into("<I", data, _binary_image_offset(path, 3) + 60, 9)
        path.write_bytes(bytes(data))
        refused(capsys, run(model), out, "images.bin: image 3 'pano_02.png': camera 9 is not defined in cameras.bin")
    else:
        refused(capsys, run(text), out, "images.txt: image 3 'pano_02.png': camera 2 is not defined in cameras.txt")
        # a cameras.txt whose only camera is 7
        cams = (text / "cameras.txt").read_text().replace("\n1 EQUIRECTANGULAR", "\n7 EQUIRECTANGULAR")
        (text / "cameras.txt").write_text(cams)
        refused(capsys, run(text), out, "images.txt: image 1 'pano_00.png': camera 1 is not defined in cameras.txt")


def test_binary_counts_that_do_not_fit_the_file_are_refused(setup, tmp_path: Path, capsys) -> None:
    tour, run, out = setup
    model = to_binary(write_equirect_text(tour, tmp_path / "t"), tmp_path / "b")
    images = model / "images.bin"
    good = images.read_bytes()
    images.write_bytes(struct.pack("<Q", 2**62) + good[8:])
    refused(capsys, run(model), out, f"images.bin: claims {2**62} images but holds only")
    data = bytearray(good)
    end = data.index(b"\0", _binary_image_offset(images, 2) + 64)
    struct.pack_into("<Q", data, end + 1, 2**60)  # num_points2D of image 2
    images.write_bytes(bytes(data))
    refused(capsys, run(model), out, f"images.bin: image 2 'pano_01.png': claims {2**60} 2D points")
    images.write_bytes(good[:-5])
    refused(capsys, run(model), out, "images.bin: truncated")
    images.write_bytes(good)
    cameras = model / "cameras.bin"
    cams = cameras.read_bytes()
    cameras.write_bytes(struct.pack("<Q", 2**40) + cams[8:])
    refused(capsys, run(model), out, f"cameras.bin: claims {2**40} cameras")
    cameras.write_bytes(cams + b"\0")
    refused(capsys, run(model), out, "cameras.bin: 1 byte(s) after the last record")


@pytest.mark.parametrize("fmt", ["txt", "bin"])
def test_a_negative_camera_size_is_printed_as_written(setup, tmp_path: Path, capsys, fmt) -> None:
    tour, run, out = setup
    text = write_equirect_text(tour, tmp_path / "t")
    if fmt == "txt":
        (text / "cameras.txt").write_text((text / "cameras.txt").read_text().replace(" 64 32 64 32", " -64 32 64 32"))
        refused(capsys, run(text), out, "cameras.txt: camera 1: the camera size -64x32 is not positive")
    else:
        model = to_binary(text, tmp_path / "b")
        data = bytearray((model / "cameras.bin").read_bytes())
        struct.pack_into("<q", data, 8 + 16, -32)  # height
        (model / "cameras.bin").write_bytes(bytes(data))
        refused(capsys, run(model), out, "cameras.bin: camera 1: the camera size 64x-32 is not positive")


def test_a_translation_out_of_range_names_the_colmap_image(setup, tmp_path: Path, capsys) -> None:
    tour, run, out = setup
    model = _edit_image_line(write_equirect_text(tour, tmp_path / "t"), 2, {5: "3e9"})
    assert main_err(capsys, run(model)).count("\n") == 1
    refused(capsys, run(model), out, "images.txt: image 2 'pano_01.png': the camera's position")
    assert "scene.json" not in main_err(capsys, run(model))


def main_err(capsys, args: list[str]) -> str:
    return _last_error(capsys, args)


@pytest.mark.parametrize("exc", [IndexError("vector::_M_range_check"), MemoryError(), RuntimeError("bad")])
def test_whatever_pycolmap_raises_is_bad_input_naming_the_model(setup, tmp_path, capsys, monkeypatch, exc) -> None:
    tour, run, out = setup
    model = write_equirect_text(tour, tmp_path / "t")

    class Broken:
        frames = None

        def __init__(self, path: str) -> None:
            raise exc

    fake = type("pycolmap", (), {"Reconstruction": Broken, "CameraModelId": pycolmap.CameraModelId})
    fake.Camera = pycolmap.Camera
    monkeypatch.setattr(colmap_mod, "_pycolmap", lambda: fake)
    refused(capsys, run(model), out, f"{model}: not a readable COLMAP model")
