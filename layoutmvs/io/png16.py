"""PNG files of the project: deterministic writing, and range maps as uint16 millimetres.

Range maps (``depth/``, ``layout_depth/`` of a scene folder, ``views/<id>.layout_depth.png`` of a
reconstruction) are stored as uint16 millimetres: rounded, clipped to 65535 (65.535 m); values
``<= 0`` or not finite are stored as 0 (unknown), and 0 reads back as 0.
"""

from __future__ import annotations

import os
import warnings
from pathlib import Path

import numpy as np
from PIL import Image

from layoutmvs.errors import SceneFormatError

__all__ = [
    "PNG_COMPRESS_LEVEL",
    "MAX_PANORAMA_WIDTH",
    "metres_to_mm",
    "mm_to_metres",
    "write_png",
    "png_size",
    "read_png",
    "read_range_png",
]

#: zlib level of every PNG the project writes (fixed, so the bytes are deterministic). 1, not Pillow's default
#: 6: a 1024 x 512 photograph encodes in 26 ms instead of 80 (5 % larger), a layout range map in 9 ms instead
#: of 26 (its few KiB half as large again), and flat-coloured plots no larger (docs/benchmarks.md, issue 34).
PNG_COMPRESS_LEVEL = 1
#: The widest panorama read (width; height ``width / 2``): larger images are refused before decoding.
MAX_PANORAMA_WIDTH = 8192
MAX_PANORAMA_PIXELS = MAX_PANORAMA_WIDTH * MAX_PANORAMA_WIDTH // 2


