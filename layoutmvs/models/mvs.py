"""The MVS module of MVLayoutNet (paper Sec. 3.3): layout cost volume, regularisation, 1D compression.

:class:`LayoutMVS`: a shared :class:`FeatureNet`, the layout (or sphere) cost volume with a variance cost, a 3D
U-Net (:class:`CostRegularizer3D`), the per-element compression and regression (:func:`compress_elements`,
:func:`regress_distance`), range or scale hypotheses and an optional cascade.
See docs/design.md, "The MVS module (MVLayoutNet)".
"""

from __future__ import annotations

import copy
from collections.abc import Callable
from typing import cast

import torch
import torch.nn.functional as F
from torch import nn

from layoutmvs.geometry import bearing_grid, element_hypothesis_map, element_normal_map
from layoutmvs.geometry.checks import check_shape
from layoutmvs.geometry.sweep import sweep_volume

from .hypotheses import (
    HypothesisConfig,
    cascade_log_scales,
    depth_hypotheses,
    element_scale_hypotheses,
    regress_log_scale,
)
from .layout_net import IMAGENET_MEAN, IMAGENET_STD, CircularConv2d

__all__ = [
    "depth_hypotheses",
    "FeatureNet",
    "CircularConv3d",
    "CostRegularizer3D",
    "variance_cost",
    "wrap_upsample",
    "compress_elements",
    "element_mean",
    "regress_distance",
    "LayoutMVS",
    "SWEEPS",
]

SWEEPS = ("layout", "sphere")


def wrap_upsample(x: torch.Tensor, scale: tuple[int, ...]) -> torch.Tensor:
    """(Bi/tri)linear upsampling by whole factors that wraps around the width (the panorama's seam).

    Args:
        x: ``(B, C, H, W)`` or ``(B, C, D, H, W)``.
        scale: one whole factor per spatial axis (``(sH, sW)`` or ``(sD, sH, sW)``).

    Returns:
        ``(B, C, sH H, sW W)`` (or 5D): the same as upsampling a periodic signal, so a roll of the input
        by ``k`` columns rolls the output by ``sW k`` columns.
    """
    if x.dim() not in (4, 5) or len(scale) != x.dim() - 2:
        raise ValueError(f"x: expected 4D/5D with one scale per spatial axis, got {tuple(x.shape)}, {scale}")
    sw = int(scale[-1])
    mode = "bilinear" if x.dim() == 4 else "trilinear"
    pad = (1, 1) + (0, 0) * (x.dim() - 3)
    y = F.interpolate(F.pad(x, pad, mode="circular"), scale_factor=tuple(float(s) for s in scale), mode=mode)
    return y[..., sw:-sw]


def _gn(channels: int) -> nn.GroupNorm:
    return nn.GroupNorm(min(4, channels), channels)


class _Block2d(nn.Sequential):
    def __init__(self, c_in: int, c_out: int, stride: int = 1) -> None:
        super().__init__(CircularConv2d(c_in, c_out, 3, stride=stride), _gn(c_out), nn.ReLU(inplace=True))


