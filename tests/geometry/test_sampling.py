"""Seam-correct sampling, checked against hand-computed bilinear blends, and the per-op contract."""

from __future__ import annotations

import math

import pytest
import torch
from geometry_base import BaseTester, assert_close

from layoutmvs.geometry import circular_pad_width, pixel_to_normalized, resize_equirect, sample_equirect
from layoutmvs.geometry.sampling import pad_equirect, sample_padded_equirect

H, W = 8, 16


def _grid_at(uv: torch.Tensor) -> torch.Tensor:
    """(N, 2) pixel coords -> (1, 1, N, 2) normalised grid."""
    return pixel_to_normalized(uv, H, W)[None, None]


def test_seam_blends_last_and_first_column(dtype):
    img = torch.arange(W, dtype=dtype).repeat(1, 1, H, 1)  # value = column index
    # u = 0.25 lies between the centre of column W-1 (u = -0.5 == W - 0.5) and column 0 (u = 0.5).
    uv = torch.tensor([[0.25, 4.0], [W - 0.25, 4.0], [0.5, 4.0], [10.25, 4.0]], dtype=dtype)
    out = sample_equirect(img, _grid_at(uv))[0, 0, 0]
    # hand: 0.25 of the way back from col 0 to col W-1 -> 0.75*0 + 0.25*(W-1)
    expected = torch.tensor([0.25 * (W - 1), 0.75 * (W - 1), 0.0, 0.75 * 10 + 0.25 * 9], dtype=dtype)
    assert_close(out, expected, low_tolerance=dtype in (torch.float16, torch.bfloat16))  # half: coordinates round


def test_continuity_across_seam(dtype):
    BaseTester.skip_low_precision(dtype, "u + W is not exactly representable next to u in half precision")
    # A smooth periodic function of longitude, sampled densely across the seam.
    u = torch.arange(W, dtype=dtype) + 0.5
    theta = math.pi * (1 - 2 * u / W)
    img = torch.cos(theta).repeat(1, 1, H, 1)
    us = torch.linspace(-2.0, 2.0, 81, dtype=dtype)  # crosses u = 0 (== W)
    uv = torch.stack([us, torch.full_like(us, 4.0)], -1)
    out = sample_equirect(img, _grid_at(uv))[0, 0, 0]
    steps = (out[1:] - out[:-1]).abs()
    assert steps.max() < 0.05  # no jump at the seam (a border-padded sampler jumps by ~0.2 there)
    # Samples at u and u + W coincide.
    out_shift = sample_equirect(img, _grid_at(uv + torch.tensor([W, 0.0], dtype=dtype)))[0, 0, 0]
    torch.testing.assert_close(out, out_shift)


def test_matches_grid_sample_inside(dtype):
    img = torch.randn(2, 3, H, W, dtype=dtype)
    uv = torch.rand(2, 5, 7, 2, dtype=dtype) * torch.tensor([W - 2, H - 2], dtype=dtype) + 1.0
    g = pixel_to_normalized(uv, H, W)
    ours = sample_equirect(img, g)
    ref = torch.nn.functional.grid_sample(img, g, align_corners=False)
    assert_close(ours, ref, low_tolerance=dtype in (torch.float16, torch.bfloat16))
    assert ours.shape == (2, 3, 5, 7)


@pytest.mark.parametrize("mode", ["nearest", "bicubic"])
def test_other_modes_wrap(mode):
    img = torch.arange(W, dtype=torch.float64).repeat(1, 1, H, 1)
    uv = torch.tensor([[W + 3.5, 4.0]], dtype=torch.float64)  # same as u = 3.5
    out = sample_equirect(img, _grid_at(uv), mode=mode)
    assert out.item() == pytest.approx(3.0)


def test_gradcheck():
    img = torch.randn(1, 2, H, W, dtype=torch.float64, requires_grad=True)
    uv = torch.tensor([[[0.3, 3.2], [15.9, 5.1], [7.3, 2.2]]], dtype=torch.float64)
    grid = pixel_to_normalized(uv, H, W)[:, None].clone().requires_grad_(True)
    assert torch.autograd.gradcheck(sample_equirect, (img, grid))


