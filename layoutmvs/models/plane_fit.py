r"""The "PF" step of the MVSNet + PF baseline: a robust plane of fixed orientation per layout element.

A pixel-level MVS (MVSNet on a sphere sweep) gives a range ``r_p`` per pixel; the 2D layout gives
each element's plane orientation ``n_j`` and its pixels ``P_j``. Every pixel ``p`` of element ``j``
seeing the plane in front (``n_j . b_p > eps``) votes for the plane distance

.. math:: d_p = r_p \, (n_j \cdot b_p),

and the element's distance is a robust (weighted) estimate of those votes, which tolerates pixels
that see furniture or have a wrong range:

1. start from the mode of the weighted histogram of ``log d_p`` (``bins`` bins spanning each
   element's own votes), i.e. the centre of the most popular bin;
2. ``iters`` times: inliers are the votes with ``|d_p - d| <= tol d``, and ``d`` becomes their
   weighted mean.

Everything is vectorised over the batch, the elements and the pixels (``scatter_add`` / ``scatter_reduce``).
Shapes: ``B`` batch, ``E`` elements, ``h x w`` (``w = 2h``) the range map.
"""

from __future__ import annotations

import torch

from layoutmvs.geometry import bearing_grid, element_normal_map
from layoutmvs.geometry.checks import check_equirect_size, check_shape, check_unit

__all__ = ["plane_fit_elements"]


def _scatter_sum(values: torch.Tensor, index: torch.Tensor, size: int) -> torch.Tensor:
    """Sum ``values (B, N)`` into ``size`` slots by ``index (B, N)`` -> ``(B, size)``."""
    return values.new_zeros(values.shape[0], size).scatter_add_(1, index, values)


def plane_fit_elements(
    pixel_range: torch.Tensor,
    element_normals: torch.Tensor,
    element_index: torch.Tensor,
    pixel_weight: torch.Tensor | None = None,
    tol: float = 0.05,
    iters: int = 3,
    bins: int = 64,
    min_pixels: int = 10,
    eps: float = 1e-6,
) -> dict[str, torch.Tensor]:
    """Fit one plane distance per element to per-pixel ranges, the element normals held fixed.

    Args:
        pixel_range: ``(B, h, w)`` range per pixel (m; ``<= 0`` or non-finite: no vote), ``w = 2h``.
        element_normals: ``(B, E, 3)`` unit normals of the elements (reference frame).
        element_index: ``(B, h, w)`` integers, the element of each pixel (-1 none).
        pixel_weight: optional ``(B, h, w)`` non-negative vote weights (e.g. a confidence); default 1.
        tol: relative inlier tolerance ``|d_p - d| <= tol d``.
        iters: re-weighting iterations after the histogram start.
        bins: histogram bins (in ``log d``) per element for the start.
        min_pixels: least number of votes (pixels with a positive weight and a valid vote) of a
            fitted element.
        eps: a pixel votes only where ``n_j . b_p > eps``.

    Returns:
        dict with ``distance (B, E)`` (m; NaN for elements with fewer than ``min_pixels`` votes),
        ``inlier_fraction (B, E)`` (inlier weight over vote weight at the last iteration, 0 without
        votes) and ``measured (B, E)`` bool (enough votes). Same dtype as ``pixel_range``.
    """
    check_shape(pixel_range, ["B", "h", "w"], "pixel_range")
    B, h, w = pixel_range.shape
    check_equirect_size(h, w, "pixel_range")
    if not torch.is_floating_point(pixel_range):
        raise TypeError(f"pixel_range: expected a floating-point tensor, got {pixel_range.dtype}")
    check_shape(element_normals, [B, "E", 3], "element_normals")
    check_unit(element_normals, "element_normals")
    E = element_normals.shape[1]
    check_shape(element_index, [B, h, w], "element_index")
    if torch.is_floating_point(element_index) or element_index.dtype == torch.bool:
        raise TypeError(f"element_index: expected an integer tensor, got {element_index.dtype}")
    if pixel_weight is not None:
        check_shape(pixel_weight, [B, h, w], "pixel_weight")
    if not tol > 0:
        raise ValueError(f"tol: must be positive, got {tol}")
    if int(bins) < 1:
        raise ValueError(f"bins: must be a positive integer, got {bins}")
    if int(iters) < 0:
        raise ValueError(f"iters: must be >= 0, got {iters}")

    dtype, device = pixel_range.dtype, pixel_range.device
    index = element_index.to(device).long()
    normals, in_elem = element_normal_map(element_normals.to(dtype), index)  # (B, 3, h, w)
    bearings = bearing_grid(h, w, device=device, dtype=dtype)
    cos = (normals * bearings).sum(1)  # (B, h, w)
    rng = torch.nan_to_num(pixel_range, nan=0.0, posinf=0.0, neginf=0.0)
    weight = torch.ones_like(rng) if pixel_weight is None else torch.nan_to_num(pixel_weight.to(dtype)).clamp_min(0.0)
    vote = in_elem & (cos > eps) & (rng > 0) & (weight > 0)
    d = torch.where(vote, rng * cos, torch.ones_like(rng)).reshape(B, -1)  # (B, N)
    wv = torch.where(vote, weight, torch.zeros_like(weight)).reshape(B, -1)
    idx = torch.where(vote, index, torch.zeros_like(index)).reshape(B, -1)
    count = _scatter_sum(vote.reshape(B, -1).to(dtype), idx, E)

    # 1. start: mode of the weighted histogram of log d, bins spanning each element's votes
    logd = d.log()
    big = torch.finfo(dtype).max
    lo = torch.full((B, E), big, dtype=dtype, device=device)
    hi = torch.full((B, E), -big, dtype=dtype, device=device)
    lo = lo.scatter_reduce(1, idx, torch.where(wv > 0, logd, torch.full_like(logd, big)), "amin")
    hi = hi.scatter_reduce(1, idx, torch.where(wv > 0, logd, torch.full_like(logd, -big)), "amax")
    has = count > 0
    lo = torch.where(has, lo, torch.zeros_like(lo))
    width = torch.where(has, (hi - lo).clamp_min(eps), torch.ones_like(lo)) / int(bins)
    k = ((logd - lo.gather(1, idx)) / width.gather(1, idx)).floor().long().clamp(0, int(bins) - 1)
    hist = _scatter_sum(wv, idx * int(bins) + k, E * int(bins)).reshape(B, E, int(bins))
    mode = hist.argmax(-1).to(dtype)
    dist = (lo + (mode + 0.5) * width).exp()

    # 2. iterate: inliers within tol, weighted mean of the inliers
    frac = torch.zeros_like(dist)
    total = _scatter_sum(wv, idx, E)
    for _ in range(int(iters)):
        ref = dist.gather(1, idx)
        inlier = (d - ref).abs() <= tol * ref
        wi = torch.where(inlier, wv, torch.zeros_like(wv))
        sw = _scatter_sum(wi, idx, E)
        sd = _scatter_sum(wi * d, idx, E)
        dist = torch.where(sw > 0, sd / sw.clamp_min(torch.finfo(dtype).tiny), dist)
    ref = dist.gather(1, idx)
    wi = torch.where((d - ref).abs() <= tol * ref, wv, torch.zeros_like(wv))
    frac = torch.where(total > 0, _scatter_sum(wi, idx, E) / total.clamp_min(torch.finfo(dtype).tiny), frac)

    measured = count >= max(int(min_pixels), 1)
    dist = torch.where(measured, dist, torch.full_like(dist, float("nan")))
    frac = torch.where(measured, frac, torch.zeros_like(frac))
    return {"distance": dist, "inlier_fraction": frac, "measured": measured}
