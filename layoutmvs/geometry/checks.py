"""Input checks shared by the geometry ops.

Every check raises ``ValueError`` (or ``TypeError`` for a non-tensor) whose
message starts with the name of the offending argument, so a caller can tell
at once which input is wrong. Checks of shapes, dtypes and sizes look at
metadata only, so they also run (and cost nothing) inside ``torch.compile``.
Checks of values (:func:`check_se3`'s rotation block, :func:`check_unit`) are
cheap tensor reductions that need the data on the host; they are skipped while
compiling (``torch.compiler.is_compiling()``) so that they cause no graph break.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch

__all__ = [
    "check_tensor",
    "check_shape",
    "check_equirect_size",
    "check_se3",
    "check_unit",
    "check_floating",
]


_LOW_PRECISION = (torch.float16, torch.bfloat16)


def _compiling() -> bool:
    return torch.compiler.is_compiling()


def _dtype_atol(atol: float, dtype: torch.dtype) -> float:
    """``atol``, raised to eight ulps of ``dtype`` (matters for float16 / bfloat16 only)."""
    return max(atol, 8 * torch.finfo(dtype).eps)


def check_tensor(x: object, name: str) -> None:
    """Raise ``TypeError`` unless ``x`` is a ``torch.Tensor``."""
    if not isinstance(x, torch.Tensor):
        raise TypeError(f"{name}: expected a torch.Tensor, got {type(x).__name__}")


def check_floating(x: object, name: str) -> None:
    """Raise ``TypeError`` unless ``x`` is a floating-point ``torch.Tensor``."""
    if not isinstance(x, torch.Tensor):
        check_tensor(x, name)  # raises
        return
    if not torch.is_floating_point(x):
        raise TypeError(f"{name}: expected a floating-point tensor, got {x.dtype}")


def check_shape(x: torch.Tensor, shape: Sequence[int | str | None], name: str) -> None:
    """Check the shape of ``x`` against a pattern.

    Args:
        x: the tensor.
        shape: one entry per dimension: an ``int`` that must match, a ``str``
            (a named, free size) or ``None`` (anything). A leading ``"*"``
            allows any number of leading dimensions.
        name: the argument name used in the error message.
    """
    check_tensor(x, name)
    pattern = list(shape)
    if pattern and pattern[0] == "*":
        tail = pattern[1:]
        if x.dim() < len(tail):
            raise ValueError(f"{name}: expected shape (*, {_fmt(tail)}), got {tuple(x.shape)}")
        dims = x.shape[x.dim() - len(tail) :]
        pattern = tail
    else:
        if x.dim() != len(pattern):
            raise ValueError(f"{name}: expected shape ({_fmt(pattern)}), got {tuple(x.shape)}")
        dims = x.shape
    for size, want in zip(dims, pattern, strict=True):
        if isinstance(want, int) and size != want:
            raise ValueError(f"{name}: expected shape ({_fmt(shape)}), got {tuple(x.shape)}")


def _fmt(pattern: Sequence[int | str | None]) -> str:
    return ", ".join("?" if p is None else str(p) for p in pattern)


def check_equirect_size(height: int, width: int, name: str = "image") -> None:
    """Raise unless ``width == 2 * height`` (an equirectangular panorama)."""
    if int(height) <= 0 or int(width) <= 0:
        raise ValueError(f"{name}: size must be positive, got H={height}, W={width}")
    if int(width) != 2 * int(height):
        raise ValueError(f"{name}: an equirectangular panorama must be 2:1 (W == 2H), got H={height}, W={width}")


def check_se3(T: torch.Tensor, name: str, atol: float = 1e-4) -> None:
    """Check that ``T`` is a batch of rigid transforms ``(*, 4, 4)``.

    The rotation block must be orthonormal with determinant +1 and the last row
    must be ``[0, 0, 0, 1]``, each within ``atol`` (at least a few ulps of
    ``T``'s dtype, so half-precision poses pass; they are checked in float32).
    """
    check_shape(T, ["*", 4, 4], name)
    check_floating(T, name)
    if _compiling() or T.numel() == 0:
        return
    atol = _dtype_atol(atol, T.dtype)
    with torch.no_grad():
        T = T.float() if T.dtype in _LOW_PRECISION else T
        if not torch.isfinite(T).all():
            raise ValueError(f"{name}: pose contains NaN or Inf")
        R = T[..., :3, :3]
        eye = torch.eye(3, dtype=T.dtype, device=T.device)
        ortho = (R.transpose(-1, -2) @ R - eye).abs().amax()
        det = torch.linalg.det(R)
        bottom = T[..., 3, :] - torch.tensor([0.0, 0.0, 0.0, 1.0], dtype=T.dtype, device=T.device)
        if ortho > atol:
            raise ValueError(f"{name}: not an SE(3) pose: rotation block is not orthonormal (error {ortho:.2e})")
        if (det - 1.0).abs().amax() > atol:
            raise ValueError(f"{name}: not an SE(3) pose: rotation determinant is not +1 (a reflection?)")
        if bottom.abs().amax() > atol:
            raise ValueError(f"{name}: not an SE(3) pose: last row must be [0, 0, 0, 1]")


def check_unit(v: torch.Tensor, name: str, atol: float = 1e-4, dim: int = -1) -> None:
    """Check that ``v`` holds unit vectors along ``dim`` (within ``atol``, at least a few ulps of its dtype)."""
    check_floating(v, name)
    if _compiling() or v.numel() == 0:
        return
    atol = _dtype_atol(atol, v.dtype)
    with torch.no_grad():
        v = v.float() if v.dtype in _LOW_PRECISION else v
        err = (torch.linalg.vector_norm(v, dim=dim) - 1.0).abs()
        if not torch.isfinite(err).all() or err.amax() > atol:
            raise ValueError(f"{name}: expected unit vectors (|n| = 1 within {atol}), max error {err.amax():.3e}")