def test_circular_pad():
    x = torch.arange(W, dtype=torch.float32).repeat(1, 1, H, 1)
    p = circular_pad_width(x, 2)
    assert p.shape == (1, 1, H, W + 4)
    assert p[0, 0, 0, :3].tolist() == [W - 2, W - 1, 0]
    assert p[0, 0, 0, -3:].tolist() == [W - 1, 0, 1]
    with pytest.raises(ValueError, match="pad"):
        circular_pad_width(x, W + 1)


def test_bad_input():
    img = torch.zeros(1, 1, H, W)
    with pytest.raises(ValueError, match="image"):
        sample_equirect(torch.zeros(H, W), torch.zeros(1, 1, 1, 2))
    with pytest.raises(ValueError, match="grid"):
        sample_equirect(img, torch.zeros(1, 1, 1, 3))
    with pytest.raises(ValueError, match="grid"):
        sample_equirect(img, torch.zeros(2, 1, 1, 2))
    with pytest.raises(ValueError, match="mode"):
        sample_equirect(img, torch.zeros(1, 1, 1, 2), mode="lanczos")
    with pytest.raises(ValueError, match="image: an equirectangular panorama must be 2:1"):
        sample_equirect(torch.zeros(1, 1, H, H), torch.zeros(1, 1, 1, 2))
    with pytest.raises(ValueError, match="dtype"):
        sample_equirect(img, torch.zeros(1, 1, 1, 2, dtype=torch.float64))


BATCH_SIZES = [1, 2, 5]


class TestCircularPadWidth(BaseTester):
    op = staticmethod(circular_pad_width)

    def test_smoke(self, device, dtype):
        x = torch.arange(W, device=device).to(dtype).repeat(1, 1, H, 1)
        p = circular_pad_width(x, 1)
        assert p.shape == (1, 1, H, W + 2) and p.dtype == dtype
        assert p[0, 0, 0, 0] == W - 1 and p[0, 0, 0, -1] == 0
        assert circular_pad_width(x, 0) is x

    @pytest.mark.parametrize("batch_size", BATCH_SIZES)
    def test_cardinality(self, batch_size, device, dtype):
        x = torch.randn(batch_size, 3, H, W, device=device, dtype=dtype)
        p = circular_pad_width(x, 3)
        assert p.shape == (batch_size, 3, H, W + 6)
        assert torch.equal(p[..., 3:-3], x)

    def test_exception(self):
        x = torch.zeros(1, 1, H, W)
        with pytest.raises(ValueError, match="pad: must be in"):
            circular_pad_width(x, -1)
        with pytest.raises(ValueError, match="x: expected shape"):
            circular_pad_width(torch.zeros(H, W), 1)
        with pytest.raises(TypeError, match="x: expected a torch.Tensor"):
            circular_pad_width([[0.0]], 1)  # type: ignore[arg-type]

    def test_gradcheck(self, device):
        self.gradcheck(lambda x: circular_pad_width(x, 2), (torch.randn(1, 2, 3, 6, device=device),))

    def test_dynamo(self, device, dtype):
        self.check_compiled(circular_pad_width, torch.randn(2, 3, H, W, device=device, dtype=dtype), 2)


class TestSampleEquirect(BaseTester):
    op = staticmethod(sample_equirect)

    def test_smoke(self, device, dtype):
        img = torch.arange(W, device=device).to(dtype).repeat(1, 1, H, 1)
        uv = torch.tensor([[W + 3.5, 4.0]], device=device, dtype=dtype)  # same as u = 3.5: column 3
        out = sample_equirect(img, pixel_to_normalized(uv, H, W)[None, None])
        self.assert_close(out, torch.tensor([[[[3.0]]]], device=device, dtype=dtype))

    @pytest.mark.parametrize("batch_size", BATCH_SIZES)
    @pytest.mark.parametrize("mode", ["bilinear", "nearest", "bicubic"])
    def test_cardinality(self, batch_size, mode, device, dtype):
        img = torch.randn(batch_size, 3, H, W, device=device, dtype=dtype)
        grid = torch.rand(batch_size, 5, 7, 2, device=device, dtype=dtype) * 4 - 2  # x beyond [-1, 1) wraps
        out = sample_equirect(img, grid, mode=mode)
        assert out.shape == (batch_size, 3, 5, 7) and out.dtype == dtype

    def test_exception(self):
        test_bad_input()
        with pytest.raises(TypeError, match="image: expected a floating-point tensor"):
            sample_equirect(torch.zeros(1, 1, H, W, dtype=torch.int64), torch.zeros(1, 1, 1, 2))

    def test_gradcheck(self, device):
        img = torch.randn(1, 2, H, W, device=device)
        uv = torch.tensor([[[0.3, 3.2], [15.9, 5.1], [7.3, 2.2]]], device=device)
        self.gradcheck(sample_equirect, (img, pixel_to_normalized(uv, H, W)[:, None]))
        self.gradcheck(
            lambda i, g: sample_equirect(i, g, mode="bicubic"), (img, pixel_to_normalized(uv, H, W)[:, None])
        )

    def test_dynamo(self, device, dtype):
        img = torch.randn(2, 3, H, W, device=device, dtype=dtype)
        self.check_compiled(sample_equirect, img, torch.rand(2, 4, 5, 2, device=device, dtype=dtype) * 2 - 1)


