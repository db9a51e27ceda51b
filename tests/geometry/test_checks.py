"""The argument checks: they name the argument, and cost no graph break under torch.compile."""

from __future__ import annotations

import pytest
import torch
from geometry_base import BaseTester

from layoutmvs.geometry import check_equirect_size, check_floating, check_se3, check_shape, check_unit, se3_exp

BATCH_SIZES = [1, 2, 5]


def _compiled_check(check, *args):
    """A compiled function that runs ``check`` and returns a tensor (dynamo needs an output)."""

    def fn(x):
        check(x, *args)
        return x * 2

    return fn


class TestCheckShape(BaseTester):
    no_gradient = "a check returns nothing: nothing to differentiate"

    op = staticmethod(check_shape)

    def test_smoke(self, device, dtype):
        x = torch.zeros(2, 3, 4, device=device, dtype=dtype)
        check_shape(x, ["B", 3, None], "x")
        check_shape(x, ["*", 4], "x")
        check_shape(x, ["*", 2, 3, 4], "x")

    @pytest.mark.parametrize("batch_size", BATCH_SIZES)
    def test_cardinality(self, batch_size, device, dtype):
        check_shape(torch.zeros(batch_size, 5, 3, device=device, dtype=dtype), ["B", "N", 3], "x")
        check_shape(torch.zeros(batch_size, 2, 5, 3, device=device, dtype=dtype), ["*", 3], "x")

    def test_exception(self):
        with pytest.raises(ValueError, match=r"x: expected shape \(B, 3\), got \(2, 4\)"):
            check_shape(torch.zeros(2, 4), ["B", 3], "x")
        with pytest.raises(ValueError, match=r"x: expected shape \(\*, 2, 3\)"):
            check_shape(torch.zeros(3), ["*", 2, 3], "x")
        with pytest.raises(ValueError, match="x: expected shape"):
            check_shape(torch.zeros(2, 3, 1), ["B", 3], "x")
        with pytest.raises(TypeError, match="x: expected a torch.Tensor, got list"):
            check_shape([1, 2], ["B"], "x")  # type: ignore[arg-type]

    def test_dynamo(self, device, dtype):
        self.check_compiled(_compiled_check(check_shape, ["B", 3], "x"), torch.zeros(2, 3, device=device, dtype=dtype))


class TestCheckFloating(BaseTester):
    no_gradient = "a check returns nothing: nothing to differentiate"

    op = staticmethod(check_floating)

    def test_smoke(self, device, dtype):
        check_floating(torch.zeros(2, device=device, dtype=dtype), "x")

    @pytest.mark.parametrize("batch_size", BATCH_SIZES)
    def test_cardinality(self, batch_size, device, dtype):
        check_floating(torch.zeros(batch_size, 3, device=device, dtype=dtype), "x")

    def test_exception(self):
        for bad in (torch.int64, torch.int32, torch.uint8, torch.bool):
            with pytest.raises(TypeError, match=f"x: expected a floating-point tensor, got {bad}"):
                check_floating(torch.zeros(2, dtype=bad), "x")
        with pytest.raises(TypeError, match="x: expected a torch.Tensor"):
            check_floating(1.0, "x")

    def test_dynamo(self, device, dtype):
        self.check_compiled(_compiled_check(check_floating, "x"), torch.zeros(2, 3, device=device, dtype=dtype))


class TestCheckEquirectSize(BaseTester):
    no_gradient = "a check returns nothing: nothing to differentiate"

    op = staticmethod(check_equirect_size)

    def test_smoke(self, device, dtype):
        check_equirect_size(8, 16)
        check_equirect_size(torch.tensor(8), torch.tensor(16))  # sizes read off tensors work too

    @pytest.mark.parametrize("height", [1, 3, 256])
    def test_cardinality(self, height, device, dtype):
        check_equirect_size(height, 2 * height)

    def test_exception(self):
        with pytest.raises(ValueError, match="image: an equirectangular panorama must be 2:1"):
            check_equirect_size(8, 8)
        with pytest.raises(ValueError, match="feats: size must be positive"):
            check_equirect_size(0, 0, "feats")

    def test_dynamo(self, device, dtype):
        def fn(x):
            check_equirect_size(x.shape[-2], x.shape[-1], "x")
            return x + 1

        self.check_compiled(fn, torch.zeros(1, 4, 8, device=device, dtype=dtype))


