"""Seam-correct sampling of equirectangular images and feature maps.

``grid_sample`` treats the left and right image borders as edges; on a
panorama they are the same meridian. Sampling here wraps longitude: the
image is padded circularly by one (bilinear, nearest) or two (bicubic)
columns and the horizontal coordinate is taken modulo the width, so a sample
at ``u = 0.1`` blends columns ``W - 1`` and ``0`` exactly as one at
``u = 10.1`` blends columns 9 and 10. Rows are clamped at the poles.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

from .checks import check_equirect_size, check_floating, check_shape

__all__ = ["sample_equirect", "pad_equirect", "sample_padded_equirect", "circular_pad_width", "resize_equirect"]

_PAD = {"bilinear": 1, "nearest": 1, "bicubic": 2}


def circular_pad_width(x: torch.Tensor, pad: int) -> torch.Tensor:
    """Pad ``(B, C, H, W)`` circularly along the width by ``pad`` columns each side -> ``(B, C, H, W + 2 pad)``.

    The padding that convolutions over panoramas need so the seam is not an edge.
    """
    check_shape(x, ["B", "C", "H", "W"], "x")
    if pad < 0 or pad > x.shape[-1]:
        raise ValueError(f"pad: must be in [0, W={x.shape[-1]}], got {pad}")
    if pad == 0:
        return x
    return torch.cat([x[..., -pad:], x, x[..., :pad]], dim=-1)


def sample_equirect(image: torch.Tensor, grid: torch.Tensor, mode: str = "bilinear") -> torch.Tensor:
    """Sample an equirectangular image at normalised coordinates, wrapping across the seam.

    Args:
        image: panorama or feature map ``(B, C, H, W)`` with ``W = 2H``.
        grid: normalised coordinates ``(B, Ho, Wo, 2)`` as ``(x, y)`` in the
            ``align_corners=False`` convention (``x = 2u/W - 1``); any ``x`` is
            wrapped into ``[-1, 1)``.
        mode: ``"bilinear"``, ``"nearest"`` or ``"bicubic"``.

    Returns:
        samples ``(B, C, Ho, Wo)``; differentiable with respect to ``image``
        and ``grid`` (bilinear, bicubic).
    """
    check_shape(image, ["B", "C", "H", "W"], "image")
    check_equirect_size(image.shape[-2], image.shape[-1], "image")
    check_shape(grid, [image.shape[0], "Ho", "Wo", 2], "grid")
    check_floating(image, "image")
    if mode not in _PAD:
        raise ValueError(f"mode: expected one of {sorted(_PAD)}, got {mode!r}")
    if grid.dtype != image.dtype:
        raise ValueError(f"grid: dtype {grid.dtype} differs from image dtype {image.dtype}")
    return sample_padded_equirect(pad_equirect(image, mode), grid, mode)


def pad_equirect(image: torch.Tensor, mode: str = "bilinear") -> torch.Tensor:
    """Pad ``(B, C, H, W)`` (``W = 2H``) once for many :func:`sample_padded_equirect` calls -> ``(B, C, H, W + 2p)``.

    ``p`` is the columns ``mode`` reads beyond the seam: 1 (bilinear, nearest) or 2 (bicubic).
    """
    check_shape(image, ["B", "C", "H", "W"], "image")
    check_equirect_size(image.shape[-2], image.shape[-1], "image")
    if mode not in _PAD:
        raise ValueError(f"mode: expected one of {sorted(_PAD)}, got {mode!r}")
    return circular_pad_width(image, _PAD[mode])


def sample_padded_equirect(padded: torch.Tensor, grid: torch.Tensor, mode: str = "bilinear") -> torch.Tensor:
    """:func:`sample_equirect` from an image padded by :func:`pad_equirect` with the same ``mode``.

    Args:
        padded: ``(B, C, H, W + 2p)`` from :func:`pad_equirect`, ``W = 2H``.
        grid: normalised coordinates ``(B, Ho, Wo, 2)`` of the unpadded image, as in :func:`sample_equirect`.
        mode: ``"bilinear"``, ``"nearest"`` or ``"bicubic"``.

    Returns:
        samples ``(B, C, Ho, Wo)``, equal to ``sample_equirect(image, grid, mode)``.
    """
    check_shape(padded, ["B", "C", "H", "Wp"], "padded")
    check_floating(padded, "padded")
    if mode not in _PAD:
        raise ValueError(f"mode: expected one of {sorted(_PAD)}, got {mode!r}")
    pad = _PAD[mode]
    width = padded.shape[-1] - 2 * pad
    check_equirect_size(padded.shape[-2], width, "padded image (unpadded width)")
    check_shape(grid, [padded.shape[0], "Ho", "Wo", 2], "grid")
    if grid.dtype != padded.dtype:
        raise ValueError(f"grid: dtype {grid.dtype} differs from image dtype {padded.dtype}")
    u = torch.remainder((grid[..., 0] + 1.0) * (0.5 * width), width)
    x = (u + pad) * (2.0 / (width + 2 * pad)) - 1.0
    wrapped = torch.stack([x, grid[..., 1]], dim=-1)
    return F.grid_sample(padded, wrapped, mode=mode, padding_mode="border", align_corners=False)


def resize_equirect(image: torch.Tensor, height: int) -> torch.Tensor:
    """Resize equirectangular images ``(B, C, H, W)`` (``W = 2H``) to ``(B, C, height, 2 height)``.

    The one resize of the package (every reconstruction method and the data module use it):
    area averaging when both sides shrink by whole factors, else bilinear (``align_corners=False``)
    with anti-aliasing when shrinking. A float result is not clamped; callers holding images in
    ``[0, 1]`` may clamp.

    Args:
        image: ``(B, C, H, W)`` floating tensor.
        height: the target height (the width is ``2 height``), ``>= 1``.

    Returns:
        ``(B, C, height, 2 height)``, same dtype and device; ``image`` itself when the size matches.
    """
    check_shape(image, ["B", "C", "H", "W"], "image")
    check_equirect_size(image.shape[-2], image.shape[-1], "image")
    if not image.is_floating_point():
        raise ValueError(f"image: expected a floating dtype, got {image.dtype}")
    height = int(height)
    if height < 1:
        raise ValueError(f"height: expected a positive integer, got {height}")
    h, w = int(image.shape[-2]), int(image.shape[-1])
    H, W = height, 2 * height
    if (h, w) == (H, W):
        return image
    if h % H == 0 and w % W == 0:
        return F.interpolate(image, size=(H, W), mode="area")
    return F.interpolate(image, size=(H, W), mode="bilinear", align_corners=False, antialias=H < h)
