"""The vectorised NCC of the photometric cost volume (:func:`ncc_gray`, :func:`box_sums`) against a direct
computation: per source and hypothesis, every patch read pixel by pixel in float64 (numpy, no box filter)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from layoutmvs.models.ncc import box_sums, ncc_gray, patch_all, patch_stats
from layoutmvs.models.photometric import weighted_rows


def _direct_ncc_cost(r: np.ndarray, s: np.ndarray, valid: np.ndarray, window: int, eps: float):
    """``r (h, w)``, ``s``/``valid (K, d, h, w)`` -> ``(cost (d, h, w), count (d, h, w))``, one hypothesis,
    one source, one pixel at a time: the patch's pixels (circular along the width, the nearest row along
    the height), their means and variances, the NCC, the sources whose whole patch is valid."""
    K, d, h, w = s.shape
    rad = window // 2
    cost = np.ones((d, h, w))
    count = np.zeros((d, h, w))
    rows = np.arange(h)
    cols = np.arange(w)
    for j in range(d):
        for y in range(h):
            py = np.clip(rows[y] + np.arange(-rad, rad + 1), 0, h - 1)
            for x in range(w):
                px = (cols[x] + np.arange(-rad, rad + 1)) % w
                rp = r[np.ix_(py, px)].ravel()
                total, n = 0.0, 0
                for k in range(K):
                    if not valid[k, j][np.ix_(py, px)].all():
                        continue
                    sp = s[k, j][np.ix_(py, px)].ravel()
                    cov = (rp * sp).mean() - rp.mean() * sp.mean()
                    vr, vs = max(rp.var(), 0.0), max((sp * sp).mean() - sp.mean() ** 2, 0.0)
                    total += float(np.clip(cov / np.sqrt((vr + eps) * (vs + eps)), -1.0, 1.0))
                    n += 1
                if n:
                    cost[j, y, x] = 1.0 - total / n
                count[j, y, x] = n
    return cost, count


def _inputs(seed: int, K: int = 2, d: int = 3, h: int = 8, w: int = 16):
    gen = torch.Generator().manual_seed(seed)
    r = torch.rand(1, 1, h, w, generator=gen)
    # sources: the reference shifted and noised (correlated), one flat patch (low contrast)
    s = (0.7 * r[:, None].roll(1, -1) + 0.3 * torch.rand(1, K, d, h, w, generator=gen)).clamp(0, 1)
    s[..., :2, :3] = 0.5
    return r, s


@pytest.mark.parametrize("window", [1, 3, 5])
@pytest.mark.parametrize("mask", ["all", "shared", "mixed"])
def test_ncc_gray_equals_a_direct_per_hypothesis_computation(window, mask):
    r, s = _inputs(window)
    B, K, d, h, w = s.shape
    pix_ok = torch.ones(B, h, w, dtype=torch.bool)
    valid = torch.ones(B, K, d, h, w, dtype=torch.bool)
    if mask in ("shared", "mixed"):
        pix_ok[:, 5:, 10:] = False  # e.g. pixels outside the layout's elements
        valid = valid & pix_ok[:, None, None]
    if mask == "mixed":  # one source loses a column at one hypothesis only: not shared
        valid[:, 1, 2, :, 4] = False
    s = s.masked_fill(~valid, 0.0)
    mr, vr = patch_stats(r, window)
    eps = 1e-4
    cost, count = ncc_gray(r, mr, vr, s, valid, window, eps, pix_ok, patch_all(pix_ok, window))
    want_cost, want_count = _direct_ncc_cost(
        r[0, 0].double().numpy(), s[0].double().numpy(), valid[0].numpy(), window, eps
    )
    assert np.array_equal(count[0].numpy(), want_count)
    # float32 sums against float64: low-contrast patches (var ~ eps) amplify the rounding most (the
    # reference path ncc_cost lies as far, tests/models/test_photometric.py)
    np.testing.assert_allclose(cost[0].numpy(), want_cost, atol=1e-3)
    assert (want_count < K).any() if mask != "all" else (want_count == K).all()


def test_box_sums_equals_direct_patch_sums():
    gen = torch.Generator().manual_seed(3)
    maps = torch.rand(2, 3, 6, 10, generator=gen)
    for window in (1, 3, 5):
        rad = window // 2
        buf = torch.zeros(2, 3, 6, 10 + 2 * rad)
        buf[..., rad : rad + 10] = maps
        got = box_sums(buf, window)
        m = maps.double().numpy()
        want = np.zeros_like(m)
        for y in range(6):
            for x in range(10):
                py = np.clip(np.arange(y - rad, y + rad + 1), 0, 5)
                px = np.arange(x - rad, x + rad + 1) % 10
                want[..., y, x] = m[..., py[:, None], px[None, :]].sum((-2, -1))
        np.testing.assert_allclose(got.numpy(), want, atol=1e-5)


def test_box_sums_refuses_a_window_wider_than_the_map():
    with pytest.raises(ValueError, match="wider than the map"):
        box_sums(torch.zeros(1, 2, 2 + 6), 7)


def test_weighted_rows_spans_the_weighted_rows_and_half_a_window():
    weight = torch.zeros(2, 20, 40)
    assert weighted_rows(weight, 5) is None
    weight[1, 6, 3] = 0.5
    weight[0, 11, 30] = 1.0
    assert weighted_rows(weight, 5) == (4, 14)
    assert weighted_rows(weight, 1) == (6, 12)
    weight[0, 0, 0] = weight[0, 19, 0] = 1.0
    assert weighted_rows(weight, 5) == (0, 20)  # clipped to the map


@pytest.mark.parametrize("sigma", [1.0, 2.0])
def test_gaussian_blur_equals_scipys_separable_filter(sigma):
    """Circular along the width, the nearest row along the height, truncated at 3 sigma (scipy's radius
    ``int(3 sigma + 0.5)`` equals ``ceil(3 sigma)`` for these sigmas), in float64."""
    from scipy import ndimage

    from layoutmvs.models.ncc import gaussian_blur

    g = torch.Generator().manual_seed(3)
    x = torch.rand(2, 3, 16, 32, generator=g, dtype=torch.float64)
    want = ndimage.gaussian_filter1d(x.numpy(), sigma, axis=-1, mode="wrap", truncate=3.0)
    want = ndimage.gaussian_filter1d(want, sigma, axis=-2, mode="nearest", truncate=3.0)
    got = gaussian_blur(x, sigma)
    assert got.shape == x.shape and got.dtype == x.dtype
    np.testing.assert_allclose(got.numpy(), want, atol=1e-12)
    assert gaussian_blur(x, 0.0) is x


def test_gaussian_blur_is_differentiable():
    from layoutmvs.models.ncc import gaussian_blur

    x = torch.rand(1, 1, 8, 16, dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(lambda t: gaussian_blur(t, 1.0), (x,))
