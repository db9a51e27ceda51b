"""HorizonNet-style training targets of a 2D layout, and the row <-> latitude helpers of post-processing.

Targets per image column (column centres ``u = j + 0.5``, docs/design.md pixels):

* **boundary** ``(2, W)``: latitudes (rad) of the ceiling-wall (row 0) and floor-wall (row 1)
  boundaries, ``phi(v) = pi (1/2 - v / H)`` (docs/design.md), so the ceiling boundary is positive and the
  floor boundary negative. The boundaries follow the projected 3D wall lines of the lifted layout
  (:func:`layoutmvs.layout.lift.corners_to_boundaries`), not straight image lines between corners.
  (HorizonNet's own ``bon`` uses the opposite sign, ``((v + 0.5) / H - 0.5) pi`` with integer ``v``.)
* **corner** ``(W,)``: HorizonNet's soft wall-wall target ``p_base ** dist`` with ``p_base = 0.96``
  (HorizonNet ``dataset.py``, ``PanoCorBonDataset(p_base=0.96)``), ``dist`` the distance in columns
  from the column centre to the nearest corner ``u``, wrapping across the seam (``u = 0`` / ``u = W``).
  Like HorizonNet, occluded corners (no visible wall-wall edge) are left out by default.
"""

from __future__ import annotations

from typing import cast

import numpy as np
import torch

from layoutmvs.geometry import latitude_to_row, row_to_latitude

from .layout2d import Layout2D
from .lift import layout_to_room
from .room_layout import room_to_layout2d

__all__ = [
    "HORIZONNET_P_BASE",
    "horizonnet_targets",
    "corner_target",
    "boundary_targets",
    "boundary_to_rows",
    "rows_to_boundary",
]

HORIZONNET_P_BASE = 0.96

ArrayLike = np.ndarray | torch.Tensor


def horizonnet_targets(
    layout: Layout2D,
    width: int | None = None,
    p_base: float = HORIZONNET_P_BASE,
    include_occluded: bool = False,
) -> tuple[np.ndarray, np.ndarray]:
    """Boundary and corner targets of a layout at ``width`` columns.

    Args:
        layout: the 2D layout (corners in pixels of ``layout.height x layout.width``).
        width: number of target columns (even; default ``layout.width``). Another width rescales
            ``u`` (``u * width / layout.width``); latitudes do not depend on the image size.
        p_base: base of the soft corner target (HorizonNet: 0.96), in ``(0, 1)``.
        include_occluded: also put a peak at occluded corners (HorizonNet does not).

    Returns:
        ``(boundary, corner)``: ``(2, W)`` float32 latitudes (rad; row 0 ceiling > 0, row 1 floor < 0)
        and ``(W,)`` float32 corner target in ``(0, 1]`` (all zeros if no corner is counted).

    Raises:
        ValueError: bad ``width`` or ``p_base``, or a layout that cannot be lifted
        (see :func:`~layoutmvs.layout.lift.layout_to_room`).
    """
    W = layout.width if width is None else int(width)
    if W < 2 or W % 2:
        raise ValueError(f"width must be an even number >= 2, got {width}")
    if not 0.0 < p_base < 1.0:
        raise ValueError(f"p_base must lie in (0, 1), got {p_base}")
    H = W // 2
    room = layout_to_room(layout, 1.0)  # scale-free: only angles matter
    lay = room_to_layout2d(room.polygon_xy, room.floor_z, room.ceiling_z, np.eye(4), H, W)
    assert lay.ceiling_boundary is not None and lay.floor_boundary is not None  # room_to_layout2d fills them
    assert layout.occluded is not None  # Layout2D.__post_init__ sets it
    boundary = np.stack(
        [rows_to_boundary(lay.ceiling_boundary, H), rows_to_boundary(lay.floor_boundary, H)], axis=0
    ).astype(np.float32)

    keep = np.ones(layout.num_corners, bool) if include_occluded else ~layout.occluded
    return boundary, corner_target(layout.corners[keep, 0] * (W / layout.width), W, p_base)


def corner_target(u: np.ndarray, width: int, p_base: float = HORIZONNET_P_BASE) -> np.ndarray:
    """HorizonNet's soft corner target ``p_base ** dist`` at ``width`` columns.

    Args:
        u: ``(K,)`` corner columns in pixels of an image ``width`` wide (``K = 0``: no corner).
        width: number of columns ``W``.
        p_base: base in ``(0, 1)``.

    Returns:
        ``(W,)`` float32 in ``(0, 1]``; ``dist`` is the distance in columns from each column centre
        ``j + 0.5`` to the nearest corner, wrapping across the seam (all zeros when ``K = 0``).
    """
    if not 0.0 < p_base < 1.0:
        raise ValueError(f"p_base must lie in (0, 1), got {p_base}")
    u = np.asarray(u, dtype=np.float64).reshape(-1)
    W = int(width)
    if u.size == 0:
        return np.zeros(W, np.float32)
    cols = np.arange(W) + 0.5
    dist = np.abs(cols[None, :] - u[:, None]) % W
    dist = np.minimum(dist, W - dist).min(axis=0)
    return cast(np.ndarray, np.power(p_base, dist).astype(np.float32))


def boundary_targets(
    layout: Layout2D, p_base: float = HORIZONNET_P_BASE, include_occluded: bool = False
) -> tuple[np.ndarray, np.ndarray]:
    """The targets of :func:`horizonnet_targets` read off a layout that has per-column boundaries.

    For a layout of :func:`~layoutmvs.layout.room_layout.room_to_layout2d` (a 3D room seen from a
    camera, e.g. a fused room projected into a view): its ``ceiling_boundary`` / ``floor_boundary``
    rows become latitudes directly, at the layout's own width, without lifting the corners again (a
    room whose corners are hard to lift, like the union of several views' floor polygons, still gives
    targets).

    Returns:
        ``(boundary (2, W), corner (W,))`` float32, ``W = layout.width`` (see :func:`horizonnet_targets`).

    Raises:
        ValueError: the layout has no per-column boundaries.
    """
    if layout.ceiling_boundary is None or layout.floor_boundary is None:
        raise ValueError("layout: has no per-column boundaries (use horizonnet_targets)")
    H, W = layout.height, layout.width
    boundary = np.stack(
        [rows_to_boundary(layout.ceiling_boundary, H), rows_to_boundary(layout.floor_boundary, H)], axis=0
    ).astype(np.float32)
    assert layout.occluded is not None  # Layout2D.__post_init__ sets it
    keep = np.ones(layout.num_corners, bool) if include_occluded else ~layout.occluded
    return boundary, corner_target(layout.corners[keep, 0], W, p_base)


def boundary_to_rows(boundary: ArrayLike, height: int) -> ArrayLike:
    """Latitudes (rad, any shape, e.g. ``(2, W)``) -> continuous rows ``v = H (1/2 - phi / pi)`` (same shape/type)."""
    if height <= 0:
        raise ValueError(f"height must be positive, got {height}")
    return latitude_to_row(boundary, height)


def rows_to_boundary(rows: ArrayLike, height: int) -> ArrayLike:
    """Continuous rows (any shape, e.g. ``(2, W)``) -> latitudes ``phi = pi (1/2 - v / H)`` (rad, same shape/type)."""
    if height <= 0:
        raise ValueError(f"height must be positive, got {height}")
    return row_to_latitude(rows, height)
