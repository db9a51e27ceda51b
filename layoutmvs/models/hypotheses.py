r"""Hypothesis grids of the layout cost volume, shared by the learned and the photometric MVS.

Two kinds of hypotheses for the plane distance of a layout element ``e``:

* **range** (:func:`depth_hypotheses`): ``D`` metric distances in ``[d_min, d_max]``, the same for every
  element (linear, or uniform in inverse depth);
* **scale** (:func:`scale_hypotheses`, :func:`element_scale_hypotheses`): the 2D layout fixes every
  element's distance at camera height 1, ``u_e`` (:func:`~layoutmvs.layout.elements.batch_elements`'s
  ``unit_distances``), so the element's hypotheses are ``d_{e,i} = s_i u_e`` for ``D`` camera heights
  ``s_i`` log-spaced in ``[s_min, s_max]``, shared by all elements. Every element then gets the same
  *relative* step ``(s_max / s_min)^{1 / (D - 1)}`` and all elements of a view agree on one index ``i``
  for the true camera height.

Regression over scale hypotheses (:func:`regress_log_scale`) takes the expectation in ``log s``, where
the grid is uniform: ``s_hat = exp(sum_i P_i log s_i)`` (a one-hot curve returns its scale exactly; two
neighbouring bins interpolate geometrically), and ``d = s_hat u_e``.

A second, finer stage (cascade, as CasMVSNet): :func:`cascade_log_scales` puts ``D_2`` hypotheses,
uniform in ``log s``, in a window of ``+- window`` first-stage bins around the first stage's estimate,
per element.

:class:`HypothesisConfig` groups the hypothesis keywords of :class:`~layoutmvs.models.mvs.LayoutMVS`
(``hypotheses`` -- the mode --, ``num_hypotheses`` -- the count --, the ranges, the scales and the
cascade) into one frozen, validated object with unambiguous names (``mode``, ``num``, ``cascade_num``).

Shapes: ``B`` batch, ``E`` elements, ``D`` hypotheses.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from layoutmvs.geometry.checks import check_shape

__all__ = [
    "HYPOTHESIS_MODES",
    "HypothesisConfig",
    "cascade_log_scales",
    "depth_hypotheses",
    "element_scale_hypotheses",
    "log_scale_step",
    "regress_log_scale",
    "scale_hypotheses",
]

#: The ``hypotheses`` switch of :class:`~layoutmvs.models.mvs.LayoutMVS`.
HYPOTHESIS_MODES = ("range", "scale")
_SPACINGS = ("linear", "inverse")


def depth_hypotheses(
    d_min: float = 0.3,
    d_max: float = 10.0,
    num: int = 48,
    spacing: str = "linear",
    device: torch.device | str | None = None,
    dtype: torch.dtype = torch.float32,
) -> torch.Tensor:
    """``num`` increasing hypothesis distances in ``[d_min, d_max]`` (m), ``(num,)``.

    ``spacing="linear"``: equal steps; ``"inverse"``: equal steps in ``1 / d`` (denser near the camera).
    """
    if spacing not in _SPACINGS:
        raise ValueError(f"spacing: expected one of {_SPACINGS}, got {spacing!r}")
    if not (0 < d_min < d_max):
        raise ValueError(f"d_min, d_max: need 0 < d_min < d_max, got {d_min}, {d_max}")
    if int(num) < 2:
        raise ValueError(f"num: need at least 2 hypotheses, got {num}")
    t = torch.linspace(0.0, 1.0, int(num), device=device, dtype=torch.float64)
    if spacing == "linear":
        d = d_min + (d_max - d_min) * t
    else:
        d = 1.0 / (1.0 / d_min + (1.0 / d_max - 1.0 / d_min) * t)
    return d.to(dtype)


def scale_hypotheses(
    s_min: float = 0.5,
    s_max: float = 4.0,
    num: int = 32,
    device: torch.device | str | None = None,
    dtype: torch.dtype = torch.float32,
) -> torch.Tensor:
    """``num`` scales (camera heights, m) evenly spaced in ``log s`` over ``[s_min, s_max]``, ``(num,)``."""
    if not (0 < float(s_min) < float(s_max)):
        raise ValueError(f"s_min, s_max: need 0 < s_min < s_max, got {s_min}, {s_max}")
    if int(num) < 2:
        raise ValueError(f"num: need at least 2 hypotheses, got {num}")
    return torch.logspace(math.log10(s_min), math.log10(s_max), int(num), device=device, dtype=dtype)


def log_scale_step(s_min: float, s_max: float, num: int) -> float:
    """The step in ``log s`` of :func:`scale_hypotheses` (``log(s_max / s_min) / (num - 1)``)."""
    scale_hypotheses(s_min, s_max, num, dtype=torch.float64)  # validates
    return math.log(float(s_max) / float(s_min)) / (int(num) - 1)


def element_scale_hypotheses(
    unit_distances: torch.Tensor, scales: torch.Tensor, valid: torch.Tensor | None = None
) -> torch.Tensor:
    """Per-element distance hypotheses ``d_{e,i} = s_i u_e`` (m).

    Args:
        unit_distances: ``(B, E)`` element distances at camera height 1 (the 2D layout's shape).
        scales: ``(D,)`` shared or ``(B, E, D)`` per-element scales (m).
        valid: optional ``(B, E)`` bool; invalid elements, and those whose unit distance is not a
            positive number (padding: NaN), use ``u_e = 1`` so that every hypothesis stays finite.

    Returns:
        ``(B, E, D)`` distances.
    """
    check_shape(unit_distances, ["B", "E"], "unit_distances")
    B, E = unit_distances.shape
    ok = torch.isfinite(unit_distances) & (unit_distances > 0)
    if valid is not None:
        check_shape(valid, [B, E], "valid")
        ok = ok & valid.bool()
    dtype = scales.dtype
    unit = torch.where(ok, unit_distances.to(dtype), torch.ones((), dtype=dtype, device=unit_distances.device))
    if scales.dim() == 1:
        return unit[..., None] * scales
    check_shape(scales, [B, E, "D"], "scales")
    return unit[..., None] * scales


def regress_log_scale(element_prob: torch.Tensor, log_scales: torch.Tensor) -> torch.Tensor:
    """The expected scale in the log domain, ``exp(sum_i P(E_j, i) log s_i)``, ``(B, E)``.

    Args:
        element_prob: ``(B, E, D)`` curves (summing to 1 over ``D``).
        log_scales: ``(D,)`` shared or ``(B, E, D)`` per-element ``log s``.
    """
    check_shape(element_prob, ["B", "E", "D"], "element_prob")
    B, E, D = element_prob.shape
    if log_scales.dim() == 1:
        check_shape(log_scales, [D], "log_scales")
        log_scales = log_scales[None, None]
    else:
        check_shape(log_scales, [B, E, D], "log_scales")
    return torch.exp((element_prob * log_scales.to(element_prob.dtype)).sum(-1))


def cascade_log_scales(center: torch.Tensor, half_width: float, num: int) -> torch.Tensor:
    """The second stage's ``log s`` hypotheses: ``num`` values uniform in ``[c - half_width, c + half_width]``.

    Args:
        center: ``(B, E)`` the first stage's ``log s`` estimate per element (detach it: CasMVSNet
            builds the next stage's hypotheses from a fixed estimate).
        half_width: half the window, in ``log s`` (> 0).
        num: hypotheses per element (>= 2).

    Returns:
        ``(B, E, num)``, increasing along the last axis.
    """
    check_shape(center, ["B", "E"], "center")
    if not (math.isfinite(half_width) and half_width > 0):
        raise ValueError(f"half_width: expected a positive number, got {half_width}")
    if int(num) < 2:
        raise ValueError(f"num: need at least 2 hypotheses, got {num}")
    t = torch.linspace(-float(half_width), float(half_width), int(num), device=center.device, dtype=torch.float64)
    return center[..., None] + t.to(center.dtype)


@dataclass(frozen=True)
class HypothesisConfig:
    """The hypotheses of the learned layout cost volume, validated at construction.

    :class:`~layoutmvs.models.mvs.LayoutMVS` builds it from its keywords (named in brackets, which the
    error messages use).

    Attributes:
        mode: ``"range"`` (metric distances shared by all elements) or ``"scale"`` (``s_i u_e``) [``hypotheses``].
        num: ``D`` of the first stage, a multiple of 4 [``num_hypotheses``].
        d_min, d_max, spacing: the range hypotheses (:func:`depth_hypotheses`).
        horizontal_d_max: range mode only: an own range ``[d_min, horizontal_d_max]`` for the ceiling and
            the floor (``|n_z| > 0.9``); ``None``: one range for all elements.
        scale_min, scale_max: the scales (m) of the scale mode (:func:`scale_hypotheses`).
        cascade_num: ``D_2`` of a second, finer stage (scale mode, a multiple of 4), 0 = one stage
            [``cascade_hypotheses``].
        cascade_window: half the second stage's window, in first-stage bins.
    """

    mode: str = "range"
    num: int = 48
    d_min: float = 0.3
    d_max: float = 10.0
    spacing: str = "linear"
    horizontal_d_max: float | None = None
    scale_min: float = 0.5
    scale_max: float = 3.0
    cascade_num: int = 0
    cascade_window: float = 2.0

    def __post_init__(self) -> None:
        if self.mode not in HYPOTHESIS_MODES:
            raise ValueError(f"hypotheses: expected one of {HYPOTHESIS_MODES}, got {self.mode!r}")
        if self.num % 4:
            raise ValueError(f"num_hypotheses: must be a multiple of 4 (the U-Net halves D twice): {self.num}")
        depth_hypotheses(self.d_min, self.d_max, self.num, self.spacing)  # validates
        if self.horizontal_d_max is not None:
            depth_hypotheses(self.d_min, self.horizontal_d_max, self.num, self.spacing)
        if self.mode == "scale":
            scale_hypotheses(self.scale_min, self.scale_max, self.num)  # validates
            if self.horizontal_d_max is not None:
                raise ValueError("horizontal_d_max: a range setting; set it to null with hypotheses='scale'")
        if self.cascade_num < 0 or self.cascade_num % 4:
            raise ValueError(f"cascade_hypotheses: expected 0 or a positive multiple of 4, got {self.cascade_num}")
        if self.cascade_num and self.mode != "scale":
            raise ValueError("cascade_hypotheses: the cascade refines scale hypotheses; needs hypotheses='scale'")
        if self.cascade_num and not self.cascade_window > 0:
            raise ValueError(f"cascade_window: expected a positive number of bins, got {self.cascade_window}")

    @classmethod
    def from_keywords(
        cls,
        hypotheses: str,
        num_hypotheses: int,
        d_min: float,
        d_max: float,
        spacing: str,
        horizontal_d_max: float | None,
        scale_min: float,
        scale_max: float,
        cascade_hypotheses: int,
        cascade_window: float,
    ) -> HypothesisConfig:
        """From :class:`~layoutmvs.models.mvs.LayoutMVS`'s keywords (numbers converted to ``int`` / ``float``)."""
        return cls(
            mode=hypotheses,
            num=int(num_hypotheses),
            d_min=float(d_min),
            d_max=float(d_max),
            spacing=spacing,
            horizontal_d_max=None if horizontal_d_max is None else float(horizontal_d_max),
            scale_min=float(scale_min),
            scale_max=float(scale_max),
            cascade_num=int(cascade_hypotheses),
            cascade_window=float(cascade_window),
        )

    def first_stage(self, device: torch.device | str | None = None, dtype: torch.dtype = torch.float32) -> torch.Tensor:
        """The first stage's ``(D,)`` hypotheses: distances (m) (of the walls, with ``horizontal_d_max``) or scales."""
        if self.mode == "scale":
            return scale_hypotheses(self.scale_min, self.scale_max, self.num, device, dtype)
        return depth_hypotheses(self.d_min, self.d_max, self.num, self.spacing, device, dtype)

    def element_ranges(self, element_normals: torch.Tensor) -> torch.Tensor:
        """Per-element range hypotheses ``(B, E, D)`` (m) for normals ``(B, E, 3)`` (see ``horizontal_d_max``)."""
        dtype, device = element_normals.dtype, element_normals.device
        B, E = element_normals.shape[:2]
        walls = depth_hypotheses(self.d_min, self.d_max, self.num, self.spacing, device, dtype)
        walls = walls[None, None].expand(B, E, -1)
        if self.horizontal_d_max is None:
            return walls
        flat = depth_hypotheses(self.d_min, self.horizontal_d_max, self.num, self.spacing, device, dtype)
        horizontal = (element_normals[..., 2].abs() > 0.9)[..., None]
        return torch.where(horizontal, flat[None, None].expand(B, E, -1), walls)

    @property
    def log_step(self) -> float:
        """The first stage's step in ``log s`` (scale mode, :func:`log_scale_step`)."""
        return log_scale_step(self.scale_min, self.scale_max, self.num)
