"""Shared base of the geometry tests, in the spirit of kornia's ``BaseTester``.

* :func:`assert_close`: ``torch.testing.assert_close`` with tolerances chosen by the dtype of the
  result (:data:`TOLERANCES`), so one test body serves float16 to float64.
* :func:`gradcheck`: ``torch.autograd.gradcheck`` in float64 (inputs are cast), for the
  differentiable arguments only.
* :func:`compile_fullgraph` / :func:`graph_breaks`: ``torch.compile(..., fullgraph=True)`` with a
  cheap backend (``eager``: dynamo only, no code generation, fast on a CPU) and its equality with
  eager mode; ``torch._dynamo.explain``'s graph-break count.
* :class:`BaseTester`: one test class per public op with the methods every op must provide
  (``test_smoke``, ``test_cardinality``, ``test_exception``, ``test_gradcheck``, ``test_dynamo``);
  a subclass that forgets one fails. ``test_api.py`` checks that every name exported by
  :mod:`layoutmvs.geometry` has its tester.

``device`` and ``dtype`` arguments come from ``--device`` / ``--dtype`` (``conftest.py``).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import pytest
import torch

#: (rtol, atol) per result dtype. float32/float64 are torch.testing's own defaults (so a test moved onto
#: the base is not looser than before); the half types are for coordinates of a few units (pixels of
#: small test images, metres), where one float16 ulp at 16 is 0.016.
TOLERANCES: dict[torch.dtype, tuple[float, float]] = {
    torch.float16: (1e-2, 1e-2),
    torch.bfloat16: (5e-2, 5e-2),
    torch.float32: (1.3e-6, 1e-5),
    torch.float64: (1e-7, 1e-7),
}
LOW_PRECISION = (torch.float16, torch.bfloat16)


def tolerance(dtype: torch.dtype) -> tuple[float, float]:
    """``(rtol, atol)`` for results of ``dtype`` (float32's for non-floating results)."""
    return TOLERANCES.get(dtype, TOLERANCES[torch.float32])


def assert_close(
    actual: Any,
    expected: Any,
    rtol: float | None = None,
    atol: float | None = None,
    low_tolerance: bool = False,
    **kwargs: Any,
) -> None:
    """``torch.testing.assert_close`` with the tolerances of ``actual``'s dtype.

    Args:
        actual, expected: tensors (or nested tuples/lists of them, or numbers).
        rtol, atol: override the dtype's tolerances (give both or neither).
        low_tolerance: for ill-conditioned results: ten times the dtype's tolerances.
        kwargs: passed on (``check_dtype``, ``equal_nan``, ...).
    """
    if (rtol is None) != (atol is None):
        raise ValueError("give both rtol and atol, or neither")
    if rtol is None:
        ref = actual
        while isinstance(ref, (tuple, list)) and ref:
            ref = ref[0]
        rtol, atol = tolerance(ref.dtype) if isinstance(ref, torch.Tensor) else TOLERANCES[torch.float64]
        if low_tolerance:
            rtol, atol = 10 * rtol, 10 * atol
    torch.testing.assert_close(actual, expected, rtol=rtol, atol=atol, **kwargs)


def gradcheck(
    func: Callable[..., Any],
    inputs: Any,
    *,
    requires_grad: Sequence[bool] | None = None,
    fast_mode: bool = False,
    **kwargs: Any,
) -> bool:
    """``torch.autograd.gradcheck`` of ``func(*inputs)`` in float64.

    Floating tensors in ``inputs`` are cast to float64 (on their device) and, unless
    ``requires_grad`` says otherwise per input, differentiated; other inputs (integer index maps,
    sizes, ``None``) are passed as they are. Raises on failure (``raise_exception=True``).
    """
    items = list(inputs) if isinstance(inputs, (tuple, list)) else [inputs]
    if requires_grad is None:
        requires_grad = [isinstance(x, torch.Tensor) and x.is_floating_point() for x in items]
    if len(requires_grad) != len(items):
        raise ValueError(f"requires_grad: expected {len(items)} flags, got {len(requires_grad)}")
    cast = [x.detach().to(torch.float64) if isinstance(x, torch.Tensor) and x.is_floating_point() else x for x in items]
    grad_pos = [i for i, flag in enumerate(requires_grad) if flag]
    if not grad_pos:
        raise ValueError("gradcheck: no input requires a gradient")

    def wrapped(*diff: torch.Tensor) -> Any:
        args = list(cast)
        for i, t in zip(grad_pos, diff, strict=True):
            args[i] = t
        return func(*args)

    diff_inputs = tuple(cast[i].requires_grad_(True) for i in grad_pos)
    return torch.autograd.gradcheck(wrapped, diff_inputs, raise_exception=True, fast_mode=fast_mode, **kwargs)


def compile_fullgraph(fn: Callable[..., Any], backend: str = "eager", fullgraph: bool = True) -> Callable[..., Any]:
    """``torch.compile(fn, backend=backend, fullgraph=fullgraph)`` after resetting dynamo.

    The reset keeps the tests independent (and clear of dynamo's recompile limit when one op is
    compiled for several dtypes).
    """
    torch._dynamo.reset()
    return torch.compile(fn, backend=backend, fullgraph=fullgraph)


def graph_breaks(fn: Callable[..., Any], *args: Any, **kwargs: Any) -> tuple[int, list[str]]:
    """``torch._dynamo.explain``'s graph-break count of ``fn(*args, **kwargs)`` and the reasons."""
    torch._dynamo.reset()
    report = torch._dynamo.explain(fn)(*args, **kwargs)
    return report.graph_break_count, [str(b.reason) for b in report.break_reasons]


class BaseTester:
    """Base of the per-op test classes (kornia's ``BaseTester`` pattern).

    Subclasses set :attr:`op` (the public function under test; ``test_api.py`` checks that every
    export of :mod:`layoutmvs.geometry` has one) and implement the five contract tests. An op that
    has no gradient opts out of ``test_gradcheck`` by setting :attr:`no_gradient` to the reason: the test
    is then not collected (it is no skipped stub), and a class that both opts out and implements it is
    refused.
    """

    op: Callable[..., Any] | None = None
    #: Why the op has nothing to differentiate (an opt-out of ``test_gradcheck``), or ``None``.
    no_gradient: str | None = None

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        if cls.no_gradient is not None:
            if not cls.no_gradient.strip() or "test_gradcheck" in cls.__dict__:
                raise TypeError(f"{cls.__name__}: no_gradient needs a reason and no test_gradcheck of its own")
            cls.test_gradcheck = None  # type: ignore[assignment]  # not collected

    assert_close = staticmethod(assert_close)
    gradcheck = staticmethod(gradcheck)

    def test_smoke(self, device: torch.device, dtype: torch.dtype) -> None:
        raise NotImplementedError(f"{type(self).__name__}: implement test_smoke")

    def test_cardinality(self, device: torch.device, dtype: torch.dtype) -> None:
        raise NotImplementedError(f"{type(self).__name__}: implement test_cardinality (several batch sizes)")

    def test_exception(self) -> None:
        raise NotImplementedError(f"{type(self).__name__}: implement test_exception (bad shapes and dtypes)")

    def test_gradcheck(self, device: torch.device) -> None:
        raise NotImplementedError(f"{type(self).__name__}: implement test_gradcheck (float64)")

    def test_dynamo(self, device: torch.device, dtype: torch.dtype) -> None:
        raise NotImplementedError(f"{type(self).__name__}: implement test_dynamo (torch.compile, fullgraph)")

    # helpers -------------------------------------------------------------------------------------

    def check_compiled(
        self,
        fn: Callable[..., Any],
        *args: Any,
        backend: str = "eager",
        fullgraph: bool = True,
        **kwargs: Any,
    ) -> Any:
        """Compile ``fn`` (dynamo, ``fullgraph``), run it, and check it equals eager mode; returns the output."""
        expected = fn(*args, **kwargs)
        actual = compile_fullgraph(fn, backend=backend, fullgraph=fullgraph)(*args, **kwargs)
        self.assert_close(actual, expected, rtol=0.0, atol=0.0, equal_nan=True)
        return actual

    @staticmethod
    def skip_low_precision(dtype: torch.dtype, reason: str) -> None:
        """Skip for float16/bfloat16 with the reason (an op or a check that half precision cannot meet)."""
        if dtype in LOW_PRECISION:
            pytest.skip(f"{dtype}: {reason}")
