"""The corner columns of a network's corner signal (step 1 of :mod:`~layoutmvs.layout.postprocess`): greedy
non-maximum suppression on the circle, and each peak's sub-column offset."""

from __future__ import annotations

from typing import cast

import numpy as np

__all__ = ["find_corner_peaks", "subcolumn_offsets"]


def find_corner_peaks(
    corner: np.ndarray,
    nms_radius: int | None = None,
    threshold: float = 0.05,
    min_corners: int = 4,
    max_corners: int = 20,
) -> np.ndarray:
    """Corner columns: local maxima of ``corner`` with greedy non-maximum suppression on the circle.

    A column is a local maximum when no column within ``nms_radius`` (wrapping around) is larger; local maxima
    are visited strongest first and each kept one suppresses the ``nms_radius`` columns on either side (so a
    plateau or a tie gives one peak, and a peak near ``u = 0`` suppresses one near ``u = W``).

    Args:
        corner: ``(Wc,)`` corner probabilities (any finite values).
        nms_radius: suppression radius in columns; default ``max(1, round(0.025 * Wc))``
            (HorizonNet's ``r = 0.05`` window of the image width).
        threshold: peaks must be ``> threshold``...
        min_corners: ...unless fewer than this many pass: then the strongest ``min_corners`` kept local maxima
            are taken, completed if need be by the strongest other columns that survive the suppression.
        max_corners: at most this many (the strongest).

    Returns:
        ``(K,)`` int64 column indices, ascending. Ties are broken by the lower index.
    """
    corner = np.asarray(corner, dtype=np.float64)
    wc = corner.shape[0]
    r = max(1, round(0.025 * wc)) if nms_radius is None else int(nms_radius)
    offsets = np.arange(-r, r + 1)
    window_max = corner[(np.arange(wc)[:, None] + offsets[None, :]) % wc].max(axis=1)
    is_max = corner >= window_max
    by_score = np.argsort(-corner, kind="stable")
    visit = np.concatenate([by_score[is_max[by_score]], by_score[~is_max[by_score]]])
    suppressed = np.zeros(wc, dtype=bool)
    keep: list[int] = []
    for j in visit:
        if suppressed[j]:
            continue
        keep.append(int(j))
        suppressed[(j + offsets) % wc] = True
        if suppressed.all():
            break
    kept = np.asarray(keep, dtype=np.int64)
    n_pass = int(((corner[kept] > threshold) & is_max[kept]).sum())
    n = min(max(n_pass, min(min_corners, len(kept))), max_corners)
    return np.sort(kept[:n])


def subcolumn_offsets(corner: np.ndarray, peaks: np.ndarray) -> np.ndarray:
    """``(K,)`` offsets in ``[-0.5, 0.5]`` columns from a parabola through each peak and its neighbours."""
    wc = corner.shape[0]
    if wc < 3:
        return np.zeros(len(peaks))
    y0 = corner[peaks]
    ym = corner[(peaks - 1) % wc]
    yp = corner[(peaks + 1) % wc]
    den = ym - 2.0 * y0 + yp
    ok = den < -1e-12
    with np.errstate(all="ignore"):
        off = np.where(ok, 0.5 * (ym - yp) / np.where(ok, den, -1.0), 0.0)
    return cast(np.ndarray, np.clip(np.nan_to_num(off, nan=0.0, posinf=0.0, neginf=0.0), -0.5, 0.5))


# --------------------------------------------------------------------------------------------------------------
# pixels <-> floor plane (camera height 1)
