"""Scenes: the in-memory model, the scene folder, dataset readers, the synthetic generator, data modules.

Heavy submodules (the renderer, the Lightning data module) are imported on use.
"""

from .folder import SceneFormatError, load_panorama, read_scene, validate_scene, write_scene
from .layout_io import read_horizonnet_json, read_label_cor, write_horizonnet_json, write_label_cor
from .s2d3d import read_s2d3d_area
from .scene import Panorama, Room, Scene
from .zind import read_zind

__all__ = [
    "Panorama",
    "Room",
    "Scene",
    "SceneFormatError",
    "load_panorama",
    "read_horizonnet_json",
    "read_label_cor",
    "read_s2d3d_area",
    "read_scene",
    "read_zind",
    "validate_scene",
    "write_horizonnet_json",
    "write_label_cor",
    "write_scene",
]
