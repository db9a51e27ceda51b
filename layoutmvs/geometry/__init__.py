"""Differentiable geometry for calibrated equirectangular panoramas, on top of kornia.

Frames and conventions: see :mod:`layoutmvs.geometry.camera` (and docs/design.md).
This package imports nothing else of layoutmvs.

The ops are imported on first use (``from layoutmvs.geometry import bearing_grid`` loads
:mod:`~layoutmvs.geometry.camera` then), so that the pixel <-> angle formulas and the named constants of
:mod:`~layoutmvs.geometry.angles` need no torch: the command-line parser reads ``FIXED_CAMERA_HEIGHT``
through the methods' options without loading torch.
"""

import importlib
from typing import TYPE_CHECKING, Any

from .angles import FIXED_CAMERA_HEIGHT as FIXED_CAMERA_HEIGHT
from .angles import (
    column_to_longitude,
    latitude_to_row,
    longitude_to_column,
    row_to_latitude,
)

if TYPE_CHECKING:  # the names the first use imports (below), for the type checker
    from .camera import (
        angles_to_pixel,
        bearing_grid,
        bearing_to_normalized,
        bearing_to_pixel,
        normalized_to_pixel,
        pixel_grid,
        pixel_to_angles,
        pixel_to_bearing,
        pixel_to_normalized,
        project_points,
        unproject_points,
    )
    from .checks import check_equirect_size, check_floating, check_se3, check_shape, check_unit
    from .plane import plane_from_points, point_plane_distance, ray_plane_range, transform_plane
    from .sampling import circular_pad_width, pad_equirect, resize_equirect, sample_equirect, sample_padded_equirect
    from .se3 import invert_pose, relative_pose, se3_exp, transform_points, yaw_pose
    from .sweep import (
        element_hypothesis_map,
        element_normal_map,
        layout_homography_grids,
        plane_sweep_grids,
        sphere_sweep_grids,
        sweep_volume,
        warp_volume,
    )

#: The submodules of the ops, imported together on the first use of one (:func:`__getattr__`).
_OP_MODULES = ("camera", "checks", "plane", "sampling", "se3", "sweep")

# FIXED_CAMERA_HEIGHT (a number) is importable from here too; __all__ lists the ops.
__all__ = [
    "angles_to_pixel",
    "column_to_longitude",
    "latitude_to_row",
    "longitude_to_column",
    "row_to_latitude",
    "bearing_grid",
    "bearing_to_normalized",
    "bearing_to_pixel",
    "check_equirect_size",
    "check_floating",
    "check_se3",
    "check_shape",
    "check_unit",
    "circular_pad_width",
    "pad_equirect",
    "sample_padded_equirect",
    "element_hypothesis_map",
    "element_normal_map",
    "invert_pose",
    "layout_homography_grids",
    "normalized_to_pixel",
    "pixel_grid",
    "pixel_to_angles",
    "pixel_to_bearing",
    "pixel_to_normalized",
    "plane_from_points",
    "plane_sweep_grids",
    "point_plane_distance",
    "project_points",
    "ray_plane_range",
    "relative_pose",
    "sample_equirect",
    "resize_equirect",
    "se3_exp",
    "sphere_sweep_grids",
    "sweep_volume",
    "transform_plane",
    "transform_points",
    "unproject_points",
    "warp_volume",
    "yaw_pose",
]


def __getattr__(name: str) -> Any:
    """An op of ``__all__`` or a submodule, imported on first use (the ops' modules all at once, as an eager
    import of the package did) and kept in the package's namespace."""
    if name in _OP_MODULES or name == "angles":
        return importlib.import_module(f"{__name__}.{name}")
    if name not in __all__:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    for module in _OP_MODULES:
        ops = importlib.import_module(f"{__name__}.{module}")
        globals().update({n: getattr(ops, n) for n in __all__ if n in vars(ops)})
    return globals()[name]


def __dir__() -> list[str]:
    return sorted({*globals(), *__all__})
