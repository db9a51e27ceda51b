r"""Line evidence of an equirectangular panorama for the Manhattan line prior (:mod:`layoutmvs.layout.line_prior`).

A levelled camera (docs/design.md, "Frames and units": +z up) sees a straight 3D line with direction
``a`` as an arc of the great circle whose normal ``n`` is perpendicular to ``a``. An image edge at pixel
``(u, v)`` with bearing ``b`` and image tangent ``e = (e_u, e_v)`` (perpendicular to the image gradient)
lies on the great circle of normal ``n = b x t``, where ``t = e_u db/du + e_v db/dv`` is the edge's tangent
on the sphere; the edge is *consistent* with a 3D direction ``a`` when ``n . a = 0``.

* The vertical is known (``a = z``). The horizontal Manhattan directions are found by voting: every
  edge that is not vertical names the point of the horizon its great circle passes through
  (``n x z``), i.e. a yaw; the yaws of a Manhattan world pile up at ``psi + k pi / 2``, so the vote is a
  histogram over ``[0, pi / 2)`` (weights: the edge strength times the great circle's conditioning,
  ``|n_xy|``), smoothed, its peak refined with a parabola (:func:`manhattan_yaw`).
* Per horizontal direction ``a_k = (cos(psi + k pi/2), sin(psi + k pi/2), 0)``, ``k = 0, 1``, an
  *oriented edge map* ``E_k`` in ``[0, 1]``: the edge strength (gradient magnitude on Canny's thin edges,
  over its 90th percentile, clipped at 1) times ``exp(-(n . a_k)^2 / (2 s^2))`` (``s`` = ``sin(angle_tol)``),
  times ``|b x a_k|`` (pixels near a vanishing point agree with every direction and count less), with
  vertical edges (``|n_z| < sin(vertical_tol)``) left out; blurred by one pixel so that a boundary
  hypothesis a pixel off still finds its edge (:func:`line_evidence`).

Only numpy, scipy and scikit-image; nothing random.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import cast

import numpy as np
from scipy import ndimage

from layoutmvs.geometry import column_to_longitude, row_to_latitude

__all__ = ["LineEvidence", "as_rgb_float", "band_contrast", "image_tangent_normals", "manhattan_yaw", "line_evidence"]


@dataclass(frozen=True)
class LineEvidence:
    """Attributes:
    yaw: the first horizontal Manhattan direction (rad, camera frame, in ``[0, pi / 2)``).
    edges: ``(2, H, W)`` float64 oriented edge maps ``E_0``, ``E_1`` (lines along ``yaw`` and ``yaw + pi/2``).
    contrast: ``(H, W)`` in ``[0, 1]``: the colour difference between the pixels just above and just below.
    strength: ``(H, W)`` the edge strength before orientation.
    yaw_histogram: ``(B,)`` the smoothed yaw vote over ``[0, pi / 2)``.
    """

    yaw: float
    edges: np.ndarray
    contrast: np.ndarray
    strength: np.ndarray
    yaw_histogram: np.ndarray

    @property
    def height(self) -> int:
        return int(self.edges.shape[1])

    @property
    def width(self) -> int:
        return int(self.edges.shape[2])


def as_rgb_float(image: np.ndarray, name: str = "image") -> np.ndarray:
    """``(H, W, 3)`` float64 in ``[0, 1]`` from uint8 or float RGB; one ValueError for a bad shape or value."""
    arr = np.asarray(image)
    if arr.ndim != 3 or arr.shape[2] != 3:
        raise ValueError(f"{name}: expected an RGB image of shape (H, W, 3), got {arr.shape}")
    H, W = arr.shape[:2]
    if W != 2 * H or H < 16:
        raise ValueError(f"{name}: must be a 2:1 equirectangular panorama at least 32 x 16, got {W} x {H}")
    if arr.dtype == np.uint8:
        return arr.astype(np.float64) / 255.0
    if not np.issubdtype(arr.dtype, np.number) or np.issubdtype(arr.dtype, np.complexfloating):
        raise ValueError(f"{name}: expected uint8 or float pixels, got {arr.dtype}")
    out = arr.astype(np.float64)
    if not np.isfinite(out).all():
        raise ValueError(f"{name}: contains NaN or Inf")
    if np.issubdtype(arr.dtype, np.integer):
        raise ValueError(f"{name}: integer pixels must be uint8, got {arr.dtype}")
    return np.clip(out, 0.0, 1.0)


def _bearings(H: int, W: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Bearings ``(H, W, 3)`` and their derivatives along ``theta`` and ``phi`` at the pixel centres."""
    theta = column_to_longitude(np.arange(W) + 0.5, W)[None, :]
    phi = row_to_latitude(np.arange(H) + 0.5, H)[:, None]
    ct, st, cp, sp = np.cos(theta), np.sin(theta), np.cos(phi), np.sin(phi)
    b = np.stack(np.broadcast_arrays(cp * ct, cp * st, sp + 0 * ct), -1)
    db_dtheta = np.stack(np.broadcast_arrays(-cp * st, cp * ct, 0 * sp * ct), -1)
    db_dphi = np.stack(np.broadcast_arrays(-sp * ct, -sp * st, cp + 0 * ct), -1)
    return b, db_dtheta, db_dphi