def metres_to_mm(depth: np.ndarray) -> np.ndarray:
    """``(H, W)`` metres -> uint16 millimetres (see the module docstring); tensors are accepted."""
    if hasattr(depth, "detach"):
        depth = depth.detach().cpu().numpy()
    d = np.asarray(depth)
    out = np.zeros(d.shape, dtype=np.uint16)
    rows = max(1, (1 << 20) // max(1, d.shape[-1])) if d.ndim >= 1 else 1
    for r0 in range(0, max(1, d.shape[0] if d.ndim else 1), rows):  # blocks of rows: bounded temporaries
        block = np.asarray(d[r0 : r0 + rows] if d.ndim else d, dtype=np.float64)
        good = np.isfinite(block) & (block > 0)
        mm = np.where(good, np.clip(np.rint(np.where(good, block, 0.0) * 1000.0), 0, 65535), 0)
        if d.ndim:
            out[r0 : r0 + rows] = mm
        else:
            out[...] = mm
    return out


def mm_to_metres(mm: np.ndarray, dtype: type = np.float32) -> np.ndarray:
    """uint16 millimetres -> metres (``dtype``), 0 stays 0."""
    if dtype == np.float32:
        return (mm.astype(np.float32) / np.float32(1000.0)).astype(np.float32)
    return mm.astype(np.float64) / 1000.0


def write_png(path: str | os.PathLike[str], arr: np.ndarray) -> None:
    """Write a uint8 ``(H, W)`` / ``(H, W, 3)`` or uint16 ``(H, W)`` array as a PNG, byte-deterministically."""
    arr = np.asarray(arr)
    if arr.dtype != np.uint16:
        arr = arr.astype(np.uint8, copy=False)
    im = Image.fromarray(np.ascontiguousarray(arr))
    with open(path, "wb") as f:
        im.save(f, format="PNG", compress_level=PNG_COMPRESS_LEVEL, optimize=False)


def read_range_png(path: str | os.PathLike[str], name: str, shape: tuple[int, int] | None = None) -> np.ndarray:
    """A uint16 millimetre PNG as ``(H, W)`` float64 metres (0 = unknown), checked against ``shape``.

    Raises:
        FileNotFoundError: no such file (naming ``name``).
        ValueError: not a single-channel 16-bit PNG, or not of ``shape``.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{name}: file not found")
    try:
        with Image.open(path) as im:
            if im.format != "PNG":
                raise ValueError(f"{name}: not a PNG file (format {im.format})")
            if im.mode not in ("I;16", "I;16B", "I;16L", "I"):
                raise ValueError(f"{name}: expected a 16-bit greyscale PNG (range in mm), got mode {im.mode}")
            im.load()
            arr = np.asarray(im)
    except (OSError, Image.DecompressionBombError) as e:
        raise ValueError(f"{name}: cannot read the image ({e})") from None
    if arr.ndim != 2 or arr.min(initial=0) < 0 or arr.max(initial=0) > 65535:
        raise ValueError(f"{name}: expected a single-channel 16-bit PNG (millimetres), got {arr.dtype} {arr.shape}")
    if shape is not None and arr.shape != tuple(shape):
        raise ValueError(f"{name}: is {arr.shape[1]}x{arr.shape[0]} but the panorama is {shape[1]}x{shape[0]}")
    return mm_to_metres(arr.astype(np.uint16), np.float64)


def check_pixels(name: str, w: int, h: int) -> None:
    if w * h > MAX_PANORAMA_PIXELS:
        raise SceneFormatError(
            f"{name}: image is {w}x{h}, larger than the {MAX_PANORAMA_WIDTH}x{MAX_PANORAMA_WIDTH // 2} "
            "this tool reads; downscale it first"
        )


def png_size(path: Path, name: str) -> tuple[int, int]:
    """``(H, W)`` from the PNG header (nothing decoded)."""
    try:
        with warnings.catch_warnings():  # the size is checked here, against MAX_PANORAMA_WIDTH
            warnings.simplefilter("ignore", Image.DecompressionBombWarning)
            im = Image.open(path)
        with im:
            if im.format != "PNG":
                raise SceneFormatError(f"{name}: not a PNG file (format {im.format})")
            w, h = im.size
            check_pixels(name, w, h)
    except FileNotFoundError:
        raise SceneFormatError(f"{name}: file not found") from None
    except (OSError, Image.DecompressionBombError) as e:
        raise SceneFormatError(f"{name}: cannot read the image ({e})") from None
    return int(h), int(w)


def read_png(path: Path, name: str, kind: str) -> np.ndarray:
    """Decode a PNG: ``kind`` "rgb" -> (H, W, 3) uint8, "semantic" -> (H, W) uint8, else (H, W) uint16."""
    try:
        with Image.open(path) as im:
            if im.format != "PNG":
                raise SceneFormatError(f"{name}: not a PNG file (format {im.format})")
            check_pixels(name, *im.size)
            im.load()
            mode = im.mode
            if kind == "rgb":
                if mode not in ("RGB", "RGBA", "L", "LA", "P", "PA", "1"):
                    raise SceneFormatError(f"{name}: expected an 8-bit RGB/grey image, got mode {mode}")
                arr = np.asarray(im if mode == "RGB" else im.convert("RGB"), dtype=np.uint8)
            elif kind == "semantic":
                if mode not in ("L", "P"):
                    raise SceneFormatError(
                        f"{name}: expected an 8-bit single-channel image of class ids, got mode {mode}"
                    )
                arr = np.asarray(im, dtype=np.uint8)
            else:
                if mode not in ("I;16", "I;16B", "I;16L", "I"):
                    raise SceneFormatError(f"{name}: expected a 16-bit greyscale PNG (range in mm), got mode {mode}")
                raw = np.asarray(im)
                if raw.min(initial=0) < 0 or raw.max(initial=0) > 65535:
                    raise SceneFormatError(f"{name}: values outside the uint16 range")
                arr = raw.astype(np.uint16)
    except FileNotFoundError:
        raise SceneFormatError(f"{name}: file not found") from None
    except (OSError, Image.DecompressionBombError) as e:
        raise SceneFormatError(f"{name}: cannot read the image ({e})") from None
    return np.ascontiguousarray(arr)