class TestResizeEquirect(BaseTester):
    op = staticmethod(resize_equirect)

    def test_smoke(self, device, dtype):
        self.skip_low_precision(dtype, "interpolate's antialias kernels are float32/float64 on the CPU")
        x = torch.rand(1, 3, 16, 32, device=device, dtype=dtype)
        assert resize_equirect(x, 16) is x
        half = resize_equirect(x, 8)  # a whole factor: area averaging, checked against a reshape mean
        want = x.reshape(1, 3, 8, 2, 16, 2).mean(dim=(3, 5))
        self.assert_close(half, want)
        odd = resize_equirect(x, 6)  # not a whole factor: anti-aliased bilinear, a mean-preserving blur
        assert odd.shape == (1, 3, 6, 12) and odd.dtype == dtype
        self.assert_close(odd.mean(), x.mean(), rtol=0.05, atol=0.05)
        up = resize_equirect(x, 32)
        assert up.shape == (1, 3, 32, 64)

    @pytest.mark.parametrize("batch_size", BATCH_SIZES)
    def test_cardinality(self, batch_size, device, dtype):
        self.skip_low_precision(dtype, "interpolate's antialias kernels are float32/float64 on the CPU")
        x = torch.rand(batch_size, 2, 16, 32, device=device, dtype=dtype)
        y = resize_equirect(x, 6)
        assert y.shape == (batch_size, 2, 6, 12)
        self.assert_close(y[-1:], resize_equirect(x[-1:], 6))

    def test_exception(self):
        with pytest.raises(ValueError, match="image: expected shape"):
            resize_equirect(torch.zeros(16, 32), 8)
        with pytest.raises(ValueError, match="image"):
            resize_equirect(torch.zeros(1, 3, 16, 30), 8)
        with pytest.raises(ValueError, match="floating dtype"):
            resize_equirect(torch.zeros(1, 3, 16, 32, dtype=torch.uint8), 8)
        with pytest.raises(ValueError, match="height"):
            resize_equirect(torch.zeros(1, 3, 16, 32), 0)

    def test_gradcheck(self, device):
        self.gradcheck(lambda x: resize_equirect(x, 4), (torch.rand(1, 1, 8, 16, device=device),))

    def test_dynamo(self, device, dtype):
        self.skip_low_precision(dtype, "interpolate's antialias kernels are float32/float64 on the CPU")
        self.check_compiled(resize_equirect, torch.rand(2, 3, 16, 32, device=device, dtype=dtype), 8)


def _hand_bilinear(img: torch.Tensor, u: float, v: float) -> torch.Tensor:
    """Bilinear blend at pixel coordinates (u, v) by hand: centres at +0.5, columns wrap, rows clamp."""
    x, y = u - 0.5, min(max(v - 0.5, 0.0), H - 1.0)
    j0, i0 = math.floor(x), min(math.floor(y), H - 2)
    fx, fy = x - j0, y - i0
    j0, j1 = j0 % W, (j0 + 1) % W
    top = img[..., i0, j0] * (1 - fx) + img[..., i0, j1] * fx
    bottom = img[..., i0 + 1, j0] * (1 - fx) + img[..., i0 + 1, j1] * fx
    return top * (1 - fy) + bottom * fy


