"""Resizing panoramas and per-pixel maps of the data module and the methods (equirectangular, W = 2H).

RGB goes through :func:`~layoutmvs.geometry.sampling.resize_equirect` (the one resize of the package);
label maps are resized nearest-neighbour; range maps nearest-neighbour or by a minimum that keeps
unknown (0) pixels unknown.
"""

from __future__ import annotations

from typing import cast

import numpy as np
import torch

from layoutmvs.geometry import resize_equirect

__all__ = ["resize_image", "resize_nearest", "resize_range"]


def resize_image(image: np.ndarray, height: int) -> np.ndarray:
    """Resize an equirectangular RGB image with anti-aliasing (see the module docstring).

    Args:
        image: ``(h, w, 3)`` uint8 (or float in [0, 1]) with ``w = 2h``.
        height: target height ``H``; the width is ``2H``.

    Returns:
        ``(H, 2H, 3)`` uint8.
    """
    img = np.asarray(image)
    if img.ndim != 3 or img.shape[2] != 3:
        raise ValueError(f"image: expected shape (h, w, 3), got {img.shape}")
    if img.dtype == np.uint8:
        x = torch.tensor(img).permute(2, 0, 1)[None].float()  # a copy: the input may be read-only
    else:
        x = torch.tensor(img, dtype=torch.float32).permute(2, 0, 1)[None] * 255.0
    y = resize_equirect(x, int(height))
    out = y[0].permute(1, 2, 0).round_().clamp_(0, 255).to(torch.uint8).numpy()
    return np.ascontiguousarray(out)


def _nearest_index(n_in: int, n_out: int) -> np.ndarray:
    """Source index under each target pixel centre: ``floor((i + 0.5) * n_in / n_out)``."""
    return np.minimum(((np.arange(n_out) + 0.5) * n_in / n_out).astype(np.int64), n_in - 1)


def resize_nearest(array: np.ndarray, height: int) -> np.ndarray:
    """Nearest-neighbour resize of a ``(h, w)`` map (class ids, element ids) to ``(H, 2H)``, dtype kept."""
    a = np.asarray(array)
    if a.ndim != 2:
        raise ValueError(f"map: expected shape (h, w), got {a.shape}")
    rows = _nearest_index(a.shape[0], height)
    cols = _nearest_index(a.shape[1], 2 * height)
    return np.ascontiguousarray(a[rows[:, None], cols[None, :]])


def resize_range(array: np.ndarray, height: int, mode: str = "nearest") -> np.ndarray:
    """Resize a ``(h, w)`` range map (m, 0 = unknown) to ``(H, 2H)`` float32 without averaging.

    Args:
        array: the range map.
        height: target height ``H``.
        mode: ``"nearest"`` or ``"min"`` (minimum of the valid values per block for whole
            downscale factors, nearest otherwise).
    """
    a = np.asarray(array, dtype=np.float32)
    if a.ndim != 2:
        raise ValueError(f"range map: expected shape (h, w), got {a.shape}")
    if mode not in ("nearest", "min"):
        raise ValueError(f"range_resize: expected 'nearest' or 'min', got {mode!r}")
    h, w = a.shape
    H, W = height, 2 * height
    if mode == "min" and h % H == 0 and w % W == 0 and (h, w) != (H, W):
        fh, fw = h // H, w // W
        blocks = np.where(a > 0, a, np.inf).reshape(H, fh, W, fw)
        out = blocks.min(axis=(1, 3))
        out[~np.isfinite(out)] = 0.0
        return cast(np.ndarray, out.astype(np.float32))
    return resize_nearest(a, height).astype(np.float32)


# ------------------------------------------------------------------------------------ scene access
