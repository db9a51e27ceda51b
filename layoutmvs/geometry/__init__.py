"""Differentiable geometry for calibrated equirectangular panoramas, on top of kornia.

Frames and conventions: see :mod:`layoutmvs.geometry.camera` (and docs/design.md).
This package imports nothing else of layoutmvs.
"""

from .angles import FIXED_CAMERA_HEIGHT as FIXED_CAMERA_HEIGHT
from .angles import (
    column_to_longitude,
    latitude_to_row,
    longitude_to_column,
    row_to_latitude,
)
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
