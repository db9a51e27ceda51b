"""Reading an RGB panorama of any common format (PNG, JPEG) with errors that name the file."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

__all__ = ["read_rgb_panorama"]


def read_rgb_panorama(path: str | os.PathLike[str], what: str = "panorama image") -> np.ndarray:
    """Decode an equirectangular RGB image.

    Args:
        path: the file (any format scikit-image reads).
        what: a few words for the error messages, e.g. ``"ZInD panorama image"``.

    Returns:
        ``(H, W, 3)`` uint8 with ``W = 2H``; grey images are repeated to 3 channels, alpha is dropped.

    Raises:
        FileNotFoundError: no such file.
        ValueError: not an 8-bit RGB / grey image, or not 2:1.
    """
    from skimage import io

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{what} not found: {path}")
    img = np.asarray(io.imread(str(path)))
    if img.ndim == 2:
        img = np.repeat(img[..., None], 3, axis=-1)
    if img.ndim != 3 or img.shape[2] not in (3, 4):
        raise ValueError(f"{path}: expected an RGB image, got shape {img.shape}")
    img = img[..., :3]
    if img.dtype != np.uint8:
        raise ValueError(f"{path}: expected 8-bit RGB, got dtype {img.dtype}")
    if img.shape[1] != 2 * img.shape[0]:
        raise ValueError(f"{path}: an equirectangular panorama must be 2:1, got {img.shape[1]}x{img.shape[0]}")
    return img
