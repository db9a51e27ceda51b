"""The 2D (image-space) layout of one panorama, HorizonNet-style (see docs/design.md).

A layout is a list of wall corners, each a column ``u`` with the rows where
the ceiling-wall (``v_ceiling``) and floor-wall (``v_floor``) boundaries pass
through it, in pixels of an image of size ``height x width`` (``width = 2 *
height``; pixel conventions of :mod:`layoutmvs.geometry.camera`). Corners are
in the order of the room's walls, going the way ``u`` increases (a turn to the
right, i.e. clockwise seen from above), starting at the corner of smallest
``u``; wall ``i`` runs from corner ``i`` to corner ``(i + 1) % N``. When every
wall is visible from the camera, ``u`` increases monotonically; occluded
corners (non-convex rooms) may break that. Optional per-column boundaries ``(W,)`` give the
continuous row of each boundary at every column centre ``u = j + 0.5``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["Layout2D"]


@dataclass
class Layout2D:
    """Attributes:
    corners: ``(N, 3)`` float64 ``(u, v_ceiling, v_floor)`` in pixels, ``N >= 3``,
        in wall order (see the module docstring), ``u`` in ``[0, width)``; ``v_ceiling < height / 2 < v_floor``.
    height, width: the image size the pixels refer to.
    occluded: ``(N,)`` bool, true for corners hidden from the camera by
        another wall (their position is still the true one).
    ceiling_boundary, floor_boundary: optional ``(width,)`` float64 rows per column.
    """

    corners: np.ndarray
    height: int
    width: int
    occluded: np.ndarray | None = None
    ceiling_boundary: np.ndarray | None = None
    floor_boundary: np.ndarray | None = None

    def __post_init__(self) -> None:
        self.corners = np.asarray(self.corners, dtype=np.float64)
        self.height, self.width = int(self.height), int(self.width)
        if self.width != 2 * self.height:
            raise ValueError(f"layout: image size must be 2:1, got height={self.height}, width={self.width}")
        if self.corners.ndim != 2 or self.corners.shape[1] != 3 or self.corners.shape[0] < 3:
            raise ValueError(f"layout.corners: expected shape (N >= 3, 3), got {self.corners.shape}")
        if not np.isfinite(self.corners).all():
            raise ValueError("layout.corners: contains NaN or Inf")
        self.occluded = (
            np.zeros(len(self.corners), dtype=bool) if self.occluded is None else np.asarray(self.occluded, bool)
        )
        if self.occluded.shape != (len(self.corners),):
            raise ValueError(f"layout.occluded: expected shape ({len(self.corners)},), got {self.occluded.shape}")
        for name in ("ceiling_boundary", "floor_boundary"):
            val = getattr(self, name)
            if val is not None:
                val = np.asarray(val, dtype=np.float64)
                if val.shape != (self.width,):
                    raise ValueError(f"layout.{name}: expected shape ({self.width},), got {val.shape}")
                setattr(self, name, val)

    @property
    def num_corners(self) -> int:
        return int(self.corners.shape[0])

    def resized(self, height: int) -> Layout2D:
        """The corners in pixels of an image of height ``height`` (width ``2 * height``).

        Per-column boundaries are tied to the old column count and are dropped.
        """
        s = height / self.height
        assert self.occluded is not None  # __post_init__ sets it
        return Layout2D(self.corners * s, height, 2 * height, self.occluded.copy())
