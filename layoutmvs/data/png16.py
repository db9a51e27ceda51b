"""PNG files of the project: deterministic writing, and range maps as uint16 millimetres.

Range maps (``depth/``, ``layout_depth/`` of a scene folder, ``views/<id>.layout_depth.png`` of a
reconstruction) are stored as uint16 millimetres: rounded, clipped to 65535 (65.535 m); values
``<= 0`` or not finite are stored as 0 (unknown), and 0 reads back as 0.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
from PIL import Image

__all__ = ["PNG_COMPRESS_LEVEL", "metres_to_mm", "mm_to_metres", "write_png", "read_range_png"]

#: zlib level of every PNG the project writes (fixed, so the bytes are deterministic).
PNG_COMPRESS_LEVEL = 6


def metres_to_mm(depth: np.ndarray) -> np.ndarray:
    """``(H, W)`` metres -> uint16 millimetres (see the module docstring); tensors are accepted."""
    if hasattr(depth, "detach"):
        depth = depth.detach().cpu().numpy()
    d = np.asarray(depth, dtype=np.float64)
    good = np.isfinite(d) & (d > 0)
    mm = np.where(good, np.clip(np.rint(np.where(good, d, 0.0) * 1000.0), 0, 65535), 0)
    return mm.astype(np.uint16)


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
