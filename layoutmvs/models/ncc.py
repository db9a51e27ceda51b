"""Patch-level image matching of the photometric mode: box filters on panoramas, zero-normalised cross
correlation (NCC) of grey-level patches, and the fused layout-homography warp of grey images.

:func:`ncc_cost` is the reference implementation (any channels, any valid mask);
:func:`ncc_gray` and :class:`GreyWarper` are the fast path that
:func:`~layoutmvs.models.photometric.photometric_element_distances` uses (the warp geometry once per
call, the source patch sums in one padded box filter); tests hold them to the reference.

Shapes: ``B`` batch, ``K`` source views, ``E`` elements, ``D`` hypotheses, ``h x w`` (``w = 2h``) the
element index map.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F

from layoutmvs.geometry.camera import bearing_grid
from layoutmvs.geometry.checks import check_shape
from layoutmvs.geometry.sampling import circular_pad_width
from layoutmvs.geometry.sweep import element_hypothesis_map, element_normal_map

__all__ = [
    "pad_panorama",
    "box_filter",
    "gaussian_blur",
    "patch_pure",
    "check_window",
    "patch_stats",
    "ncc_cost",
    "element_sum",
    "box_sums",
    "patch_all",
    "ncc_gray",
    "GreyWarper",
]


def pad_panorama(x: torch.Tensor, r: int) -> torch.Tensor:
    """Pad ``(N, C, h, w)`` by ``r``: circularly along the width, replicating along the height."""
    if r > x.shape[-1]:
        raise ValueError(f"x: a filter of radius {r} is wider than the map (w = {x.shape[-1]})")
    x = torch.cat([x[..., -r:], x, x[..., :r]], dim=-1)
    return F.pad(x, (0, 0, r, r), mode="replicate")


def box_filter(x: torch.Tensor, window: int) -> torch.Tensor:
    """Mean over ``window x window`` neighbourhoods of panorama maps ``(N, C, h, w)`` -> ``(N, C, h, w)``.

    Circular padding along the width (the seam is no edge), replicate padding along the height.
    Differentiable (the training path's :func:`ncc_cost`); :func:`box_sums` is the same sum by in-place shifted
    additions for the no-grad fast path (:func:`ncc_gray`), checked against this one in the tests.
    """
    check_shape(x, ["N", "C", "h", "w"], "x")
    r = int(window) // 2
    if r == 0:
        return x
    return F.avg_pool2d(pad_panorama(x, r), int(window), stride=1)


def gaussian_blur(x: torch.Tensor, sigma: float) -> torch.Tensor:
    """Gaussian blur of panorama maps ``(N, C, h, w)`` (``sigma`` in pixels; circular along the width,
    replicating along the height).

    Separable, by weighted shifted additions (``2 (2 r + 1)`` passes over the maps, ``r = ceil(3 sigma)``): on
    the CPU far faster than a one-channel ``conv2d`` with a ``1 x (2 r + 1)`` kernel, the same sums to float
    rounding. Differentiable.
    """
    check_shape(x, ["N", "C", "h", "w"], "x")
    if sigma <= 0:
        return x
    r = max(1, int(math.ceil(3.0 * sigma)))
    t = torch.arange(-r, r + 1, dtype=torch.float64)
    k = torch.exp(-0.5 * (t / sigma) ** 2)
    taps = (k / k.sum()).tolist()
    h, w = x.shape[-2:]
    y = pad_panorama(x, r)  # (N, C, h + 2 r, w + 2 r)
    rows: torch.Tensor = y[..., r : r + w] * taps[r]
    for i, c in enumerate(taps):
        if i != r:
            rows.add_(y[..., i : i + w], alpha=c)
    out: torch.Tensor = rows[..., r : r + h, :] * taps[r]
    for i, c in enumerate(taps):
        if i != r:
            out.add_(rows[..., i : i + h, :], alpha=c)
    return out


def patch_pure(index: torch.Tensor, window: int) -> torch.Tensor:
    """``(B, h, w)`` bool: every pixel of the ``window x window`` patch has the centre's element index."""
    r = int(window) // 2
    if r == 0:
        return torch.ones_like(index, dtype=torch.bool)
    f = index.to(torch.float32)[:, None]  # small integers: exact
    hi = F.max_pool2d(pad_panorama(f, r), int(window), stride=1)
    lo = -F.max_pool2d(pad_panorama(-f, r), int(window), stride=1)
    return (hi == lo)[:, 0]


def check_window(window: int) -> None:
    if int(window) < 1 or int(window) % 2 == 0:
        raise ValueError(f"window: expected a positive odd integer, got {window}")


def patch_stats(gray: torch.Tensor, window: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Patch mean and variance (clamped at 0) of ``(N, 1, h, w)`` maps."""
    mean = box_filter(gray, window)
    var = (box_filter(gray * gray, window) - mean * mean).clamp_min(0.0)
    return mean, var


def ncc_cost(
    ref: torch.Tensor,
    warped: torch.Tensor,
    valid: torch.Tensor,
    window: int = 5,
    eps: float = 1e-4,
) -> tuple[torch.Tensor, torch.Tensor]:
    r"""Patch NCC cost of a reference image against warped source views.

    Both images are turned into grey levels (the mean over ``C``); for every pixel and hypothesis
    the zero-normalised cross-correlation of the ``window x window`` patches (box filter, circular
    along the width, replicate along the height) is

    .. math:: \mathrm{NCC} = \frac{E[rs] - E[r]E[s]}{\sqrt{(\mathrm{var}\, r + \epsilon)(\mathrm{var}\, s + \epsilon)}}

    (``eps`` damps low-contrast patches towards 0). A source counts for a pixel only where every
    sample of its patch is valid.

    Args:
        ref: reference image ``(B, C, h, w)``.
        warped: source views sampled at the reference pixels ``(B, K, C, d, h, w)``
            (:func:`~layoutmvs.geometry.sweep.warp_volume`).
        valid: ``(B, K, d, h, w)`` validity of the warped samples.
        window: patch side (odd).
        eps: variance regulariser (grey levels in ``[0, 1]``).

    Returns:
        ``(cost, count)``: ``cost (B, d, h, w)`` = 1 - mean NCC over the valid sources, in
        ``[0, 2]``, 1 where no source is valid; ``count (B, d, h, w)`` the number of valid sources
        (float, integer-valued).
    """
    check_shape(ref, ["B", "C", "h", "w"], "ref")
    B, C, h, w = ref.shape
    check_shape(warped, [B, "K", C, "d", h, w], "warped")
    K, d = warped.shape[1], warped.shape[3]
    check_shape(valid, [B, K, d, h, w], "valid")
    check_window(window)
    r = ref.mean(1, keepdim=True)  # (B, 1, h, w)
    mr, vr = patch_stats(r, window)
    s = warped.mean(2).reshape(B * K * d, 1, h, w)
    ms, vs = patch_stats(s, window)
    rs = box_filter(s * r.expand(B, K * d, h, w).reshape(B * K * d, 1, h, w), window)
    shape = (B, K, d, h, w)
    ms, vs, rs = ms.reshape(shape), vs.reshape(shape), rs.reshape(shape)
    mr, vr = mr.reshape(B, 1, 1, h, w), vr.reshape(B, 1, 1, h, w)
    ncc = ((rs - mr * ms) / torch.sqrt((vr + eps) * (vs + eps))).clamp(-1.0, 1.0)
    if bool(valid.all()):
        patch_ok = torch.ones(shape, dtype=torch.bool, device=ref.device)
    else:  # every sample of the patch is valid
        frac = box_filter(valid.to(ref.dtype).reshape(B * K * d, 1, h, w), window).reshape(shape)
        patch_ok = frac > 1.0 - 0.5 / (window * window)
    count = patch_ok.sum(1).to(ref.dtype)
    total = torch.where(patch_ok, ncc, torch.zeros_like(ncc)).sum(1)
    cost = torch.where(count > 0, 1.0 - total / count.clamp_min(1.0), torch.ones_like(total))
    return cost, count


def element_sum(values: torch.Tensor, index: torch.Tensor, num_elements: int) -> torch.Tensor:
    """Sum ``values (B, D, h, w)`` over each element's pixels -> ``(B, E, D)`` (``index`` -1 pixels must be 0)."""
    B, D = values.shape[:2]
    flat = index.reshape(B, 1, -1).clamp_min(0).expand(B, D, -1)
    out = values.new_zeros(B, D, num_elements)
    out.scatter_add_(2, flat, values.reshape(B, D, -1))
    return out.permute(0, 2, 1)


def box_sums(buf: torch.Tensor, window: int) -> torch.Tensor:
    """Sums over ``window x window`` neighbourhoods of maps ``(..., h, w + 2 r)`` whose middle columns
    ``r : r + w`` hold the maps (``r = window // 2``; the outer columns are filled here, circularly) ->
    ``(..., h, w)``, replicating along the height as :func:`box_filter` pads.

    Separable and by shifted additions (``2 (window - 1)`` passes over the maps): on the CPU about 2.5x
    faster than ``avg_pool2d``'s ``window^2`` reads per output; the sums of 25 values in ``[0, 1]`` in
    float32 differ from ``avg_pool2d``'s by rounding only (~3e-7).
    """
    r = int(window) // 2
    if r == 0:
        return buf.clone()
    w = buf.shape[-1] - 2 * r
    h = buf.shape[-2]
    if r > w:
        raise ValueError(f"x: a filter of radius {r} is wider than the map (w = {w})")
    buf[..., :r] = buf[..., w : w + r]
    buf[..., r + w :] = buf[..., r : 2 * r]
    rows = buf.new_empty(*buf.shape[:-2], h + 2 * r, w)
    mid = rows[..., r : r + h, :]
    torch.add(buf[..., 0:w], buf[..., 1 : w + 1], out=mid)
    for k in range(2, int(window)):
        mid.add_(buf[..., k : k + w])
    rows[..., :r, :] = rows[..., r : r + 1, :]
    rows[..., r + h :, :] = rows[..., r + h - 1 : r + h, :]
    out = rows[..., 0:h, :] + rows[..., 1 : h + 1, :]
    for k in range(2, int(window)):
        out.add_(rows[..., k : k + h, :])
    return out


def patch_all(mask: torch.Tensor, window: int) -> torch.Tensor:
    """``(N, h, w)`` bool: every pixel of the ``window x window`` patch is true (padding as :func:`box_filter`)."""
    r = int(window) // 2
    if r == 0:
        return mask
    f = (~mask).to(torch.float32)[:, None]
    return F.max_pool2d(pad_panorama(f, r), int(window), stride=1)[:, 0] == 0


def ncc_gray(
    r: torch.Tensor,
    mr: torch.Tensor,
    vr: torch.Tensor,
    s: torch.Tensor,
    valid: torch.Tensor | None,
    window: int,
    eps: float,
    pix_ok: torch.Tensor | None = None,
    patch_pix_ok: torch.Tensor | None = None,
) -> tuple[torch.Tensor, torch.Tensor]:
    """:func:`ncc_cost` on grey levels with the reference statistics given (computed once per call).

    Args:
        r, mr, vr: reference grey levels, patch mean and variance, each ``(B, 1, h, w)``.
        s: warped source grey levels ``(B, K, d, h, w)``.
        valid: ``(B, K, d, h, w)`` validity of the warped samples; ``None``: exactly ``pix_ok`` for every source
            and hypothesis (:meth:`GreyWarper.sample`; then ``pix_ok`` and ``patch_pix_ok`` are needed).
        pix_ok, patch_pix_ok: optional ``(B, h, w)``: a per-pixel part of ``valid`` shared by every
            source and hypothesis, and :func:`patch_all` of it. Where ``valid`` is exactly
            ``pix_ok`` everywhere, the patch test is ``patch_pix_ok`` (no box filter of ``valid``).

    Every source and hypothesis at once: ``s``, ``s^2``, ``s r`` (and ``valid`` when needed) are written
    into one width-padded buffer (no stacking copy, ``r`` broadcast, not expanded) and box-summed together
    (:func:`box_sums`); the reference's ``1 / sqrt(var + eps)`` is taken once, not per hypothesis.
    """
    B, K, d, h, w = s.shape
    rad = int(window) // 2
    if valid is None:  # GreyWarper.sample's "exactly pix_ok"
        if pix_ok is None or patch_pix_ok is None:
            raise ValueError("ncc_gray: valid None needs pix_ok and patch_pix_ok")
        all_valid = bool(pix_ok.all())
        shared = not all_valid
    else:
        all_valid = bool(valid.all())
        shared = (
            not all_valid
            and pix_ok is not None
            and patch_pix_ok is not None
            and bool((valid == pix_ok[:, None, None]).all())
        )
    n_maps = 3 if (all_valid or shared) else 4
    buf = s.new_empty(B, K * d, n_maps, h, w + 2 * rad)
    mid = buf[..., rad : rad + w]
    sv = s.reshape(B, K * d, h, w)
    mid[:, :, 0] = sv
    torch.mul(sv, sv, out=mid[:, :, 1])
    torch.mul(sv, r.reshape(B, 1, h, w), out=mid[:, :, 2])
    if n_maps == 4:
        assert valid is not None  # n_maps 4: neither all valid nor shared
        mid[:, :, 3] = valid.reshape(B, K * d, h, w)
    stats = box_sums(buf, window) if rad else buf
    stats = stats.mul_(1.0 / (int(window) ** 2)).reshape(B, K, d, n_maps, h, w)
    ms, ss, rs = stats[:, :, :, 0], stats[:, :, :, 1], stats[:, :, :, 2]
    # ncc = (E[rs] - E[r] E[s]) / sqrt((var s + eps) (var r + eps)), var s = E[s^2] - E[s]^2 clamped at 0
    inv_s = torch.addcmul(ss, ms, ms, value=-1.0).clamp_min_(0.0).add_(eps).rsqrt_()
    inv_r = (vr.reshape(B, 1, 1, h, w) + eps).rsqrt_()
    ncc = torch.addcmul(rs, mr.reshape(B, 1, 1, h, w), ms, value=-1.0).mul_(inv_s).mul_(inv_r).clamp_(-1.0, 1.0)
    if all_valid:
        count = torch.full((B, d, h, w), float(K), dtype=s.dtype, device=s.device)
        total = ncc.sum(1)
    elif shared:  # every sample of the patch is valid where the pixel's patch is: the same for every source
        assert patch_pix_ok is not None  # part of shared
        ok = patch_pix_ok[:, None].expand(B, d, h, w)
        count = ok.to(s.dtype) * float(K)
        total = ncc.sum(1).masked_fill_(~ok, 0.0)
    else:
        patch_ok = stats[:, :, :, 3] > 1.0 - 0.5 / (window * window)
        count = patch_ok.sum(1).to(s.dtype)
        total = ncc.masked_fill_(~patch_ok, 0.0).sum(1)
    cost = torch.where(count > 0, 1.0 - total / count.clamp_min(1.0), torch.ones_like(total))
    return cost, count


class GreyWarper:
    """Layout-homography warp of grey source images, coordinate planes kept apart.

    The same samples as :func:`~layoutmvs.geometry.sweep.layout_homography_grids` followed by
    :func:`~layoutmvs.geometry.sweep.warp_volume` (to float rounding), with fewer temporaries: the
    per-pixel geometry (element normals, rotated bearings, ray-plane cosines) is computed once per
    call instead of once per chunk, the point coordinates are separate contiguous planes (no
    ``(..., 3)`` interleaving), the range test is done on squared norms and the seam wrap of
    :func:`~layoutmvs.geometry.sampling.sample_equirect` is folded into the sampling coordinates.

    ``rows = (lo, hi)``: only the reference rows ``lo:hi`` of the element map ``index`` are warped (the
    outputs and :attr:`pix_ok`, :attr:`index` are ``hi - lo`` rows high); default all.
    """

    def __init__(
        self,
        src: torch.Tensor,
        normals: torch.Tensor,
        index: torch.Tensor,
        T_src_ref: torch.Tensor,
        eps: float = 1e-6,
        min_range: float = 1e-3,
        rows: tuple[int, int] | None = None,
    ) -> None:
        B, K, _, hs, ws = src.shape
        _, h_full, w = index.shape
        lo, hi = (0, h_full) if rows is None else (int(rows[0]), int(rows[1]))
        if not 0 <= lo < hi <= h_full:
            raise ValueError(f"rows: expected 0 <= lo < hi <= {h_full}, got {rows}")
        h = hi - lo
        index = index[:, lo:hi]
        self.B, self.K, self.h, self.w, self.ws = B, K, h, w, ws
        self.index = index
        nmap, mask = element_normal_map(normals, index)  # (B, 3, h, w), (B, h, w)
        grid = bearing_grid(h_full, w, device=normals.device, dtype=normals.dtype)[..., lo:hi, :]
        bearings = grid.expand(B, 3, h, w)
        cos = (bearings * nmap).sum(1)  # (B, h, w)
        hits = cos > eps
        self.inv_cos = torch.where(hits, 1.0 / torch.where(hits, cos, torch.ones_like(cos)), torch.zeros_like(cos))
        self.pix_ok = hits & mask  # (B, h, w)
        R, t = T_src_ref[..., :3, :3], T_src_ref[..., :3, 3]
        self.rot = torch.einsum("bkij,bjhw->bkihw", R, bearings).contiguous()  # (B, K, 3, h, w)
        self.t = t  # (B, K, 3)
        self.min_range2 = float(min_range) ** 2
        self.padded = circular_pad_width(src.reshape(B * K, 1, hs, ws), 1)  # (B K, 1, hs, ws + 2)

    def __call__(self, hyp: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Warped grey levels ``(B, K, d, h, w)`` (0 where invalid) and validity ``(B, K, d, h, w)`` at hypotheses
        ``(B, d)`` shared or ``(B, E, d)`` per element."""
        out, valid = self.sample(hyp)
        if valid is None:
            valid = self.pix_ok[:, None, None].expand(out.shape).clone()
        return out.masked_fill_(~valid, 0.0), valid

    def sample(self, hyp: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor | None]:
        """:meth:`__call__` without the zeros: the warped grey levels (any value where invalid: the NCC's patch
        test drops every patch that holds an invalid sample) and the validity, ``None`` when it is exactly
        :attr:`pix_ok` for every source and hypothesis (no hypothesis at or behind the camera, no point at a
        source camera: the usual case, told apart by two reductions instead of the full mask)."""
        B, K, h, w = self.B, self.K, self.h, self.w
        if hyp.dim() == 3:
            dist = element_hypothesis_map(hyp, self.index)  # (B, d, h, w)
        else:
            dist = hyp[:, :, None, None].expand(B, hyp.shape[1], h, w)
        d = dist.shape[1]
        scale = (dist * self.inv_cos[:, None])[:, None]  # (B, 1, d, h, w)
        rot, t = self.rot[:, :, :, None], self.t[:, :, :, None, None, None]  # (B, K, 3, 1, h, w)
        x = torch.addcmul(t[:, :, 0], scale, rot[:, :, 0])  # (B, K, d, h, w)
        y = torch.addcmul(t[:, :, 1], scale, rot[:, :, 1])
        z = torch.addcmul(t[:, :, 2], scale, rot[:, :, 2])
        rho2 = x * x
        rho2.addcmul_(y, y)
        # sample_equirect's coordinates: x = -theta / pi, into the padded image
        # (theta = atan2 in [-pi, pi], so u = ws (1 - theta / pi) / 2 lies in [0, ws]: its seam wrap needs no
        # remainder, the one padded column each side gives u = 0 and u = ws the same two neighbours)
        ws, pad = self.ws, 1
        theta = torch.atan2(y, x)
        del x, y
        far = torch.addcmul(rho2, z, z) > self.min_range2  # (B, K, d, h, w): no point at a source camera
        valid: torch.Tensor | None = None
        if not bool((hyp > 0).all()):  # a pixel of an element (all of pix_ok's) gets its element's hypothesis
            valid = (dist > 0)[:, None] & self.pix_ok[:, None, None] & far
        elif not bool(far.all()):
            valid = self.pix_ok[:, None, None] & far
        del far
        phi = torch.atan2(z, rho2.add_(1e-24).sqrt_())
        del z, rho2
        scale_x = 2.0 / (ws + 2 * pad)
        u = theta.mul_(-0.5 * ws / math.pi * scale_x).add_((0.5 * ws + pad) * scale_x - 1.0)
        grid = torch.stack([u, phi.mul_(-2.0 / math.pi)], dim=-1)
        out = F.grid_sample(
            self.padded, grid.reshape(B * K, d * h, w, 2), mode="bilinear", padding_mode="border", align_corners=False
        ).reshape(B, K, d, h, w)
        return out, valid