class FeatureNet(nn.Module):
    mean: torch.Tensor  # buffers
    std: torch.Tensor
    """Shared 2D feature network at 1/4 resolution, padded circularly along the width.

    Args:
        out_channels: ``C`` of the output features.
        base: channels of the first stage (the stages have ``base``, ``2 base``, ``4 base``).

    Forward: ``images (B, 3, H, W)`` in ``[0, 1]`` (``H``, ``W`` multiples of 4) -> ``(B, C, H/4, W/4)``.
    """

    stride = 4

    def __init__(self, out_channels: int = 16, base: int = 8) -> None:
        super().__init__()
        self.register_buffer("mean", torch.tensor(IMAGENET_MEAN).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("std", torch.tensor(IMAGENET_STD).view(1, 3, 1, 1), persistent=False)
        self.body = nn.Sequential(
            _Block2d(3, base),
            _Block2d(base, base),
            _Block2d(base, 2 * base, stride=2),
            _Block2d(2 * base, 2 * base),
            _Block2d(2 * base, 4 * base, stride=2),
            _Block2d(4 * base, 4 * base),
        )
        self.out = nn.Conv2d(4 * base, out_channels, 1)
        self.out_channels = int(out_channels)

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        """``(B, 3, H, W)`` -> ``(B, C, H/4, W/4)``."""
        check_shape(images, ["B", 3, "H", "W"], "images")
        if images.shape[-1] % 4 or images.shape[-2] % 4:
            raise ValueError(f"images: H and W must be multiples of 4, got {tuple(images.shape[-2:])}")
        x = (images - self.mean.to(images.dtype)) / self.std.to(images.dtype)
        return cast(torch.Tensor, self.out(self.body(x)))


class CircularConv3d(nn.Module):
    """3D convolution over ``(D, H, W)`` padded circularly along ``W`` and with zeros along ``D`` and ``H``.

    ``(B, C_in, D, H, W)`` -> ``(B, C_out, D', H', W')``.
    """

    def __init__(
        self, c_in: int, c_out: int, kernel_size: int = 3, stride: int | tuple[int, int, int] = 1, bias: bool = False
    ) -> None:
        super().__init__()
        if kernel_size % 2 != 1:
            raise ValueError(f"kernel_size: must be odd, got {kernel_size}")
        self.pad = kernel_size // 2
        p = self.pad
        self.conv = nn.Conv3d(c_in, c_out, kernel_size, stride=stride, padding=(p, p, 0), bias=bias)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """``(B, C_in, D, H, W)`` -> ``(B, C_out, D', H', W')``."""
        if self.pad:
            x = F.pad(x, (self.pad, self.pad, 0, 0, 0, 0), mode="circular")
        return cast(torch.Tensor, self.conv(x))


class _Block3d(nn.Sequential):
    def __init__(self, c_in: int, c_out: int, stride: int | tuple[int, int, int] = 1) -> None:
        super().__init__(CircularConv3d(c_in, c_out, 3, stride=stride), _gn(c_out), nn.ReLU(inplace=True))


class CostRegularizer3D(nn.Module):
    """A small 3D U-Net over the cost volume.

    The first level halves the image axes (not the hypotheses), two more levels halve all three axes,
    the decoder goes back up (trilinear + skip connections) and the logits are upsampled trilinearly
    to the cost volume's size: the 3D convolutions run on at most a quarter of its voxels.

    Args:
        in_channels: channels of the cost volume.
        base: channels of the first level (then ``2 base``, ``4 base``).

    Forward: ``(B, C, D, h, w)`` with ``D`` a multiple of 4 and ``h``, ``w`` multiples of 8 -> logits
    ``(B, D, h, w)``.
    """

    def __init__(self, in_channels: int, base: int = 8) -> None:
        super().__init__()
        self.enc0 = _Block3d(in_channels, base, stride=(1, 2, 2))
        self.enc1 = nn.Sequential(_Block3d(base, 2 * base, stride=2), _Block3d(2 * base, 2 * base))
        self.enc2 = nn.Sequential(_Block3d(2 * base, 4 * base, stride=2), _Block3d(4 * base, 4 * base))
        self.dec1 = _Block3d(4 * base + 2 * base, 2 * base)
        self.dec0 = _Block3d(2 * base + base, base)
        self.out = CircularConv3d(base, 1, 3, bias=True)

    def forward(self, cost: torch.Tensor) -> torch.Tensor:
        """``(B, C, D, h, w)`` -> ``(B, D, h, w)`` logits."""
        check_shape(cost, ["B", "C", "D", "h", "w"], "cost")
        D, h, w = cost.shape[2:]
        if D % 4 or h % 8 or w % 8:
            raise ValueError(f"cost: D must be a multiple of 4 and h, w multiples of 8, got {(D, h, w)}")
        x0 = self.enc0(cost)
        x1 = self.enc1(x0)
        x2 = self.enc2(x1)
        y1 = self.dec1(torch.cat([wrap_upsample(x2, (2, 2, 2)), x1], dim=1))
        y0 = self.dec0(torch.cat([wrap_upsample(y1, (2, 2, 2)), x0], dim=1))
        logits = self.out(y0)  # (B, 1, D, h/2, w/2)
        return wrap_upsample(logits, (1, 2, 2))[:, 0]


def variance_cost(ref: torch.Tensor, warped: torch.Tensor, valid: torch.Tensor, eps: float = 1e-6) -> torch.Tensor:
    """MVSNet's variance cost over the reference and the sources that see each voxel.

    Args:
        ref: reference features ``(B, C, h, w)``.
        warped: source features warped into the reference ``(B, K, C, d, h, w)``.
        valid: ``(B, K, d, h, w)`` where the warp is valid (invalid sources do not count).
        eps: guards the division by the view count.

    Returns:
        ``(B, C + 1, d, h, w)``: the per-channel variance over the ``1 + k`` views that see the voxel
        (0 where no source does) and, as the last channel, the share ``k / K`` of sources that see it.
    """
    check_shape(ref, ["B", "C", "h", "w"], "ref")
    B, C, h, w = ref.shape
    check_shape(warped, [B, "K", C, "d", h, w], "warped")
    K, d = warped.shape[1], warped.shape[3]
    check_shape(valid, [B, K, d, h, w], "valid")
    m = valid[:, :, None].to(warped.dtype)  # (B, K, 1, d, h, w)
    count = 1.0 + m.sum(1)  # (B, 1, d, h, w)
    r = ref[:, :, None]  # (B, C, 1, h, w)
    s1 = r + (warped * m).sum(1)
    s2 = r * r + (warped * warped * m).sum(1)
    mean = s1 / count.clamp_min(eps)
    var = (s2 / count.clamp_min(eps) - mean * mean).clamp_min(0.0)
    return torch.cat([var, (count - 1.0) / K], dim=1)


def compress_elements(
    prob: torch.Tensor,
    element_index: torch.Tensor,
    num_elements: int,
    confidence: torch.Tensor | None = None,
    eps: float = 1e-8,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Paper eq. 3, renormalised: one probability curve per layout element.

    Args:
        prob: per-pixel probabilities over the hypotheses ``(B, D, h, w)`` (each pixel sums to 1).
        element_index: ``(B, h, w)`` integers in ``[-1, E)`` (-1: no element).
        num_elements: ``E``.
        confidence: optional pixel confidences ``(B, 1, h, w)`` or ``(B, h, w)``, ``>= 0`` (default 1).
        eps: an element whose confidences sum to less than this gets a uniform curve.

    Returns:
        ``(element_prob (B, E, D), weight (B, E))``: curves that sum to 1 over ``D`` and the summed
        confidence of each element's pixels (0 for an element with no pixel).
    """
    check_shape(prob, ["B", "D", "h", "w"], "prob")
    B, D, h, w = prob.shape
    check_shape(element_index, [B, h, w], "element_index")
    if confidence is None:
        conf = prob.new_ones(B, h, w)
    else:
        conf = confidence[:, 0] if confidence.dim() == 4 else confidence
        check_shape(conf, [B, h, w], "confidence")
    idx = element_index.long()
    inside = idx >= 0
    c = torch.where(inside, conf.to(prob.dtype), torch.zeros_like(conf, dtype=prob.dtype)).reshape(B, 1, h * w)
    slot = idx.clamp_min(0).reshape(B, 1, h * w)
    summed = prob.new_zeros(B, D, num_elements).scatter_add_(2, slot.expand(B, D, h * w), prob.reshape(B, D, -1) * c)
    weight = prob.new_zeros(B, 1, num_elements).scatter_add_(2, slot, c)[:, 0]  # (B, E)
    curves = summed.transpose(1, 2)  # (B, E, D)
    uniform = torch.full_like(curves, 1.0 / D)
    ok = (weight > eps)[..., None]
    curves = torch.where(ok, curves / weight.clamp_min(eps)[..., None], uniform)
    return curves, weight


def element_mean(
    values: torch.Tensor,
    element_index: torch.Tensor,
    num_elements: int,
    confidence: torch.Tensor | None = None,
    eps: float = 1e-8,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Confidence-weighted mean of a per-pixel value over each element's pixels.

    Args:
        values: ``(B, h, w)``.
        element_index, num_elements, confidence, eps: see :func:`compress_elements`.

    Returns:
        ``(mean (B, E), weight (B, E))``; the mean is NaN for an element whose weight is below ``eps``.
    """
    check_shape(values, ["B", "h", "w"], "values")
    curves, weight = compress_elements(values[:, None], element_index, num_elements, confidence, eps)
    mean = curves[..., 0]
    return torch.where(weight > eps, mean, torch.full_like(mean, float("nan"))), weight


def regress_distance(element_prob: torch.Tensor, hypotheses: torch.Tensor) -> torch.Tensor:
    """Paper eq. 4: ``D(E_j) = sum_d Prob(E_j, d) d``.

    Args:
        element_prob: ``(B, E, D)`` curves (summing to 1 over ``D``).
        hypotheses: ``(D,)``, ``(B, D)`` or per element ``(B, E, D)`` distances (m).

    Returns:
        ``(B, E)`` distances (m).
    """
    check_shape(element_prob, ["B", "E", "D"], "element_prob")
    B, E, D = element_prob.shape
    if hypotheses.dim() == 3:
        check_shape(hypotheses, [B, E, D], "hypotheses")
        return (element_prob * hypotheses.to(element_prob.dtype)).sum(-1)
    hyp = hypotheses if hypotheses.dim() == 2 else hypotheses[None].expand(B, D)
    check_shape(hyp, [B, D], "hypotheses")
    return (element_prob * hyp[:, None, :].to(element_prob.dtype)).sum(-1)


class _ConfigField:
    """A read-only attribute that reads ``obj.hypothesis_config.<field>``."""

    def __init__(self, field: str) -> None:
        self.field = field

    def __get__(self, obj: object, owner: type | None = None) -> object:
        return self if obj is None else getattr(obj.hypothesis_config, self.field)  # type: ignore[attr-defined]

    def __set__(self, obj: object, value: object) -> None:
        raise AttributeError(f"{self.field}: read-only, set by LayoutMVS's keywords (hypothesis_config)")


class LayoutMVS(nn.Module):
    """Layout cost volume -> 3D U-Net -> per-element distance (see the module docstring).

    Args:
        feature_net: ``(N, 3, H, W)`` -> ``(N, C, H/4, W/4)`` (e.g. :class:`FeatureNet`); ``None`` when the
            caller passes features (``forward(..., features=...)``), e.g. shared with the layout network.
        feature_channels: ``C`` (needed when ``feature_net`` is ``None``).
        regularizer_base: channels of the first U-Net level.
        num_hypotheses: ``D`` (a multiple of 4), per stage one.
        d_min, d_max, spacing: the range hypotheses (:func:`depth_hypotheses`, ``hypotheses="range"``).
        sweep: ``"layout"`` (layout homography, ours) or ``"sphere"`` (sphere sweep over ranges).
        horizontal_d_max: with the layout sweep and range hypotheses, an optional own range
            ``[d_min, horizontal_d_max]`` for the horizontal elements (ceiling and floor, ``|n_z| > 0.9``),
            whose distances (the camera's height above the floor and below the ceiling) are much smaller
            than a wall's: the same ``D`` hypotheses then sample them more finely. ``None``: one range for all.
        chunk_size: hypotheses warped at a time (bounds the memory of the warped volume).
        eps: ray/plane threshold of the warp.
        hypotheses: ``"range"`` (metric distances in ``[d_min, d_max]``, the paper's) or ``"scale"``
            (relative to the 2D layout: element ``e``'s hypotheses are ``s_i u_e`` for ``D`` camera
            heights ``s_i`` log-spaced in ``[scale_min, scale_max]`` and ``u_e`` its distance at camera
            height 1, :mod:`~layoutmvs.models.hypotheses`; the layout sweep only). ``forward`` then needs
            ``unit_distances``.
        scale_min, scale_max: the scales (m) of ``hypotheses="scale"``.
        cascade_hypotheses: ``D_2 > 0`` (a multiple of 4; ``hypotheses="scale"`` only): a second stage
            (CasMVSNet) with its own 3D U-Net sweeps ``D_2`` scales per element, uniform in ``log s`` over
            ``+- cascade_window`` first-stage bins around the first stage's (detached) estimate. 0: one stage.
        cascade_window: half the second stage's window, in first-stage bins.

    The ten hypothesis keywords are kept as one :class:`~layoutmvs.models.hypotheses.HypothesisConfig`,
    ``hypothesis_config`` (``hypotheses`` is its ``mode``, ``num_hypotheses`` its ``num``); the old
    attribute names (``num_hypotheses``, ``d_min``, ``hypothesis_mode``, ...) read it.
    """

    def __init__(
        self,
        feature_net: nn.Module | None = None,
        feature_channels: int = 16,
        regularizer_base: int = 8,
        num_hypotheses: int = 48,
        d_min: float = 0.3,
        d_max: float = 10.0,
        spacing: str = "linear",
        sweep: str = "layout",
        chunk_size: int | None = 16,
        eps: float = 1e-6,
        horizontal_d_max: float | None = None,
        hypotheses: str = "range",
        scale_min: float = 0.5,
        scale_max: float = 3.0,
        cascade_hypotheses: int = 0,
        cascade_window: float = 2.0,
    ) -> None:
        super().__init__()
        if sweep not in SWEEPS:
            raise ValueError(f"sweep: expected one of {SWEEPS}, got {sweep!r}")
        self.hypothesis_config = HypothesisConfig.from_keywords(
            hypotheses, num_hypotheses, d_min, d_max, spacing, horizontal_d_max, scale_min, scale_max,
            cascade_hypotheses, cascade_window,
        )  # fmt: skip
        if self.hypothesis_config.mode == "scale" and sweep != "layout":
            raise ValueError("hypotheses='scale' needs sweep='layout' (the sphere sweep's hypotheses are ranges)")
        self.feature_net = feature_net
        self.feature_channels = int(getattr(feature_net, "out_channels", feature_channels))
        self.regularizer = CostRegularizer3D(self.feature_channels + 1, regularizer_base)
        cascade = self.hypothesis_config.cascade_num
        self.regularizer2 = CostRegularizer3D(self.feature_channels + 1, regularizer_base) if cascade else None
        self.sweep = sweep
        self.chunk_size = chunk_size
        self.eps = float(eps)

    # The hypothesis settings, read from ``hypothesis_config`` (read-only; the keywords' names).
    num_hypotheses = _ConfigField("num")
    d_min = _ConfigField("d_min")
    d_max = _ConfigField("d_max")
    spacing = _ConfigField("spacing")
    horizontal_d_max = _ConfigField("horizontal_d_max")
    hypothesis_mode = _ConfigField("mode")
    scale_min = _ConfigField("scale_min")
    scale_max = _ConfigField("scale_max")
    cascade_hypotheses = _ConfigField("cascade_num")
    cascade_window = _ConfigField("cascade_window")

    def hypotheses(self, device: torch.device | None = None, dtype: torch.dtype = torch.float32) -> torch.Tensor:
        """The first stage's ``(D,)`` hypotheses (:meth:`HypothesisConfig.first_stage`)."""
        return self.hypothesis_config.first_stage(device, dtype)

    def element_hypotheses(self, element_normals: torch.Tensor) -> torch.Tensor:
        """Per-element range hypotheses ``(B, E, D)`` (m) (:meth:`HypothesisConfig.element_ranges`)."""
        return self.hypothesis_config.element_ranges(element_normals)

    def without_feature_net(self) -> LayoutMVS:
        """A module that shares this one's settings and cost-volume weights (the same objects) but has no
        feature net, so ``forward`` needs ``features``; this module is not changed.

        For a caller that brings its own features (the system's ``feature_source="layout"``): its
        ``state_dict`` is this one's without the ``feature_net.*`` keys.
        """
        twin = copy.copy(self)  # the settings (plain, immutable attributes) are shared
        nn.Module.__init__(twin)  # fresh parameter / buffer / child tables for the twin
        twin.training = self.training
        for name, child in self._modules.items():  # every child, in order, None ones included
            twin.add_module(name, None if name == "feature_net" else child)
        return twin

    def forward(
        self,
        images: torch.Tensor | None,
        T_src_ref: torch.Tensor,
        element_normals: torch.Tensor,
        element_index: torch.Tensor,
        confidence: torch.Tensor | None = None,
        features: torch.Tensor | None = None,
        unit_distances: torch.Tensor | None = None,
    ) -> dict[str, torch.Tensor]:
        """Per-element distances of the reference view.

        Args:
            images: ``(B, V, 3, H, W)`` reference first (``V = 1 + K``); may be ``None`` with ``features``.
            T_src_ref: ``(B, K, 4, 4)`` reference-to-source transforms.
            element_normals: ``(B, E, 3)`` unit normals (reference frame).
            element_index: ``(B, h, w)`` at the features' size (``H/4 x W/4``), -1 for none.
            confidence: optional ``(B, 1, h, w)`` pixel confidences ``c_p >= 0``.
            features: optional precomputed ``(B, V, C, h, w)`` features (skips the feature net).
            unit_distances: ``(B, E)`` element distances at camera height 1 (needed by
                ``hypotheses="scale"``, unused otherwise).

        Returns:
            dict: ``prob (B, D, h, w)``, ``element_prob (B, E, D)``, ``element_distance (B, E)`` (m),
            ``element_weight (B, E)`` (summed confidence), ``hypotheses (D,)`` (:meth:`hypotheses`),
            ``element_hypotheses (B, E, D)`` (distances, m), ``pixel_hypotheses`` (``(B, D, h, w)``, or
            ``(1, D, 1, 1)`` when shared), with ``sweep="sphere"`` also ``pixel_range (B, h, w)`` (m),
            with ``hypotheses="scale"`` also ``element_scale (B, E)`` (the regressed scale) and
            ``log_scale_hypotheses (B, E, D)``. With a cascade these are the second stage's (``D = D_2``)
            and ``stage1`` holds the first stage's dict.
        """
        if features is None:
            if images is None or self.feature_net is None:
                raise ValueError("images: needed (with a feature_net) when no features are given")
            check_shape(images, ["B", "V", 3, "H", "W"], "images")
            B, V = images.shape[:2]
            features = self.feature_net(images.flatten(0, 1))
            features = features.reshape(B, V, *features.shape[1:])
        check_shape(features, ["B", "V", self.feature_channels, "h", "w"], "features")
        B, V, C, h, w = features.shape
        if V < 2:
            raise ValueError(f"features: need a reference and at least one source view, got V = {V}")
        check_shape(T_src_ref, [B, V - 1, 4, 4], "T_src_ref")
        check_shape(element_normals, [B, "E", 3], "element_normals")
        check_shape(element_index, [B, h, w], "element_index")
        E = element_normals.shape[1]
        hyp_cfg = self.hypothesis_config
        if hyp_cfg.mode == "scale":
            if unit_distances is None:
                raise ValueError("unit_distances: needed with hypotheses='scale' (the 2D layout's shape)")
            check_shape(unit_distances, [B, E], "unit_distances")
        dtype = features.dtype
        normals_map, _ = element_normal_map(element_normals.to(dtype), element_index)
        bearings = bearing_grid(h, w, device=features.device, dtype=dtype).expand(B, 3, h, w)
        ref, src = features[:, 0], features[:, 1:]
        normals = normals_map if self.sweep == "layout" else None

        def reduce(vol: torch.Tensor, valid: torch.Tensor, _sl: slice) -> torch.Tensor:
            return variance_cost(ref, vol, valid)

        def probabilities(sweep_d: torch.Tensor, regularizer: nn.Module) -> torch.Tensor:
            cost, _valid = sweep_volume(
                src, bearings, normals, sweep_d, T_src_ref.to(dtype), chunk_size=self.chunk_size, reduce=reduce,
                eps=self.eps,
            )  # fmt: skip
            return torch.softmax(regularizer(cost), dim=1)  # (B, D, h, w)

        if hyp_cfg.mode == "scale":
            assert unit_distances is not None  # checked above (scale mode)
            return self._scale_stages(probabilities, element_index, confidence, unit_distances, dtype)
        hyp = hyp_cfg.first_stage(features.device, dtype)
        if self.sweep == "layout" and hyp_cfg.horizontal_d_max is not None:
            hyp_e = hyp_cfg.element_ranges(element_normals.to(dtype))  # (B, E, D)
            pixel_hyp = element_hypothesis_map(hyp_e, element_index)  # (B, D, h, w), 0 off the layout
            pixel_hyp = torch.where(element_index[:, None] >= 0, pixel_hyp, hyp[None, :, None, None])
            sweep_d = pixel_hyp
        else:
            hyp_e = hyp[None, None].expand(B, E, -1)
            pixel_hyp = hyp[None, :, None, None]
            sweep_d = hyp[None].expand(B, -1)
        prob = probabilities(sweep_d, self.regularizer)
        out: dict[str, torch.Tensor] = {"prob": prob, "hypotheses": hyp, "element_hypotheses": hyp_e}
        out["pixel_hypotheses"] = pixel_hyp
        if self.sweep == "layout":
            element_prob, weight = compress_elements(prob, element_index, E, confidence)
            out["element_prob"] = element_prob
            out["element_distance"] = regress_distance(element_prob, hyp_e)
            out["element_weight"] = weight
        else:
            pixel_range = (prob * hyp[None, :, None, None]).sum(1)  # (B, h, w)
            cos = (bearings * normals_map).sum(1)  # (B, h, w); 0 where no element
            plane_d = pixel_range * cos
            conf = prob.new_ones(B, h, w) if confidence is None else confidence.reshape(B, h, w).to(dtype)
            conf = torch.where(cos > self.eps, conf, torch.zeros_like(conf))
            mean_d, weight = element_mean(plane_d, element_index, E, conf)
            out["pixel_range"] = pixel_range
            out["element_distance"] = mean_d
            out["element_weight"] = weight
            out["element_prob"] = compress_elements(prob, element_index, E, conf)[0]
        return out

    def _scale_stages(
        self,
        probabilities: Callable[[torch.Tensor, nn.Module], torch.Tensor],
        element_index: torch.Tensor,
        confidence: torch.Tensor | None,
        unit_distances: torch.Tensor,
        dtype: torch.dtype,
    ) -> dict[str, torch.Tensor]:
        """Scale hypotheses: the first stage and, with a cascade, the second (see :meth:`forward`)."""
        B, E = unit_distances.shape
        cfg = self.hypothesis_config
        scales = cfg.first_stage(unit_distances.device, dtype)
        unit = unit_distances.to(dtype)

        def stage(log_s: torch.Tensor, regularizer: nn.Module) -> dict[str, torch.Tensor]:
            hyp_e = element_scale_hypotheses(unit, log_s.exp())  # (B, E, D) distances
            pixel_hyp = element_hypothesis_map(hyp_e, element_index)  # (B, D, h, w); 0 off the layout
            pixel_hyp = torch.where(element_index[:, None] >= 0, pixel_hyp, torch.ones_like(pixel_hyp))
            prob = probabilities(pixel_hyp, regularizer)
            element_prob, weight = compress_elements(prob, element_index, E, confidence)
            scale = regress_log_scale(element_prob, log_s)
            return {
                "prob": prob,
                "element_prob": element_prob,
                "element_weight": weight,
                "element_scale": scale,
                "element_distance": element_scale_hypotheses(unit, scale[..., None])[..., 0],
                "element_hypotheses": hyp_e,
                "log_scale_hypotheses": log_s,
                "pixel_hypotheses": pixel_hyp,
                "hypotheses": scales,
            }

        first = stage(scales.log()[None, None].expand(B, E, -1), self.regularizer)
        if self.regularizer2 is None:
            return first
        center = first["element_scale"].detach().log()
        window = cascade_log_scales(center, cfg.cascade_window * cfg.log_step, cfg.cascade_num)
        second = stage(window, self.regularizer2)
        second["stage1"] = first  # type: ignore[assignment]
        return second
