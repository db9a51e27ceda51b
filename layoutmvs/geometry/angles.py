r"""The equirectangular pixel <-> angle formulas, once, for floats, numpy arrays and torch tensors.

The frames are those of :mod:`layoutmvs.geometry.camera`: longitude :math:`\theta(u) = \pi (1 - 2u/W)`,
latitude :math:`\phi(v) = \pi (1/2 - v/H)`. Every module of the package that turns a column into a
longitude or a row into a latitude (and back) calls these; ``tests/geometry/test_angles.py`` fails on a
copy of a formula outside :mod:`layoutmvs.geometry` (it reads the code's syntax tree).

Each function is elementwise: a Python float gives a float, a numpy array an array, a tensor a tensor
(same dtype and device, differentiable). ``width`` / ``height`` are the image's (``W = 2H``).

This module also holds the project's named geometric constants.
"""

from __future__ import annotations

import math
from typing import TypeVar

__all__ = [
    "FIXED_CAMERA_HEIGHT",
    "column_to_longitude",
    "latitude_to_row",
    "longitude_to_column",
    "row_to_latitude",
]

#: The camera height (m) assumed when nothing measures it: the ``mono`` baseline, the fallback of a view
#: without a usable source, and the scale of an unmeasured layout (the paper's fixed-height baseline).
FIXED_CAMERA_HEIGHT = 1.6

T = TypeVar("T")


def _size(size: int, name: str) -> None:
    if isinstance(size, bool) or not isinstance(size, int) or size <= 0:
        raise ValueError(f"{name}: expected a positive image size in pixels, got {size!r}")


def column_to_longitude(u: T, width: int) -> T:
    """Longitude (rad) of column coordinate ``u`` (pixels of a ``width``-wide image): ``pi (1 - 2u/W)``.

    Example:
        >>> column_to_longitude(512.0, 1024)
        0.0
        >>> round(column_to_longitude(0.0, 1024), 6)
        3.141593
    """
    _size(width, "width")
    return math.pi * (1.0 - 2.0 * u / width)  # type: ignore[operator,return-value]


def longitude_to_column(theta: T, width: int) -> T:
    """Column coordinate (pixels, not wrapped) of longitude ``theta`` (rad): ``W (1 - theta / pi) / 2``.

    Example:
        >>> longitude_to_column(0.0, 1024)
        512.0
        >>> longitude_to_column(-math.pi / 2, 1024)
        768.0
    """
    _size(width, "width")
    return 0.5 * width * (1.0 - theta / math.pi)  # type: ignore[operator,return-value]


def row_to_latitude(v: T, height: int) -> T:
    """Latitude (rad) of row coordinate ``v`` (pixels of a ``height``-high image): ``pi (1/2 - v/H)``.

    Example:
        >>> row_to_latitude(256.0, 512)
        0.0
        >>> round(row_to_latitude(0.0, 512), 6)
        1.570796
    """
    _size(height, "height")
    return math.pi * (0.5 - v / height)  # type: ignore[operator,return-value]


def latitude_to_row(phi: T, height: int) -> T:
    """Row coordinate (pixels) of latitude ``phi`` (rad): ``H (1/2 - phi / pi)``.

    Example:
        >>> latitude_to_row(0.0, 512)
        256.0
        >>> latitude_to_row(-math.pi / 4, 512)
        384.0
    """
    _size(height, "height")
    return height * (0.5 - phi / math.pi)  # type: ignore[operator,return-value]
