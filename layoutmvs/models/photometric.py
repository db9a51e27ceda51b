"""Training-free photometric layout MVS: the layout cost volume on image patches, no learned weights.

:func:`photometric_element_distances` scores every layout element's plane hypotheses by the NCC of grey-level
patches (a coarse pass on blurred images, a fine pass on the sharp ones) and marks which elements its curves
measure; its settings are :class:`~layoutmvs.models.photometric_config.PhotometricConfig` (re-exported here).
See docs/design.md, "The photometric method".
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

from layoutmvs.geometry.checks import check_equirect_size, check_se3, check_shape, check_unit
from layoutmvs.geometry.sampling import resize_equirect

from .hypotheses import depth_hypotheses, element_scale_hypotheses, scale_hypotheses
from .ncc import (
    GreyWarper,
    check_window,
    element_sum,
    gaussian_blur,
    ncc_gray,
    patch_all,
    patch_pure,
    patch_stats,
)
from .photometric_config import PhotometricConfig
from .scale_rule import consistent_elements, scale_inferred_elements

__all__ = [
    "AUTO_DOWNSAMPLE_ROWS",
    "PhotometricConfig",
    "coarse_factor",
    "photometric_element_distances",
    "weighted_rows",
]


def _element_curves(
    ref: torch.Tensor,
    src: torch.Tensor,
    T_src_ref: torch.Tensor,
    normals: torch.Tensor,
    index: torch.Tensor,
    hypotheses: torch.Tensor,
    weight: torch.Tensor,
    window: int,
    chunk_size: int,
    ncc_eps: float,
    truncation: float | None = None,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Weighted per-element cost sums over the hypotheses.

    The images are turned into grey levels before warping (bilinear sampling and the masking are
    linear, so this equals :func:`ncc_cost`'s mean over the warped colour channels, to rounding).

    Args:
        ref: ``(B, C, h, w)``; src: ``(B, K, C, h, w)``.
        hypotheses: ``(B, D)`` shared or ``(B, E, D)`` per element.
        weight: ``(B, h, w)`` pixel weights (0 outside any element).

    Returns:
        ``(num, den)``, each ``(B, E, D)``: sum of ``w_p cost_p`` and of ``w_p`` over the element's
        pixels with at least one valid source.
    """
    check_window(window)
    B, E = normals.shape[:2]
    D = hypotheses.shape[-1]
    band = weighted_rows(weight, window)
    if band is None:  # no pixel has weight: every sum is 0
        zeros = weight.new_zeros(B, E, D)
        return zeros, zeros.clone()
    lo, hi = band
    r = ref.mean(1, keepdim=True)  # (B, 1, h, w)
    mr, vr = patch_stats(r, window)  # on the whole image, then the band's rows: the same values
    r, mr, vr = r[..., lo:hi, :], mr[..., lo:hi, :], vr[..., lo:hi, :]
    weight = weight[:, lo:hi]
    warp = GreyWarper(src.mean(2, keepdim=True), normals, index, T_src_ref, rows=band)
    index = warp.index
    patch_pix_ok = patch_all(warp.pix_ok, window)
    nums, dens = [], []
    # where the validity is the pixel mask's (warp.sample's None), a pixel has a valid source for every
    # hypothesis exactly where its patch is in the mask: its weight and the weights' sums are made once
    w_mask = weight * patch_pix_ok.to(weight.dtype)  # (all true where every pixel is in the mask)
    den_mask: torch.Tensor | None = None
    for start in range(0, D, chunk_size):
        warped, valid = warp.sample(hypotheses[..., start : start + chunk_size])
        cost, count = ncc_gray(r, mr, vr, warped, valid, window, ncc_eps, warp.pix_ok, patch_pix_ok)
        if truncation is not None:
            cost = cost.clamp_max(truncation)
        if valid is None:
            if den_mask is None:
                den_mask = element_sum(w_mask[:, None], index, E)  # (B, E, 1)
            nums.append(element_sum(w_mask[:, None] * cost, index, E))
            dens.append(den_mask.expand(-1, -1, cost.shape[1]))
            continue
        w = weight[:, None] * (count > 0).to(weight.dtype)
        nums.append(element_sum(w * cost, index, E))
        dens.append(element_sum(w, index, E))
    return torch.cat(nums, -1), torch.cat(dens, -1)