def image_tangent_normals(grad_u: np.ndarray, grad_v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Great-circle normals ``(H, W, 3)`` (unit) of edges with image gradients ``(grad_u, grad_v)``, and bearings.

    The edge runs perpendicular to the gradient: ``e = (-grad_v, grad_u)`` in ``(u, v)``; with
    ``du = -W / (2 pi) dtheta`` and ``dv = -H / pi dphi`` (``W = 2H``, equal scales) its tangent on the sphere is
    ``t ~ e_u db/dtheta + e_v db/dphi`` and the normal ``n = b x t``.
    """
    H, W = grad_u.shape
    b, d_theta, d_phi = _bearings(H, W)
    t = (-grad_v)[..., None] * d_theta + grad_u[..., None] * d_phi
    n = np.cross(b, t)
    norm = np.linalg.norm(n, axis=-1, keepdims=True)
    return n / np.maximum(norm, 1e-12), b


def _edge_strength(rgb: np.ndarray, sigma: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    from skimage.feature import canny

    grey = rgb @ np.array([0.299, 0.587, 0.114])
    smooth = ndimage.gaussian_filter(grey, sigma, mode="wrap")
    gv = ndimage.sobel(smooth, axis=0, mode="wrap")
    gu = ndimage.sobel(smooth, axis=1, mode="wrap")
    mag = np.hypot(gu, gv)
    thin = canny(grey, sigma=sigma, mode="wrap", low_threshold=0.02, high_threshold=0.05)  # type: ignore[no-untyped-call]  # skimage leaves it unannotated
    strong = mag[thin]
    scale = float(np.percentile(strong, 90)) if strong.size else 0.0
    strength = np.where(thin, np.clip(mag / scale, 0.0, 1.0), 0.0) if scale > 0 else np.zeros_like(mag)
    return strength, gu, gv


def band_contrast(rgb: np.ndarray, band: int) -> np.ndarray:
    """``(H, W)`` colour difference of the ``band`` rows above and the ``band`` rows below each pixel (its own row
    left out), over its 95th percentile (at least 0.05), clipped at 1: a boundary between two materials, not a
    line within one."""
    H = rgb.shape[0]
    c = np.concatenate([np.zeros((1,) + rgb.shape[1:]), np.cumsum(rgb, axis=0)])  # c[i] = sum of rows < i
    i = np.arange(H)
    top0, top1 = np.clip(i - band, 0, H), np.clip(i, 0, H)
    bot0, bot1 = np.clip(i + 1, 0, H), np.clip(i + 1 + band, 0, H)
    n_top = np.maximum(top1 - top0, 1)[:, None, None]
    n_bot = np.maximum(bot1 - bot0, 1)[:, None, None]
    above = (c[top1] - c[top0]) / n_top
    below = (c[bot1] - c[bot0]) / n_bot
    d = np.linalg.norm(above - below, axis=-1)
    d[(top1 - top0 < band) | (bot1 - bot0 < band)] = 0.0
    scale = max(float(np.percentile(d, 95)), 0.05)  # a floor: noise in a flat image is no boundary
    return cast(np.ndarray, np.clip(d / scale, 0.0, 1.0))


def manhattan_yaw(
    normals: np.ndarray, weight: np.ndarray, bins: int = 360, vertical_tol: float = 0.35
) -> tuple[float, np.ndarray]:
    """The yaw ``psi`` in ``[0, pi / 2)`` of the horizontal Manhattan directions, by voting (module docstring).

    Returns ``(psi, histogram)``; ``psi`` is 0 when nothing votes."""
    nz = normals[..., 2]
    horiz = np.hypot(normals[..., 0], normals[..., 1])
    w = weight * horiz * (np.abs(nz) > math.sin(vertical_tol))
    keep = w > 0
    # the horizon point n x z = (n_y, -n_x, 0); its yaw modulo pi/2
    yaw = np.mod(np.arctan2(-normals[..., 0][keep], normals[..., 1][keep]), math.pi / 2)
    hist, _ = np.histogram(yaw, bins=bins, range=(0.0, math.pi / 2), weights=w[keep])
    hist = ndimage.gaussian_filter1d(hist.astype(np.float64), sigma=bins / 90.0, mode="wrap")
    if not hist.any():
        return 0.0, hist
    k = int(np.argmax(hist))
    y0, y1, y2 = hist[(k - 1) % bins], hist[k], hist[(k + 1) % bins]
    den = y0 - 2 * y1 + y2
    off = 0.5 * (y0 - y2) / den if den < 0 else 0.0
    psi = float(np.mod((k + 0.5 + off) * (math.pi / 2) / bins, math.pi / 2))
    # refine: the yaw whose two directions the most edges pass through, measured by n . a (a 1 degree kernel)
    nk, wk = normals[keep], w[keep]
    cand = psi + np.radians(np.linspace(-3.0, 3.0, 61))
    s2 = 2.0 * math.sin(math.radians(1.0)) ** 2
    fit = [
        sum(
            float((wk * np.exp(-((nk @ np.array([math.cos(c + q), math.sin(c + q), 0.0])) ** 2) / s2)).sum())
            for q in (0.0, math.pi / 2)
        )
        for c in cand
    ]
    return float(np.mod(cand[int(np.argmax(fit))], math.pi / 2)), hist


def line_evidence(
    image: np.ndarray,
    sigma: float = 1.0,
    angle_tol: float = math.radians(2.5),
    vertical_tol: float = math.radians(20.0),
    yaw: float | None = None,
) -> LineEvidence:
    """The yaw and the oriented edge maps of a panorama (module docstring) at the image's own size.

    Args:
        image: ``(H, W = 2H, 3)`` uint8 or float RGB in ``[0, 1]``, a levelled camera.
        sigma: Gaussian smoothing (pixels) before the gradients and Canny.
        angle_tol: the tolerance of the orientation test (rad).
        vertical_tol: edges whose great circle is within this of a vertical one are vertical (rad).
        yaw: the Manhattan yaw when known (rad); default: voted.
    """
    rgb = as_rgb_float(image)
    strength, gu, gv = _edge_strength(rgb, sigma)
    n, b = image_tangent_normals(gu, gv)
    hist = np.zeros(0)
    contrast = band_contrast(rgb, max(2, rgb.shape[0] // 40))
    if yaw is None:  # material boundaries vote more than lines within a texture
        yaw, hist = manhattan_yaw(n, strength * (0.25 + contrast), vertical_tol=vertical_tol)
    elif not math.isfinite(yaw):
        raise ValueError(f"yaw: expected a finite angle, got {yaw}")
    not_vertical = np.abs(n[..., 2]) >= math.sin(vertical_tol)
    s2 = 2.0 * math.sin(angle_tol) ** 2
    maps = []
    for k in range(2):
        a = np.array([math.cos(yaw + k * math.pi / 2), math.sin(yaw + k * math.pi / 2), 0.0])
        off_vp = np.linalg.norm(np.cross(b, a), axis=-1)
        e = strength * np.exp(-((n @ a) ** 2) / s2) * off_vp * not_vertical
        maps.append(ndimage.gaussian_filter(e, sigma=0.8, mode="wrap"))
    edges = np.clip(2.0 * np.stack(maps), 0.0, 1.0)  # a one-pixel line keeps about half its peak in the blur
    return LineEvidence(float(yaw) % (math.pi / 2), edges, contrast, strength, hist)