class TestCheckSe3(BaseTester):
    no_gradient = "a check returns nothing: nothing to differentiate"

    op = staticmethod(check_se3)

    def test_smoke(self, device, dtype):
        check_se3(torch.eye(4, device=device, dtype=dtype), "T")

    @pytest.mark.parametrize("batch_size", BATCH_SIZES)
    def test_cardinality(self, batch_size, device, dtype):
        T = se3_exp(torch.randn(batch_size * 2, 6, dtype=torch.float64)).reshape(batch_size, 2, 4, 4)
        check_se3(T.to(device, dtype), "T")
        check_se3(torch.zeros(0, 4, 4, device=device, dtype=dtype), "T")  # empty: nothing to check

    def test_exception(self):
        test_check_se3_rejects_and_names_argument()

    def test_dynamo(self, device, dtype):
        # The value checks are skipped while compiling (no graph break); the shape check still runs.
        fn = _compiled_check(check_se3, "T")
        self.check_compiled(fn, torch.eye(4, device=device, dtype=dtype)[None])
        with pytest.raises(Exception, match="T: expected shape"):
            torch.compile(fn, backend="eager", fullgraph=True)(torch.eye(3, device=device, dtype=dtype))


def test_check_se3_rejects_and_names_argument():
    good = torch.eye(4)
    check_se3(good, "pose")
    scaled = good.clone()
    scaled[0, 0] = 1.1
    with pytest.raises(ValueError, match="pose: not an SE\\(3\\) pose: rotation block is not orthonormal"):
        check_se3(scaled, "pose")
    mirror = torch.diag(torch.tensor([1.0, -1.0, 1.0, 1.0]))
    with pytest.raises(ValueError, match="pose: .*determinant"):
        check_se3(mirror, "pose")
    last = good.clone()
    last[3, 0] = 0.5
    with pytest.raises(ValueError, match="pose: .*last row"):
        check_se3(last, "pose")
    with pytest.raises(ValueError, match="pose: expected shape"):
        check_se3(torch.eye(3), "pose")
    nan = good.clone()
    nan[0, 3] = float("nan")
    with pytest.raises(ValueError, match="pose: pose contains NaN"):
        check_se3(nan, "pose")
    with pytest.raises(TypeError, match="pose"):
        check_se3(torch.eye(4, dtype=torch.int64), "pose")


class TestCheckUnit(BaseTester):
    no_gradient = "a check returns nothing: nothing to differentiate"

    op = staticmethod(check_unit)

    def test_smoke(self, device, dtype):
        check_unit(torch.tensor([[0.0, 0.0, 1.0], [0.6, 0.8, 0.0]], device=device, dtype=dtype), "n")

    @pytest.mark.parametrize("batch_size", BATCH_SIZES)
    def test_cardinality(self, batch_size, device, dtype):
        n = torch.nn.functional.normalize(torch.randn(batch_size, 4, 3, dtype=torch.float64), dim=-1)
        check_unit(n.to(device, dtype), "n")
        check_unit(n.transpose(1, 2).to(device, dtype), "n", dim=1)

    def test_exception(self):
        with pytest.raises(ValueError, match="n: expected unit vectors"):
            check_unit(torch.tensor([[0.0, 0.0, 2.0]]), "n")
        with pytest.raises(ValueError, match="n: expected unit vectors"):
            check_unit(torch.tensor([[0.0, 0.0, float("nan")]]), "n")
        with pytest.raises(TypeError, match="n: expected a floating-point tensor"):
            check_unit(torch.tensor([[0, 0, 1]]), "n")

    def test_dynamo(self, device, dtype):
        self.check_compiled(_compiled_check(check_unit, "n"), torch.eye(3, device=device, dtype=dtype))