def weighted_rows(weight: torch.Tensor, window: int) -> tuple[int, int] | None:
    """The rows ``(lo, hi)`` of pixel weights ``(B, h, w)`` that the cost sums need: from ``window // 2`` rows
    above the first row with a positive weight to as many below the last (clipped to the map); ``None``
    when no pixel has weight.

    Exact: a pixel's cost reads its patch's rows only, and the rows within ``window // 2`` of the band's
    edge (whose patches the band cuts, padded as at the map's edge) have no weight. So the nadir cap and
    textureless ceilings are not swept.
    """
    h = weight.shape[-2]
    rows = (weight > 0).reshape(-1, h, weight.shape[-1]).any(-1).any(0).nonzero()
    if rows.numel() == 0:
        return None
    rad = int(window) // 2
    return max(int(rows[0, 0]) - rad, 0), min(int(rows[-1, 0]) + 1 + rad, h)


def _subbin(curve: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Argmin ``(…,)`` long and fractional index ``(…,)`` of curves ``(…, D)`` (parabola through 3 bins)."""
    D = curve.shape[-1]
    a = curve.argmin(-1)
    if D < 3:
        return a, a.to(curve.dtype)
    inner = a.clamp(1, D - 2)
    c0 = curve.gather(-1, inner[..., None])[..., 0]
    cm = curve.gather(-1, (inner - 1)[..., None])[..., 0]
    cp = curve.gather(-1, (inner + 1)[..., None])[..., 0]
    den = cm - 2.0 * c0 + cp
    delta = torch.where(den > 0, 0.5 * (cm - cp) / den.clamp_min(1e-12), torch.zeros_like(den)).clamp(-0.5, 0.5)
    at_edge = (a == 0) | (a == D - 1)
    frac = a.to(curve.dtype) + torch.where(at_edge, torch.zeros_like(delta), delta)
    return a, frac


def _index_value(hyps: torch.Tensor, frac: torch.Tensor, inverse: bool) -> torch.Tensor:
    """Hypothesis value at a fractional index: ``hyps (…, D)``, ``frac (…)`` -> ``(…)``.

    Linear interpolation between neighbouring bins, in ``1 / d`` when ``inverse`` (the domain where
    such hypotheses are evenly spaced); ``frac`` is clamped to ``[0, D - 1]``.
    """
    D = hyps.shape[-1]
    g = 1.0 / hyps if inverse else hyps
    f = frac.clamp(0.0, D - 1.0)
    i0 = f.floor().long().clamp(0, max(D - 2, 0))
    t = (f - i0.to(f.dtype))[..., None]
    g0 = g.gather(-1, i0[..., None])
    g1 = g.gather(-1, (i0 + 1).clamp_max(D - 1)[..., None])
    v = (g0 * (1.0 - t) + g1 * t)[..., 0]
    return 1.0 / v if inverse else v


def _curve_quality(
    curve: torch.Tensor, margin: float, eps: float
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """Contrast, uniqueness and the gap to the best competing minimum of curves ``(B, E, D)``.

    A competing minimum is a local minimum more than 2 bins from the argmin that is separated from
    it by a ridge (some bin between them above ``min + margin * contrast``).

    Returns:
        ``(argmin (B, E) long, contrast (B, E), unique (B, E) bool, gap (B, E) in [0, 1])``: ``gap``
        is (best competing minimum - min) / contrast, clamped, 1 without a competitor.
    """
    D = curve.shape[-1]
    a = curve.argmin(-1)
    cmin = curve.min(-1).values
    contrast = curve.median(-1).values - cmin
    pad = torch.full_like(curve[..., :1], float("inf"))
    left = torch.cat([pad, curve[..., :-1]], -1)
    right = torch.cat([curve[..., 1:], pad], -1)
    local_min = (curve <= left) & (curve <= right)
    thr = (cmin + margin * contrast)[..., None]
    above = (curve > thr).to(torch.int64)
    csum = above.cumsum(-1)  # inclusive count of ridge bins up to i
    i = torch.arange(D, device=curve.device)
    ca = csum.gather(-1, a[..., None])  # (B, E, 1)
    above_a = above.gather(-1, a[..., None])
    # ridge bins strictly between i and a: for i > a, csum[i-1] - csum[a]; for i < a, csum[a-1] - csum[i]
    prev = torch.cat([torch.zeros_like(csum[..., :1]), csum[..., :-1]], -1)  # csum[i - 1]
    between_right = prev - ca
    between_left = (ca - above_a) - csum
    ridge = torch.where(i > a[..., None], between_right, between_left) > 0
    far = (i - a[..., None]).abs() > 2
    competitor = local_min & far & ridge
    best = torch.where(competitor, curve, torch.full_like(curve, float("inf"))).min(-1).values
    gap = ((best - cmin) / contrast.clamp_min(eps)).clamp(0.0, 1.0)
    gap = torch.where(torch.isfinite(best), gap, torch.ones_like(gap))
    unique = ~(competitor & (curve <= thr)).any(-1)
    return a, contrast, unique, gap


@torch.no_grad()
def photometric_element_distances(
    ref_image: torch.Tensor,
    src_images: torch.Tensor,
    T_src_ref: torch.Tensor,
    element_normals: torch.Tensor,
    element_index: torch.Tensor,
    unit_distances: torch.Tensor,
    element_valid: torch.Tensor,
    pixel_weight: torch.Tensor | None = None,
    config: PhotometricConfig | None = None,
) -> dict[str, torch.Tensor]:
    """Per-element plane distances from photo-consistency alone (see the module docstring).

    Args:
        ref_image: reference panorama ``(B, 3, H, W)``, float in ``[0, 1]``.
        src_images: source panoramas ``(B, K, 3, H, W)``.
        T_src_ref: ``(B, K, 4, 4)`` reference-to-source transforms.
        element_normals: ``(B, E, 3)`` unit normals (reference frame) of the layout elements
            (:func:`~layoutmvs.layout.elements.batch_elements`).
        element_index: ``(B, h, w)`` element of each pixel (-1 none), ``w = 2h``; the cost is
            computed at this size (the images are resized to it).
        unit_distances: ``(B, E)`` element distances at camera height 1 (the 2D layout's shape).
        element_valid: ``(B, E)`` bool, false for padding elements.
        pixel_weight: optional ``(B, h, w)`` weights in ``[0, 1]`` (e.g. the user semantic
            confidence: 1 on ceiling, floor, wall); default 1.
        config: the settings (:class:`PhotometricConfig`; default ``PhotometricConfig()``).

    Returns:
        dict with ``distance (B, E)`` (m, NaN for invalid elements), ``measured (B, E)`` bool,
        ``confidence (B, E)`` in ``[0, 1]`` (0 where not measured), ``cost (B, E, D)`` the coarse
        curves (on the blurred images; 1 where an element has no weight), ``hypotheses (D,)`` (the
        shared distances, or the scales with ``scale_range``), ``element_hypotheses (B, E, D)``, ``scale (B,)`` (the
        distance per unit distance of the inferred elements), ``weight (B, E)`` (each element's
        pixel weight) and ``contrast (B, E)``. Not differentiable (runs under ``no_grad``).
    """
    check_shape(ref_image, ["B", 3, "H", "W"], "ref_image")
    B, _, H, W = ref_image.shape
    check_equirect_size(H, W, "ref_image")
    if not torch.is_floating_point(ref_image):
        raise TypeError(f"ref_image: expected a floating-point tensor, got {ref_image.dtype}")
    check_shape(src_images, [B, "K", 3, H, W], "src_images")
    K = src_images.shape[1]
    if K < 1:
        raise ValueError("src_images: need at least one source view (K >= 1)")
    check_shape(T_src_ref, [B, K, 4, 4], "T_src_ref")
    check_se3(T_src_ref, "T_src_ref")
    check_shape(element_normals, [B, "E", 3], "element_normals")
    check_unit(element_normals, "element_normals")
    E = element_normals.shape[1]
    check_shape(element_index, [B, "h", "w"], "element_index")
    h, w = element_index.shape[1:]
    check_equirect_size(h, w, "element_index")
    if torch.is_floating_point(element_index) or element_index.dtype == torch.bool:
        raise TypeError(f"element_index: expected an integer tensor, got {element_index.dtype}")
    check_shape(unit_distances, [B, E], "unit_distances")
    check_shape(element_valid, [B, E], "element_valid")
    if pixel_weight is not None:
        check_shape(pixel_weight, [B, h, w], "pixel_weight")
    c = PhotometricConfig() if config is None else config
    if not isinstance(c, PhotometricConfig):
        raise TypeError(f"config: expected a PhotometricConfig, got {type(c).__name__}")
    if int(c.window) > h:
        raise ValueError(f"window: {c.window} exceeds the element map's height {h}")

    window, chunk, eps, ncc_eps, truncation = int(c.window), int(c.chunk_size), c.eps, c.ncc_eps, c.truncation
    dtype, device = ref_image.dtype, ref_image.device
    ref = resize_equirect(ref_image, h)
    src = resize_equirect(src_images.to(dtype).reshape(B * K, 3, H, W), h).reshape(B, K, 3, h, w)
    T = T_src_ref.to(dtype)
    normals = element_normals.to(dtype)
    index = element_index.long()
    valid_e = element_valid.bool()

    weight = _pixel_weights(ref, index, valid_e, pixel_weight, c)
    hyps, coarse_h, inverse = _coarse_hypotheses(unit_distances, valid_e, c, B, E, device, dtype)
    D = hyps.shape[0]
    f = coarse_factor(c.coarse_downsample, h, window)
    if f > 1 and (h % f or h // f < window):
        raise ValueError(f"coarse_downsample: {f} does not divide the element map's height {h} into >= window rows")
    if f > 1:  # the coarse pass on images, element map and weights f times smaller
        hc = h // f
        cref = resize_equirect(ref, hc)
        csrc = resize_equirect(src.reshape(B * K, 3, h, w), hc).reshape(B, K, 3, hc, 2 * hc)
        cindex = _downsample_index(index, f)
        cpw = None if pixel_weight is None else F.avg_pool2d(pixel_weight.to(dtype)[:, None], f)[:, 0]
        cweight = _pixel_weights(cref, cindex, valid_e, cpw, c)
        sigma = c.coarse_blur / f
    else:
        cref, csrc, cindex, cweight, sigma = ref, src, index, weight, c.coarse_blur
    if sigma > 0:  # the grey levels blurred (the mean over the colours and the blur are linear: they commute)
        hc = cref.shape[-2]
        cref = gaussian_blur(cref.mean(1, keepdim=True), sigma)
        csrc = gaussian_blur(csrc.mean(2).reshape(B * K, 1, hc, 2 * hc), sigma).reshape(B, K, 1, hc, 2 * hc)
    coarse_arg = coarse_h if c.scale_range is not None else hyps.expand(B, D)
    num, den = _element_curves(cref, csrc, T, normals, cindex, coarse_arg, cweight, window, chunk, ncc_eps, truncation)
    curve = torch.where(den > 0, num / den.clamp_min(eps), torch.ones_like(num))
    mass = den.mean(-1) * float(f * f)  # in pixels of the element map
    _, frac = _subbin(curve)
    distance = _index_value(coarse_h, frac, inverse)
    if int(c.refine_hypotheses) >= 2:
        distance = _fine_pass(ref, src, T, normals, index, weight, coarse_h, frac, inverse, valid_e, distance, c)
    measured, confidence, contrast = _measured_elements(curve, mass, valid_e, c)
    unit = unit_distances.to(dtype)
    if c.consistency_tol is not None:
        measured = measured & consistent_elements(distance, measured, confidence, unit, float(c.consistency_tol))
        confidence = torch.where(measured, confidence, torch.zeros_like(confidence))
    distance, scale = scale_inferred_elements(distance, measured, confidence, unit, valid_e, c.fallback_camera_height)
    return {
        "distance": distance,
        "measured": measured,
        "confidence": confidence,
        "cost": curve,
        "hypotheses": hyps,
        "element_hypotheses": coarse_h,
        "scale": scale,
        "weight": mass,
        "contrast": contrast,
    }


#: ``coarse_downsample="auto"`` halves the coarse pass from this many rows of the element map up.
AUTO_DOWNSAMPLE_ROWS = 512


def coarse_factor(coarse_downsample: int | str, h: int, window: int) -> int:
    """The coarse pass's downsampling factor at an element map of ``h`` rows (``"auto"``: 2 from
    :data:`AUTO_DOWNSAMPLE_ROWS` rows when ``h`` is even and half of it still holds the window, else 1)."""
    if coarse_downsample != "auto":
        return int(coarse_downsample)
    return 2 if h >= AUTO_DOWNSAMPLE_ROWS and h % 2 == 0 and h // 2 >= window else 1


def _pixel_weights(
    ref: torch.Tensor,
    index: torch.Tensor,
    valid_e: torch.Tensor,
    pixel_weight: torch.Tensor | None,
    c: PhotometricConfig,
) -> torch.Tensor:
    """Per-pixel weights ``(B, h, w)``: user weight x texture x patch purity x belongs to a valid element."""
    B, _, h, w = ref.shape
    gray = ref.mean(1, keepdim=True)
    _, var = patch_stats(gray, int(c.window))
    std = var.sqrt()[:, 0]
    t = float(c.texture_threshold)
    texture = ((std - t) / t).clamp(0.0, 1.0) if t > 0 else torch.ones_like(std)
    pure = patch_pure(index, int(c.window))
    in_elem = (index >= 0) & valid_e.gather(1, index.clamp_min(0).reshape(B, -1)).reshape(B, h, w)
    weight = texture * (pure & in_elem).to(ref.dtype)
    if pixel_weight is not None:
        weight = weight * pixel_weight.to(ref.dtype).clamp(0.0, 1.0)
    return weight


def _downsample_index(index: torch.Tensor, f: int) -> torch.Tensor:
    """Element index ``(B, h, w)`` -> ``(B, h / f, w / f)``: a block's element where all its ``f x f``
    pixels agree, else -1 (none)."""
    x = index.to(torch.float32)[:, None]  # small integers: exact
    hi = F.max_pool2d(x, f)
    lo = -F.max_pool2d(-x, f)
    return torch.where(hi == lo, hi, torch.full_like(hi, -1.0))[:, 0].long()


def _coarse_hypotheses(
    unit_distances: torch.Tensor,
    valid_e: torch.Tensor,
    c: PhotometricConfig,
    B: int,
    E: int,
    device: torch.device,
    dtype: torch.dtype,
) -> tuple[torch.Tensor, torch.Tensor, bool]:
    """``(hypotheses (D,), per-element hypotheses (B, E, D), inverse spacing)`` of the coarse pass:
    per element from the layout's shape (``scale_range``), or shared by all elements."""
    if c.scale_range is not None:
        s_lo, s_hi = c.scale_range
        hyps = scale_hypotheses(s_lo, s_hi, int(c.num_hypotheses), device=device, dtype=dtype)
        return hyps, element_scale_hypotheses(unit_distances, hyps, valid_e), False
    hyps = depth_hypotheses(c.d_min, c.d_max, int(c.num_hypotheses), c.spacing, device=device, dtype=dtype)
    return hyps, hyps.expand(B, E, -1), c.spacing == "inverse"


def _fine_pass(
    ref: torch.Tensor,
    src: torch.Tensor,
    T: torch.Tensor,
    normals: torch.Tensor,
    index: torch.Tensor,
    weight: torch.Tensor,
    coarse_h: torch.Tensor,
    frac: torch.Tensor,
    inverse: bool,
    valid_e: torch.Tensor,
    coarse: torch.Tensor,
    c: PhotometricConfig,
) -> torch.Tensor:
    """Distances ``(B, E)`` refined on the sharp images, ``refine_hypotheses`` around the coarse minimum."""
    R = int(c.refine_hypotheses)
    lo_d = _index_value(coarse_h, frac - 1.5, inverse)
    hi_d = _index_value(coarse_h, frac + 1.5, inverse)
    s = torch.linspace(0.0, 1.0, R, device=ref.device, dtype=ref.dtype)
    fine_h = lo_d[..., None] + (hi_d - lo_d)[..., None] * s
    fine_h = torch.where(valid_e[..., None], fine_h, torch.ones_like(fine_h))
    args = (int(c.window), int(c.chunk_size), c.ncc_eps, c.truncation)
    fnum, fden = _element_curves(ref, src, T, normals, index, fine_h, weight, *args)
    fcurve = torch.where(fden > 0, fnum / fden.clamp_min(c.eps), torch.ones_like(fnum))
    _, ffrac = _subbin(fcurve)
    fine = _index_value(fine_h, ffrac, False)
    return torch.where(fden.sum(-1) > 0, fine, coarse)


def _measured_elements(
    curve: torch.Tensor, mass: torch.Tensor, valid_e: torch.Tensor, c: PhotometricConfig
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """``(measured, confidence, contrast)`` per element from its coarse curve (weight, contrast, uniqueness)."""
    D = curve.shape[-1]
    amin, contrast, unique, gap = _curve_quality(curve, float(c.uniqueness_margin), c.eps)
    inside = (amin > 0) & (amin < D - 1)  # a minimum on the range's edge may lie beyond it
    measured = valid_e & (mass >= float(c.min_pixels)) & (contrast >= float(c.min_contrast)) & unique & inside
    mc = max(float(c.min_contrast), c.eps)
    confidence = (contrast / (contrast + mc)) * (mass / (mass + float(max(c.min_pixels, 1)))) * gap
    confidence = torch.where(measured, confidence.clamp(0.0, 1.0), torch.zeros_like(confidence))
    return measured, confidence, contrast