class TestSamplePaddedEquirect(BaseTester):
    op = staticmethod(sample_padded_equirect)

    def test_smoke(self, device, dtype):
        img = torch.randn(1, 2, H, W, device=device, dtype=dtype)
        uv = [(0.2, 0.1), (15.8, 7.9), (7.3, 3.6), (-3.1, 4.4)]
        grid = _grid_at(torch.tensor(uv, device=device, dtype=dtype))
        out = sample_padded_equirect(pad_equirect(img), grid)
        want = torch.stack([_hand_bilinear(img, u, v) for u, v in uv], dim=-1)[:, :, None]
        self.assert_close(out, want)

    @pytest.mark.parametrize("batch_size", BATCH_SIZES)
    @pytest.mark.parametrize("mode", ["bilinear", "nearest", "bicubic"])
    def test_cardinality(self, batch_size, mode, device, dtype):
        img = torch.randn(batch_size, 3, H, W, device=device, dtype=dtype)
        grid = torch.rand(batch_size, 5, 7, 2, device=device, dtype=dtype) * 4 - 2
        padded = pad_equirect(img, mode)
        assert padded.shape == (batch_size, 3, H, W + 2 * (2 if mode == "bicubic" else 1))
        out = sample_padded_equirect(padded, grid, mode)
        assert out.shape == (batch_size, 3, 5, 7) and out.dtype == dtype
        self.assert_close(out, sample_equirect(img, grid, mode))

    def test_exception(self):
        img = torch.zeros(1, 1, H, W)
        with pytest.raises(ValueError, match="mode"):
            pad_equirect(img, "area")
        with pytest.raises(ValueError, match="mode"):
            sample_padded_equirect(pad_equirect(img), torch.zeros(1, 1, 1, 2), "area")
        with pytest.raises(ValueError, match="unpadded width"):  # padded for bicubic, read as bilinear
            sample_padded_equirect(pad_equirect(img, "bicubic"), torch.zeros(1, 1, 1, 2))
        with pytest.raises(ValueError, match="dtype"):
            sample_padded_equirect(pad_equirect(img), torch.zeros(1, 1, 1, 2, dtype=torch.float64))
        with pytest.raises(ValueError):
            pad_equirect(torch.zeros(1, 1, H, H))

    def test_gradcheck(self, device):
        img = torch.randn(1, 2, H, W, device=device)
        uv = torch.tensor([[[0.3, 3.2], [15.9, 5.1], [7.3, 2.2]]], device=device)
        self.gradcheck(lambda i, g: sample_padded_equirect(pad_equirect(i), g), (img, _grid_at(uv[0])))

    def test_dynamo(self, device, dtype):
        padded = pad_equirect(torch.randn(2, 3, H, W, device=device, dtype=dtype))
        self.check_compiled(sample_padded_equirect, padded, torch.rand(2, 4, 5, 2, device=device, dtype=dtype) * 2 - 1)


class TestPadEquirect(BaseTester):
    op = staticmethod(pad_equirect)

    def test_smoke(self, device, dtype):
        x = torch.arange(W, device=device).to(dtype).repeat(1, 1, H, 1)
        p = pad_equirect(x)  # bilinear: one column each side, the other edge's
        assert p.shape == (1, 1, H, W + 2) and p.dtype == dtype
        assert p[0, 0, 0, 0] == W - 1 and p[0, 0, 0, -1] == 0
        q = pad_equirect(x, "bicubic")  # two each side
        assert q.shape == (1, 1, H, W + 4) and q[0, 0, 0, :2].tolist() == [W - 2, W - 1]

    @pytest.mark.parametrize("batch_size", BATCH_SIZES)
    @pytest.mark.parametrize("mode", ["bilinear", "nearest", "bicubic"])
    def test_cardinality(self, batch_size, mode, device, dtype):
        x = torch.randn(batch_size, 3, H, W, device=device, dtype=dtype)
        pad = 2 if mode == "bicubic" else 1
        p = pad_equirect(x, mode)
        assert p.shape == (batch_size, 3, H, W + 2 * pad) and torch.equal(p[..., pad:-pad], x)

    def test_exception(self):
        with pytest.raises(ValueError, match="mode"):
            pad_equirect(torch.zeros(1, 1, H, W), "area")
        with pytest.raises(ValueError):
            pad_equirect(torch.zeros(1, 1, H, H))  # not 2:1
        with pytest.raises(ValueError, match="image: expected shape"):
            pad_equirect(torch.zeros(H, W))

    def test_gradcheck(self, device):
        self.gradcheck(pad_equirect, (torch.randn(1, 2, 3, 6, device=device),))

    def test_dynamo(self, device, dtype):
        self.check_compiled(pad_equirect, torch.randn(2, 3, H, W, device=device, dtype=dtype))
