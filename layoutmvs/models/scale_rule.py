"""The scale rule shared by the multi-view methods: which elements agree, and the scale of the others.

A multi-view method measures some layout elements (ceiling, floor, walls) and not others. Since the
2D layout fixes the room's shape up to one scale (``distance_j = scale * unit_distance_j``, with
``unit_distance_j`` the element's distance at camera height 1), the measured elements vote for a
scale; :func:`consistent_elements` keeps those that agree with the best-supported scale and
:func:`scale_inferred_elements` gives every other element the layout's shape at that scale.

Shapes: ``B`` batch, ``E`` elements.
"""

from __future__ import annotations

import torch

from layoutmvs.geometry import FIXED_CAMERA_HEIGHT
from layoutmvs.geometry.checks import check_shape

__all__ = ["consistent_elements", "scale_inferred_elements"]


def _weighted_median(values: torch.Tensor, weights: torch.Tensor) -> torch.Tensor:
    """Weighted median along the last axis ``(B, E)`` -> ``(B,)`` (NaN where all weights are 0).

    Where the cumulative weight hits one half exactly between two values (e.g. two values of equal
    weight), their mean is returned, so equal weights give the ordinary median.
    """
    w = torch.where(weights > 0, weights, torch.zeros_like(weights))
    v = torch.where(w > 0, values, torch.full_like(values, float("inf")))
    order = v.argsort(-1)
    vs, ws = v.gather(-1, order), w.gather(-1, order)
    total = ws.sum(-1, keepdim=True)
    cw = ws.cumsum(-1) / total.clamp_min(torch.finfo(ws.dtype).tiny)
    tol = 1e-6
    E = values.shape[-1]
    lo = (cw < 0.5 - tol).sum(-1, keepdim=True).clamp_max(E - 1)
    hi = (cw <= 0.5 + tol).sum(-1, keepdim=True).clamp_max(E - 1)
    hi = torch.where(ws.gather(-1, hi) > 0, hi, lo)  # never step onto a zero-weight (padding) entry
    med = 0.5 * (vs.gather(-1, lo) + vs.gather(-1, hi))[..., 0]
    return torch.where(total[..., 0] > 0, med, torch.full_like(med, float("nan")))


def scale_inferred_elements(
    distance: torch.Tensor,
    measured: torch.Tensor,
    confidence: torch.Tensor,
    unit_distances: torch.Tensor,
    element_valid: torch.Tensor,
    fallback_camera_height: float = FIXED_CAMERA_HEIGHT,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Give the inferred elements the 2D layout's shape at the measured elements' scale.

    ``scale`` = weighted median over the measured elements of ``distance / unit_distance`` (weights
    their confidence; equal weights where all measured confidences are 0); with no measured element
    ``scale = fallback_camera_height`` (unit distances are at camera height 1). Inferred (valid, not
    measured) elements get ``scale * unit_distance``, measured ones keep their distance, invalid
    ones get NaN.

    Args:
        distance: ``(B, E)`` measured distances (m; anything where not measured).
        measured: ``(B, E)`` bool.
        confidence: ``(B, E)`` weights of the measured elements (>= 0).
        unit_distances: ``(B, E)`` distances at camera height 1 (the 2D layout's shape).
        element_valid: ``(B, E)`` bool.
        fallback_camera_height: camera height (m) used without any measured element.

    Returns:
        ``(distance (B, E), scale (B,))``.
    """
    check_shape(distance, ["B", "E"], "distance")
    B, E = distance.shape
    for name, t in (
        ("measured", measured),
        ("confidence", confidence),
        ("unit_distances", unit_distances),
        ("element_valid", element_valid),
    ):
        check_shape(t, [B, E], name)
    if not fallback_camera_height > 0:
        raise ValueError(f"fallback_camera_height: must be positive, got {fallback_camera_height}")
    valid = element_valid.bool()
    meas = measured.bool() & valid & torch.isfinite(distance) & torch.isfinite(unit_distances) & (unit_distances > 0)
    ratio = distance / torch.where(meas, unit_distances, torch.ones_like(unit_distances))
    w = torch.where(meas, confidence.clamp_min(0.0), torch.zeros_like(confidence))
    no_conf = (w.sum(-1, keepdim=True) <= 0) & meas.any(-1, keepdim=True)
    w = torch.where(no_conf & meas, torch.ones_like(w), w)
    scale = _weighted_median(ratio, w)
    scale = torch.where(meas.any(-1), scale, torch.full_like(scale, float(fallback_camera_height)))
    inferred = scale[:, None] * unit_distances
    out = torch.where(meas, distance, inferred)
    out = torch.where(valid, out, torch.full_like(out, float("nan")))
    return out, scale


def consistent_elements(
    distance: torch.Tensor,
    measured: torch.Tensor,
    confidence: torch.Tensor,
    unit_distances: torch.Tensor,
    tol: float = 0.15,
) -> torch.Tensor:
    """The measured elements that agree with the best-supported scale of the 2D layout.

    Every measured element ``i`` proposes the scale ``s_i = distance_i / unit_distance_i``; its
    support is the confidence of the measured elements ``j`` with ``|s_j / s_i - 1| <= tol`` (ties
    go to the more confident proposer). The elements that agree with the best proposal are
    consistent; the others (an occluded wall, an aliased floor ...) contradict the layout's shape by
    more than ``tol`` and should be inferred instead. With a single measured element it is consistent.

    Args:
        distance, measured, confidence, unit_distances: ``(B, E)``.
        tol: relative tolerance on the scale.

    Returns:
        ``(B, E)`` bool, false wherever ``measured`` is.
    """
    check_shape(distance, ["B", "E"], "distance")
    B, E = distance.shape
    for name, t in (("measured", measured), ("confidence", confidence), ("unit_distances", unit_distances)):
        check_shape(t, [B, E], name)
    meas = measured.bool() & torch.isfinite(distance) & torch.isfinite(unit_distances) & (unit_distances > 0)
    ratio = torch.where(meas, distance / torch.where(meas, unit_distances, torch.ones_like(unit_distances)), 1.0)
    w = torch.where(meas, confidence.clamp_min(0.0), torch.zeros_like(confidence))
    w = torch.where(meas & (w.sum(-1, keepdim=True) <= 0), torch.ones_like(w), w)
    agree = ((ratio[:, None, :] / ratio[:, :, None] - 1.0).abs() <= tol) & meas[:, None, :] & meas[:, :, None]
    support = (agree.to(w.dtype) * w[:, None, :]).sum(-1) + 1e-3 * w
    support = torch.where(meas, support, torch.full_like(support, -1.0))
    best = support.argmax(-1)
    return agree.gather(1, best[:, None, None].expand(B, 1, E))[:, 0] & meas
