"""Tests of :mod:`layoutmvs.io.images`, the one panorama reader: colour modes, EXIF orientation, size
limits checked on the header, truncated and hostile files, downscaling at import, and fuzzing.

Every image is made with Pillow in a temporary folder.
"""

from __future__ import annotations

import io
import os
import struct
import tempfile
import time
import tracemalloc
import zlib
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from PIL import Image, ImageFile, ImageOps

from layoutmvs.formats.folder import read_scene
from layoutmvs.importers.write import import_poses
from layoutmvs.io import images
from layoutmvs.io.images import (
    MAX_HEIGHT,
    MAX_SOURCE_WIDTH,
    MAX_WIDTH,
    MIN_HEIGHT,
    MIN_WIDTH,
    check_max_width,
    image_header,
    import_rgb_panorama,
    read_map_pixels,
    read_rgb_panorama,
    resolve_inside,
)
from layoutmvs.io.resize import resize_image

H, W = 32, 64


def _reference(h: int = H, w: int = W) -> np.ndarray:
    """A blocky RGB test card (few colours, so a palette holds it exactly) with a distinct corner."""
    yy, xx = np.mgrid[0:h, 0:w]
    img = np.zeros((h, w, 3), np.uint8)
    img[..., 0] = (xx * 8 // w) * 32
    img[..., 1] = (yy * 4 // h) * 64
    img[..., 2] = np.where((xx // 8 + yy // 8) % 2, 200, 40)
    img[: h // 4, : w // 8] = (255, 0, 0)  # top-left marker
    return img


def _grey(rgb: np.ndarray) -> np.ndarray:
    return np.asarray(Image.fromarray(rgb).convert("L"))


def _save(im: Image.Image, path: Path, **kw: object) -> Path:
    im.save(path, **kw)
    return path


def _chunk(kind: bytes, data: bytes) -> bytes:
    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)


def _png_header_only(path: Path, width: int, height: int) -> Path:
    """A PNG whose IHDR claims ``width x height`` and that holds no pixel data (tests/test_safety.py)."""
    ihdr = struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0)
    path.write_bytes(b"\x89PNG\r\n\x1a\n" + _chunk(b"IHDR", ihdr) + _chunk(b"IEND", b""))
    return path


# ---------------------------------------------------------------------------------------------- constants


def test_constants() -> None:
    assert (MIN_WIDTH, MIN_HEIGHT, MAX_WIDTH, MAX_HEIGHT) == (64, 32, 8192, 4096)
    assert MAX_SOURCE_WIDTH == 2 * MAX_WIDTH
    assert check_max_width(1024) == 1024
    for bad in (1023, 32, 8194, 16384, True, "8192"):
        with pytest.raises(ValueError, match="--max-width"):
            check_max_width(bad)  # type: ignore[arg-type]


# ---------------------------------------------------------------------------------------------- colour modes


def _file_for_mode(mode: str, path_stem: Path) -> tuple[Path, np.ndarray, int]:
    """A file whose image opens in ``mode``, the RGB it must read as, and the tolerance (grey levels)."""
    ref = _reference()
    grey = _grey(ref)
    rgb = Image.fromarray(ref)
    if mode == "RGB":
        return _save(rgb, path_stem.with_suffix(".png")), ref, 0
    if mode == "RGBA":
        a = np.dstack([ref, np.full((H, W), 7, np.uint8)])  # nearly transparent: alpha is dropped, not composited
        return _save(Image.fromarray(a, "RGBA"), path_stem.with_suffix(".png")), ref, 0
    if mode == "L":
        return _save(Image.fromarray(grey), path_stem.with_suffix(".png")), np.dstack([grey] * 3), 0
    if mode == "LA":
        im = Image.fromarray(np.dstack([grey, np.zeros_like(grey)]), "LA")
        return _save(im, path_stem.with_suffix(".png")), np.dstack([grey] * 3), 0
    if mode == "1":
        bw = (grey > 100).astype(np.uint8) * 255
        return _save(Image.fromarray(bw).convert("1"), path_stem.with_suffix(".png")), np.dstack([bw] * 3), 0
    if mode == "P":
        return _save(rgb.quantize(64, dither=Image.Dither.NONE), path_stem.with_suffix(".png")), ref, 0
    if mode == "PA":
        p = rgb.quantize(64, dither=Image.Dither.NONE).convert("PA")
        return _save(p, path_stem.with_suffix(".tif")), ref, 0
    if mode == "CMYK":
        return _save(rgb.convert("CMYK"), path_stem.with_suffix(".tif")), ref, 0
    if mode == "CMYK-JPEG":
        return _save(rgb.convert("CMYK"), path_stem.with_suffix(".jpg"), quality=95), ref, 40
    if mode == "YCbCr":
        return _save(rgb.convert("YCbCr"), path_stem.with_suffix(".tif")), ref, 3
    if mode == "LAB":
        return _save(rgb.convert("LAB"), path_stem.with_suffix(".tif")), ref, 40
    if mode == "I;16":  # 16-bit grey, full range: scaled to 8 bits, never clipped at 255
        v = grey.astype(np.uint16) * 257 + 100
        return _save(Image.fromarray(v), path_stem.with_suffix(".png")), np.dstack([grey] * 3), 1
    if mode == "I":
        v = grey.astype(np.int32) * 257
        return _save(Image.fromarray(v, "I"), path_stem.with_suffix(".tif")), np.dstack([grey] * 3), 0
    if mode == "F":
        v = grey.astype(np.float32) / 255.0
        return _save(Image.fromarray(v, "F"), path_stem.with_suffix(".tif")), np.dstack([grey] * 3), 1
    if mode == "RGB-JPEG":
        return _save(rgb, path_stem.with_suffix(".jpg"), quality=95), ref, 40
    if mode == "L-JPEG":
        return _save(Image.fromarray(grey), path_stem.with_suffix(".jpg"), quality=95), np.dstack([grey] * 3), 40
    raise AssertionError(mode)


MODES = ["RGB", "RGBA", "L", "LA", "1", "P", "PA", "CMYK", "CMYK-JPEG", "YCbCr", "LAB", "I;16", "I", "F"]
MODES += ["RGB-JPEG", "L-JPEG"]


@pytest.mark.parametrize("mode", MODES)
def test_every_mode_reads_as_rgb(tmp_path: Path, mode: str) -> None:
    path, want, tol = _file_for_mode(mode, tmp_path / "pano")
    with Image.open(path) as im:
        stored_mode = im.mode
        own = np.asarray(im.convert("RGB"))
    assert stored_mode == mode.split("-")[0] or (mode == "I;16" and stored_mode.startswith("I;16"))
    got = read_rgb_panorama(path)
    assert got.shape == (H, W, 3) and got.dtype == np.uint8 and got.flags.c_contiguous
    diff = np.abs(got.astype(int) - want.astype(int))
    if tol == 0:
        np.testing.assert_array_equal(got, want)
    elif mode.endswith("JPEG"):  # lossy (its 8x8 blocks blur the test card's edges): the mean is what counts
        assert diff.mean() < 10, diff.mean()
    else:
        assert diff.max() <= tol, diff.max()
    if mode in ("CMYK", "CMYK-JPEG", "YCbCr", "LAB", "P", "PA", "RGBA", "RGB-JPEG", "L-JPEG"):
        np.testing.assert_array_equal(got, own)  # Pillow's own conversion of the same file
    if mode.startswith("CMYK"):  # not inverted (scikit-image read the K-less channels of an Adobe CMYK JPEG)
        inverted = np.abs(got.astype(int) - (255 - want.astype(int))).mean()
        assert inverted > 60 and diff.mean() < 10


def test_sixteen_bit_grey_is_scaled_not_clipped(tmp_path: Path) -> None:
    v = np.tile(np.array([0, 128, 257, 32896, 65535, 65280, 1000, 40000], np.uint16), (H, W // 8))
    path = _save(Image.fromarray(v), tmp_path / "g16.png")
    got = read_rgb_panorama(path)[0, :8, 0]
    assert got.tolist() == [0, 0, 1, 128, 255, 254, 4, 156]  # round(v / 257)


def test_float_grey_reads_as_unit_range(tmp_path: Path) -> None:
    v = np.tile(np.array([0.0, 0.5, 1.0, 2.0, -1.0, np.nan, 0.25, 0.75], np.float32), (H, W // 8))
    got = read_rgb_panorama(_save(Image.fromarray(v, "F"), tmp_path / "f.tif"))[0, :8, 0]
    assert got.tolist() == [0, 128, 255, 255, 0, 0, 64, 191]


@pytest.mark.parametrize("mode", ["La", "RGBa", "HSV", "RGBX"])
def test_in_memory_modes(mode: str) -> None:
    """Modes no file of ours holds still convert (Pillow's conversion, alpha un-premultiplied and dropped)."""
    ref = Image.fromarray(_reference())
    im = ref.convert("LA").convert("La") if mode == "La" else ref.convert("RGBA").convert(mode)
    out = images._to_l_or_rgb(im, "x")
    assert out.mode in ("L", "RGB")
    want = np.asarray(ref.convert("L") if mode == "La" else ref)
    assert np.abs(np.asarray(out).astype(int) - want.astype(int)).max() <= 8


# ---------------------------------------------------------------------------------------------- EXIF orientation


# EXIF orientation -> how the stored pixels relate to the displayed ones (stored = displayed.transpose(...))
_T = Image.Transpose
_STORE = {
    2: _T.FLIP_LEFT_RIGHT,
    3: _T.ROTATE_180,
    4: _T.FLIP_TOP_BOTTOM,
    5: _T.TRANSPOSE,
    6: _T.ROTATE_90,
    7: _T.TRANSVERSE,
    8: _T.ROTATE_270,
}


def _exif(orientation: int) -> bytes:
    exif = Image.Exif()
    exif[0x0112] = orientation
    return exif.tobytes()


@pytest.mark.parametrize("orientation", [3, 6, 8, 2, 4, 5, 7])
@pytest.mark.parametrize("fmt", ["png", "jpg"])
def test_exif_orientation_is_applied(tmp_path: Path, orientation: int, fmt: str) -> None:
    shown = _reference()
    stored = Image.fromarray(shown).transpose(_STORE[orientation])  # 6 / 8: stored upright 1:2
    kw = {"quality": 95} if fmt == "jpg" else {}
    path = _save(stored, tmp_path / f"o{orientation}.{fmt}", exif=_exif(orientation), **kw)
    header = image_header(path)
    assert header.orientation == orientation and (header.width, header.height) == stored.size
    got = read_rgb_panorama(path)
    assert got.shape == (H, W, 3)  # the transposed form is 2:1
    with Image.open(path) as im:
        np.testing.assert_array_equal(got, np.asarray(ImageOps.exif_transpose(im).convert("RGB")))
    if fmt == "png":
        np.testing.assert_array_equal(got, shown)
    marker = np.abs(got[1 : H // 4 - 1, 1 : W // 8 - 1].astype(int) - [255, 0, 0]).max(axis=-1)
    assert (marker < 40).mean() > 0.8  # the red marker is top-left, where the displayed image has it
    img, source = import_rgb_panorama(path)
    assert (source.width, source.height, source.resized_to) == (W, H, None)
    np.testing.assert_array_equal(img, got)


@pytest.mark.parametrize("orientation", [6, 8, 3])
def test_exif_orientation_with_downscaling(tmp_path: Path, orientation: int) -> None:
    """Resized in the stored frame, then turned: the same as turning first and resizing (within a level)."""
    shown = np.repeat(np.repeat(_reference(), 4, axis=0), 4, axis=1)  # 256 x 128
    stored = Image.fromarray(shown).transpose(_STORE[orientation])
    path = _save(stored, tmp_path / "o.png", exif=_exif(orientation))
    got, source = import_rgb_panorama(path, max_width=64)
    assert got.shape == (32, 64, 3) and (source.width, source.height, source.resized_to) == (256, 128, (64, 32))
    assert np.abs(got.astype(int) - resize_image(shown, 32).astype(int)).max() <= 1


def test_exif_orientation_that_makes_it_not_2_to_1(tmp_path: Path) -> None:
    path = _save(Image.fromarray(_reference()), tmp_path / "o6.png", exif=_exif(6))
    with pytest.raises(ValueError, match=r"o6\.png: an equirectangular panorama must be 2:1, got 32x64"):
        read_rgb_panorama(path)


def test_exif_chunk_after_the_pixels(tmp_path: Path) -> None:
    """A PNG whose eXIf chunk follows IDAT: the orientation is only known after decoding, and still applied."""
    shown = _reference()
    buf = io.BytesIO()
    Image.fromarray(shown).transpose(_STORE[6]).save(buf, format="PNG")
    data = buf.getvalue()
    iend = data.rindex(b"IEND") - 4
    path = tmp_path / "late.png"
    tiff = _exif(6).removeprefix(b"Exif\x00\x00")  # a PNG eXIf chunk holds the bare TIFF structure
    path.write_bytes(data[:iend] + _chunk(b"eXIf", tiff) + data[iend:])
    assert image_header(path).orientation is None
    np.testing.assert_array_equal(read_rgb_panorama(path), shown)


# ---------------------------------------------------------------------------------------------- bad files


@pytest.mark.parametrize("fmt", ["png", "jpg"])
def test_truncated_files_are_refused_naming_the_file(tmp_path: Path, fmt: str, monkeypatch) -> None:
    rng = np.random.default_rng(0)
    good = _save(Image.fromarray(rng.integers(0, 255, (64, 128, 3), dtype=np.uint8)), tmp_path / f"good.{fmt}")
    data = good.read_bytes()
    bad = tmp_path / f"cut.{fmt}"
    bad.write_bytes(data[: len(data) // 2])
    with pytest.raises(ValueError, match=rf"cut\.{fmt}: the panorama image is truncated or corrupt") as info:
        read_rgb_panorama(bad)
    assert "truncated" in str(info.value) and "\n" not in str(info.value)
    monkeypatch.setattr(ImageFile, "LOAD_TRUNCATED_IMAGES", True)  # someone turned Pillow's padding on
    with pytest.raises(ValueError, match="truncated"):
        import_rgb_panorama(bad)
    assert ImageFile.LOAD_TRUNCATED_IMAGES is False


def test_bomb_header_is_refused_quickly_without_allocating(tmp_path: Path) -> None:
    path = _png_header_only(tmp_path / "bomb.png", 100000, 50000)
    for reader in (read_rgb_panorama, import_rgb_panorama, image_header):
        tracemalloc.start()
        t0 = time.perf_counter()
        with pytest.raises(ValueError, match=r"bomb\.png: ") as info:
            reader(path)
        elapsed = time.perf_counter() - t0
        peak = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
        assert elapsed < 2.0 and peak < 16 * 2**20, (reader, elapsed, peak)
        assert "\n" not in str(info.value)


@pytest.mark.parametrize(
    ("size", "reader", "match"),
    [
        ((17000, 8500), import_rgb_panorama, r"17000x8500, larger than the 16384x8192"),
        ((9000, 4500), read_rgb_panorama, r"9000x4500, larger than the 8192x4096 .*--max-width"),
        ((8200, 8200), read_rgb_panorama, r"8200x8200, larger than the 8192x4096"),
    ],
)
def test_large_headers_are_refused_before_decoding(tmp_path: Path, size, reader, match: str) -> None:
    path = _png_header_only(tmp_path / "big.png", *size)
    t0 = time.perf_counter()
    with pytest.raises(ValueError, match=match):
        reader(path)
    assert time.perf_counter() - t0 < 1.0


@pytest.mark.parametrize(
    ("size", "match"),
    [((63, 32), "63x32, smaller than the 64x32"), ((2, 1), "2x1, smaller than the 64x32"), ((64, 31), "64x31, small")],
)
def test_tiny_images_are_refused(tmp_path: Path, size: tuple[int, int], match: str) -> None:
    path = _save(Image.new("RGB", size, (1, 2, 3)), tmp_path / "tiny.png")
    for reader in (read_rgb_panorama, import_rgb_panorama):
        with pytest.raises(ValueError, match=rf"tiny\.png: image is {match}"):
            reader(path)
    assert read_rgb_panorama(_save(Image.new("RGB", (64, 32)), tmp_path / "ok.png")).shape == (32, 64, 3)


def test_not_an_image_and_missing(tmp_path: Path) -> None:
    path = tmp_path / "notes.jpg"
    path.write_bytes(b"these are my notes, not a panorama\n" * 10)
    with pytest.raises(ValueError, match=r"notes\.jpg: not an image this tool reads \(JPEG, PNG") as info:
        read_rgb_panorama(path)
    assert "\n" not in str(info.value)
    with pytest.raises(FileNotFoundError, match="gone.png"):
        read_rgb_panorama(tmp_path / "gone.png")
    with pytest.raises(FileNotFoundError):
        read_rgb_panorama(tmp_path)  # a folder
    jpeg = _save(Image.fromarray(_reference()), tmp_path / "a.jpg")
    with pytest.raises(ValueError, match="not an image this tool reads"):
        read_rgb_panorama(jpeg, formats=("PNG",))  # a scene folder's rgb/<id>.png must be a PNG


def test_map_pixels(tmp_path: Path) -> None:
    depth = (np.arange(8 * 16, dtype=np.uint16).reshape(8, 16) * 500).astype(np.uint16)
    path = _save(Image.fromarray(depth), tmp_path / "d.png")
    np.testing.assert_array_equal(read_map_pixels(path, "depth image", ("I;16", "I")), depth)
    with pytest.raises(ValueError, match="expected a depth image of mode"):
        read_map_pixels(_save(Image.new("RGB", (16, 8)), tmp_path / "rgb.png"), "depth image", ("I;16",))
    with pytest.raises(ValueError, match="larger than the 16384x8192"):
        read_map_pixels(_png_header_only(tmp_path / "b.png", 100000, 100), "map", ("RGB",))


# ---------------------------------------------------------------------------------------------- paths


def test_resolve_inside(tmp_path: Path) -> None:
    root = tmp_path / "panos"
    (root / "sub").mkdir(parents=True)
    (tmp_path / "secret").mkdir()
    (tmp_path / "secret" / "x.png").write_bytes(b"x")
    assert resolve_inside(root, "sub/a.png", "e", "PANOS_DIR") == (root / "sub" / "a.png").resolve()
    (root / "inner.png").symlink_to(root / "sub" / "a.png")  # a link that stays inside is fine
    assert resolve_inside(root, "inner.png", "e", "PANOS_DIR") == (root / "sub" / "a.png").resolve()
    (root / "out.png").symlink_to(tmp_path / "secret" / "x.png")
    (root / "outdir").symlink_to(tmp_path / "secret")
    for name, match in [
        ("../secret/x.png", "holds '..'"),
        ("sub/../../secret/x.png", "holds '..'"),
        (str(tmp_path / "secret" / "x.png"), "absolute path"),
        ("C:/secret/x.png", "absolute path"),
        ("sub\\x.png", "backslash"),
        ("out.png", "outside PANOS_DIR .*symbolic link"),
        ("outdir/x.png", "outside PANOS_DIR"),
    ]:
        with pytest.raises(ValueError, match=rf"^entry 3: .*{match}"):
            resolve_inside(root, name, "entry 3", "PANOS_DIR")


# ---------------------------------------------------------------------------------------------- downscaling


def _capture(tmp_path: Path, size: tuple[int, int], name: str = "a.jpg", flat: bool = False) -> tuple[Path, Path]:
    """PANOS_DIR with one panorama (gradients, or ``flat`` grey with a red corner: fast to encode) and a pose file."""
    w, h = size
    panos = tmp_path / "panos"
    panos.mkdir(exist_ok=True)
    if flat:
        img = np.full((h, w, 3), 90, np.uint8)
        img[: h // 8, : w // 8] = (255, 0, 0)
    else:
        x = np.linspace(0, 255, w, dtype=np.float32)[None, :]
        y = np.linspace(0, 255, h, dtype=np.float32)[:, None]
        img = np.empty((h, w, 3), np.uint8)
        img[..., 0], img[..., 1] = x.astype(np.uint8), y.astype(np.uint8)
        img[..., 2] = ((x + y) % 256).astype(np.uint8)
    Image.fromarray(img).save(panos / name, quality=90)
    poses = tmp_path / "poses.csv"
    poses.write_text(f"image,x,y,z,yaw_deg\n{name},0,0,1.5,0\n")
    return panos, poses


def test_a_9000_panorama_is_imported_at_8192(tmp_path: Path) -> None:
    panos, poses = _capture(tmp_path, (9000, 4500), flat=True)
    scene = read_scene(import_poses(panos, poses, tmp_path / "scene"), load_images=False)
    with Image.open(tmp_path / "scene" / "rgb" / "a.png") as im:
        assert im.size == (8192, 4096)
        assert np.abs(np.asarray(im.getpixel((10, 10)), int) - [255, 0, 0]).max() < 8
    assert scene.metadata["image_sources"] == {
        "a": {"path": str(panos / "a.jpg"), "width": 9000, "height": 4500, "resized_to": [8192, 4096]}
    }


@pytest.mark.parametrize("name", ["a.png", "a.jpg"])
def test_max_width_downscales(tmp_path: Path, name: str) -> None:
    panos, poses = _capture(tmp_path, (2048, 1024), name)
    scene = read_scene(import_poses(panos, poses, tmp_path / "scene", max_width=1024))
    assert scene.panoramas[0].image.shape == (512, 1024, 3)
    assert scene.metadata["image_sources"]["a"]["resized_to"] == [1024, 512]
    # the package's resize (box average for a whole factor): within a grey level of a PNG; a JPEG is
    # decoded by libjpeg at half scale (its DCT scaling), close on average
    with Image.open(panos / name) as im:
        full = np.asarray(im.convert("RGB"))
    diff = np.abs(scene.panoramas[0].image.astype(int) - resize_image(full, 512).astype(int))
    assert diff.max() <= 1 if name.endswith(".png") else diff.mean() < 1.5
    # not wider than max_width: kept as is
    scene = read_scene(import_poses(panos, poses, tmp_path / "kept", max_width=4096))
    assert scene.panoramas[0].image.shape == (1024, 2048, 3)
    assert scene.metadata["image_sources"]["a"]["resized_to"] is None


@pytest.mark.parametrize("strip", [1 << 22, 5000])
@pytest.mark.parametrize(("h", "height"), [(768, 512), (600, 256), (512, 256)])
def test_downscale_matches_resize_equirect(tmp_path: Path, h: int, height: int, strip: int, monkeypatch) -> None:
    """Pillow's 8-bit filters here vs resize_equirect's (area for whole factors, else anti-aliased bilinear),
    in one piece or in strips of rows (``strip`` output pixels at a time)."""
    monkeypatch.setattr(images, "_STRIP_PIXELS", strip)
    rng = np.random.default_rng(1)
    img = (rng.integers(0, 255, (h, 2 * h, 3)) * 0.3 + np.linspace(0, 170, 2 * h)[None, :, None]).astype(np.uint8)
    path = _save(Image.fromarray(img), tmp_path / "p.png")
    got, source = import_rgb_panorama(path, max_width=2 * height)
    assert source.resized_to == (2 * height, height)
    assert np.abs(got.astype(int) - resize_image(img, height).astype(int)).max() <= 1


def test_jpeg_draft_for_a_large_factor(tmp_path: Path) -> None:
    """A JPEG 4 times wider than max_width is decoded by libjpeg at 1/4 scale (no full-size decode)."""
    panos, _ = _capture(tmp_path, (4096, 2048))
    got, source = import_rgb_panorama(panos / "a.jpg", max_width=1024)
    assert got.shape == (512, 1024, 3) and (source.width, source.height) == (4096, 2048)
    with Image.open(panos / "a.jpg") as im:
        ref = resize_image(np.asarray(im.convert("RGB")), 512)
    assert np.abs(got.astype(int) - ref.astype(int)).mean() < 2


# ---------------------------------------------------------------------------------------------- fuzzing

# As tests/test_fuzz.py: derandomized, no example database; HYPOTHESIS_PROFILE=long: 300 random examples.
_LONG = os.environ.get("HYPOTHESIS_PROFILE", "") == "long"
FUZZ = settings(
    max_examples=300 if _LONG else 60,
    deadline=None,
    derandomize=not _LONG,
    database=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)


def _seed(fmt: str) -> bytes:
    buf = io.BytesIO()
    img = Image.fromarray(np.random.default_rng(2).integers(0, 255, (32, 64, 3), dtype=np.uint8))
    img.save(buf, format=fmt, **({"quality": 80} if fmt == "JPEG" else {}))
    return buf.getvalue()


SEEDS = {fmt: _seed(fmt) for fmt in ("PNG", "JPEG", "TIFF", "WEBP", "BMP", "GIF")}


def _read_bytes(data: bytes) -> None:
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "fuzz.img"
        path.write_bytes(data)
        for reader in (read_rgb_panorama, lambda p: import_rgb_panorama(p, max_width=64)[0]):
            try:
                out = reader(path)
            except (ValueError, FileNotFoundError) as e:
                assert str(e).startswith(str(path)) or "not found" in str(e), str(e)
                assert "\n" not in str(e)
                continue
            assert isinstance(out, np.ndarray) and out.dtype == np.uint8
            assert out.ndim == 3 and out.shape[2] == 3 and out.shape[1] == 2 * out.shape[0]


@FUZZ
@given(st.binary(max_size=2048))
def test_fuzz_random_bytes(data: bytes) -> None:
    _read_bytes(data)


@st.composite
def _mutated(draw: st.DrawFn) -> bytes:
    """A valid 64 x 32 file (PNG and JPEG first: hypothesis shrinks towards them) with 1-6 byte edits."""
    data = bytearray(SEEDS[draw(st.sampled_from(list(SEEDS)))])
    for _ in range(draw(st.integers(1, 6))):
        kind = draw(st.sampled_from(["flip", "set", "cut", "insert", "delete"]))
        i = draw(st.integers(0, max(0, len(data) - 1)))
        if kind == "flip" and data:
            data[i] ^= 1 << draw(st.integers(0, 7))
        elif kind == "set" and data:
            data[i] = draw(st.integers(0, 255))
        elif kind == "cut":
            data = data[:i]
        elif kind == "insert":
            data[i:i] = draw(st.binary(min_size=1, max_size=16))
        elif kind == "delete":
            del data[i : i + draw(st.integers(1, 64))]
    return bytes(data)


@settings(FUZZ, max_examples=max(FUZZ.max_examples, 150))
@given(_mutated())
def test_fuzz_mutated_png_and_jpeg(data: bytes) -> None:
    _read_bytes(data)


@FUZZ
@given(st.integers(0, 0xFFFFFFFF), st.integers(0, 0xFFFFFFFF))
def test_fuzz_png_header_sizes(width: int, height: int) -> None:
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "h.png"
        ihdr = struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0)
        path.write_bytes(b"\x89PNG\r\n\x1a\n" + _chunk(b"IHDR", ihdr) + _chunk(b"IEND", b""))
        with pytest.raises(ValueError, match=r"h\.png: "):
            read_rgb_panorama(path)
