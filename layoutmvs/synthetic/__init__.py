"""Synthetic multi-view rooms: random floor plans, furniture, materials, a vectorised ray caster, a generator.

* :mod:`.rooms` -- floor polygons (rectangle, L, T, U, rectilinear, non-Manhattan), doors/windows,
  furniture, cameras;
* :mod:`.materials` -- periodic textures in metres (scikit-image photos, procedural, flat), shading;
* :mod:`.render` -- :func:`render_view`: RGB, semantic, range, layout range, element index, 2D layout, planes;
* the ``real`` preset: :mod:`.fixtures` (built-ins, open doors, door leaves, lamps, lights, trims),
  :mod:`.lighting` (baked light maps: falloff, soft shadows, ambient occlusion), :mod:`.capture` (tripod,
  exposure ... JPEG) and :mod:`.photoreal` (:func:`render_real_view`);
* :mod:`.generate` -- :func:`generate_scene` / :func:`generate_scenes` (``layoutmvs generate``);
* storeys (``layoutmvs generate --storey``): :mod:`.storey` (the plan: rooms, walls, doors, passages, cameras),
  :mod:`.storey_render` (a caster that sees through doorways) and :mod:`.storey_scene` (storeys as scenes);
* :mod:`.preview` -- colourised maps for looking at the results.
"""

from .capture import CameraEffects, Tripod, random_camera_effects
from .fixtures import Fixtures, OpenDoor
from .generate import PRESETS, GeneratorConfig, generate_scene, generate_scenes, random_look, scene_rng
from .materials import Material, flat_material, photo_texture, procedural_texture, random_material
from .photoreal import RealLook, random_real_scene, render_real_view
from .render import Look, ViewRender, render_view
from .rooms import SHAPES, Box, Cylinder, Opening, SyntheticRoom, random_cameras, random_room

__all__ = [
    "PRESETS",
    "SHAPES",
    "Box",
    "CameraEffects",
    "Cylinder",
    "Fixtures",
    "GeneratorConfig",
    "Look",
    "Material",
    "OpenDoor",
    "Opening",
    "RealLook",
    "SyntheticRoom",
    "Tripod",
    "ViewRender",
    "flat_material",
    "generate_scene",
    "generate_scenes",
    "photo_texture",
    "procedural_texture",
    "random_camera_effects",
    "random_cameras",
    "random_look",
    "random_material",
    "random_real_scene",
    "random_room",
    "render_real_view",
    "render_view",
    "scene_rng",
]
