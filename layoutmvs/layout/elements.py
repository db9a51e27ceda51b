"""Layout elements of a batch of 2D layouts, as the tensors the MVS module consumes.

A 2D layout fixes every element's plane *orientation* and every plane distance up to one common
scale (:func:`~layoutmvs.layout.lift.layout_element_planes` with ``camera_height = 1``). The MVS
module needs, per reference view and at the resolution of its cost volume:

* ``normals (B, E, 3)``: unit normals in the reference camera frame, element 0 the ceiling
  (``+z``), 1 the floor (``-z``), ``2 + i`` layout wall ``i`` (docs/design.md);
* ``index (B, h, w)`` int64: the element each pixel sees, -1 for none;
* ``unit_distances (B, E)``: the plane distances at camera height 1 (the 2D layout's shape);
* ``valid (B, E)`` bool: the element exists (``E`` is padded to the batch's largest layout);
* with true camera heights, ``distances (B, E)``: the metric distances (the MVS targets).

Padded elements get the normal ``(1, 0, 0)``, distance NaN and no pixel. A sample without a
(liftable) layout has no valid element and an index map of -1.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import torch

from .layout2d import Layout2D
from .lift import layout_element_planes, layout_maps

__all__ = ["batch_elements", "layout_elements"]


def layout_elements(layout: Layout2D, height: int) -> tuple[np.ndarray, np.ndarray]:
    """Planes at camera height 1 ``(E, 4)`` and the element index map ``(height, 2 * height)`` of one layout.

    Raises:
        ValueError: the layout cannot be lifted (see :func:`~layoutmvs.layout.lift.layout_to_room`).
    """
    if int(height) < 2 or int(height) % 2:
        raise ValueError(f"height: expected a positive even number, got {height}")
    small = layout if layout.height == int(height) else layout.resized(int(height))
    planes = layout_element_planes(small, 1.0)
    _, index = layout_maps(small, 1.0, dtype=torch.float64)
    return planes, index.numpy()


def batch_elements(
    layouts: Sequence[Layout2D | None],
    height: int,
    camera_heights: Sequence[float] | torch.Tensor | None = None,
    device: torch.device | str | None = None,
    dtype: torch.dtype = torch.float32,
) -> dict[str, torch.Tensor]:
    """Element tensors of ``B`` layouts at ``height x 2 height`` (see the module docstring).

    Args:
        layouts: ``B`` layouts (any image size; rescaled) or ``None``.
        height: rows of the element index map (even).
        camera_heights: optional ``B`` true camera heights (m); gives ``distances``.
        device, dtype: of the float outputs (``index``/``valid`` are int64/bool on ``device``).

    Returns:
        dict with ``normals (B, E, 3)``, ``index (B, h, w)``, ``unit_distances (B, E)``, ``valid (B, E)``
        and, with ``camera_heights``, ``distances (B, E)`` (NaN where unknown). ``E >= 5``.
    """
    B, h = len(layouts), int(height)
    per: list[tuple[np.ndarray, np.ndarray] | None] = []
    for lay in layouts:
        if lay is None:
            per.append(None)
            continue
        try:
            per.append(layout_elements(lay, h))
        except ValueError:
            per.append(None)  # not liftable: no elements
    E = max([5] + [p[0].shape[0] for p in per if p is not None])
    normals = np.zeros((B, E, 3))
    normals[..., 0] = 1.0
    unit = np.full((B, E), np.nan)
    index = np.full((B, h, 2 * h), -1, np.int64)
    valid = np.zeros((B, E), bool)
    for b, p in enumerate(per):
        if p is None:
            continue
        planes, idx = p
        n = planes.shape[0]
        normals[b, :n] = planes[:, :3]
        unit[b, :n] = planes[:, 3]
        index[b] = idx
        valid[b, :n] = True
    out = {
        "normals": torch.as_tensor(normals, dtype=dtype, device=device),
        "index": torch.as_tensor(index, device=device),
        "unit_distances": torch.as_tensor(unit, dtype=dtype, device=device),
        "valid": torch.as_tensor(valid, device=device),
    }
    if camera_heights is not None:
        ch = np.asarray(
            camera_heights.detach().cpu().double() if isinstance(camera_heights, torch.Tensor) else camera_heights,
            dtype=np.float64,
        ).reshape(-1)
        if ch.shape != (B,):
            raise ValueError(f"camera_heights: expected {B} values, got {ch.shape[0]}")
        ok = np.array([math.isfinite(c) and c > 0 for c in ch])
        dist = np.where(ok[:, None], unit * np.where(ok, ch, np.nan)[:, None], np.nan)
        out["distances"] = torch.as_tensor(dist, dtype=dtype, device=device)
    return out
