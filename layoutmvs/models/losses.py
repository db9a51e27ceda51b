"""Losses of the 2D layout module (paper eq. (1)) and of the scale baseline.

Eq. (1): ``L = sum CrossEntropy(C, C*) + |B - B*|``, with ``C`` the per-column
corner logits against a soft corner target in ``[0, 1]`` (binary cross-entropy,
as in HorizonNet) and ``B`` the per-column boundary latitudes in radians (L1).
"""

from __future__ import annotations

from typing import Any, cast

import torch
import torch.nn.functional as F

__all__ = ["layout_loss", "scale_loss"]


def _get(d: dict[str, Any], key: str, name: str) -> torch.Tensor:
    if key not in d:
        raise ValueError(f"{name}: missing key {key!r} (has {sorted(d)})")
    return cast(torch.Tensor, d[key])


def layout_loss(pred: dict[str, Any], target: dict[str, Any], corner_weight: float = 1.0) -> dict[str, torch.Tensor]:
    """2D layout loss, paper eq. (1): corner BCE + boundary L1.

    Args:
        pred: ``boundary (B, 2, W)`` latitudes in radians and ``corner (B, 1, W)``
            logits (the output of :class:`~layoutmvs.models.layout_net.LayoutNet`).
        target: ``boundary (B, 2, W)`` radians, ``corner (B, 1, W)`` soft targets
            in ``[0, 1]``, and optionally ``mask (B, W)`` (bool or float; 1 for
            the columns that count, e.g. those with a known boundary).
        corner_weight: weight of the corner term.

    Returns:
        dict of scalars: ``loss = boundary_l1 + corner_weight * corner_bce``,
        ``boundary_l1`` (mean absolute latitude error in radians over the valid
        columns and both boundaries) and ``corner_bce`` (mean BCE in nats over
        the valid columns). With an all-zero mask every term is 0 (still
        differentiable).
    """
    pb = _get(pred, "boundary", "pred")
    pc = _get(pred, "corner", "pred")
    tb = _get(target, "boundary", "target")
    tc = _get(target, "corner", "target")
    if pb.dim() != 3 or pb.shape[1] != 2:
        raise ValueError(f"pred: boundary must be (B, 2, W), got {tuple(pb.shape)}")
    b, _, w = pb.shape
    if tb.shape != pb.shape:
        raise ValueError(f"target: boundary shape {tuple(tb.shape)} differs from pred {tuple(pb.shape)}")
    if pc.shape != (b, 1, w):
        raise ValueError(f"pred: corner must be ({b}, 1, {w}), got {tuple(pc.shape)}")
    if tc.shape != pc.shape:
        raise ValueError(f"target: corner shape {tuple(tc.shape)} differs from pred {tuple(pc.shape)}")
    l1 = (pb - tb.to(pb.dtype)).abs()  # (B, 2, W)
    bce = F.binary_cross_entropy_with_logits(pc, tc.to(pc.dtype), reduction="none")  # (B, 1, W)
    mask = target.get("mask")
    if mask is None:
        boundary_l1 = l1.mean()
        corner_bce = bce.mean()
    else:
        if mask.shape != (b, w):
            raise ValueError(f"target: mask must be ({b}, {w}), got {tuple(mask.shape)}")
        m = mask.to(pb.dtype)[:, None, :]
        count = m.sum().clamp_min(1.0)
        boundary_l1 = (l1 * m).sum() / (2.0 * count)
        corner_bce = (bce * m).sum() / count
    loss = boundary_l1 + corner_weight * corner_bce
    return {"loss": loss, "boundary_l1": boundary_l1, "corner_bce": corner_bce}


def scale_loss(pred_room_height: torch.Tensor, true_room_height: torch.Tensor) -> torch.Tensor:
    """Mean absolute room-height error in metres: ``(B,)``, ``(B,)`` -> scalar."""
    if pred_room_height.dim() != 1 or true_room_height.shape != pred_room_height.shape:
        raise ValueError(
            "pred_room_height, true_room_height: expected matching shapes (B,), got "
            f"{tuple(pred_room_height.shape)} and {tuple(true_room_height.shape)}"
        )
    return (pred_room_height - true_room_height.to(pred_room_height.dtype)).abs().mean()
