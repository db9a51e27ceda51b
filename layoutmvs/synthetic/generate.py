"""Synthetic scenes: random room + materials + cameras -> rendered :class:`~layoutmvs.formats.scene.Scene`.

Every scene is a pure function of ``(seed, index)`` and the settings: its
generator is ``numpy.random.default_rng([seed, index])``, so scenes do not
depend on how many workers render them or in which order.

Presets:

* ``textured``: photographic + procedural textures, light clutter (1-4 pieces);
* ``textureless``: flat paint (shading only), light clutter;
* ``furnished``: textured, heavy clutter (5-12 pieces);
* ``real``: photo-real (:mod:`.photoreal`): lamps and windows with falloff, soft shadows and ambient
  occlusion, trims, built-ins, open doors onto rooms / corridors / closets, door leaves, real floors,
  and per view a tripod at the nadir and a camera (exposure, white balance, vignetting, seam, blur,
  noise, tone curve, JPEG); 2-6 free pieces;
* ``mixed``: one of the above at random per scene.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, cast

import numpy as np
import torch
from shapely.geometry import Polygon

from layoutmvs.formats.scene import Room, Scene
from layoutmvs.geometry import yaw_pose

from .capture import random_camera_effects
from .materials import Material, flat_material, procedural_texture, random_material
from .photoreal import random_real_scene, render_real_view
from .render import Look, render_view
from .rooms import SHAPES, SyntheticRoom, random_cameras, random_room

__all__ = [
    "PRESETS",
    "GeneratorConfig",
    "scene_rng",
    "random_look",
    "generate_scene",
    "generate_scenes",
    "generator_metadata",
]

PRESETS = ("textured", "textureless", "furnished", "real", "mixed")
#: Furniture count range per preset (``real``: free pieces, besides built-ins, door leaves and lamps).
FURNITURE = {"textured": (1, 4), "textureless": (1, 4), "furnished": (5, 12), "real": (2, 6)}


@dataclass
class GeneratorConfig:
    """Settings of the generator (stored in ``Scene.metadata["generator"]``).

    Attributes:
        preset: one of :data:`PRESETS`.
        height: panorama height (width ``2 * height``), even.
        views_min, views_max: panoramas per room (inclusive).
        supersample: RGB supersampling factor ``s`` (``s x s`` samples per pixel).
        per_view_height: draw a camera height per view (default: one per scene).
        jitter: per-view exposure / white-balance jitter amplitude (0 = off; ``real`` has its own camera).
        shapes: shape families to draw from (default: all of :data:`~.rooms.SHAPES`).
        smooth_textures: procedural, low-frequency textures only (photo-consistency checks).
    """

    preset: str = "textured"
    height: int = 256
    views_min: int = 2
    views_max: int = 6
    supersample: int = 2
    per_view_height: bool = False
    jitter: float = 0.0
    shapes: tuple[str, ...] = SHAPES
    smooth_textures: bool = False

    def validate(self) -> None:
        if self.preset not in PRESETS:
            raise ValueError(f"preset: expected one of {PRESETS}, got {self.preset!r}")
        if self.height < 16 or self.height % 2:
            raise ValueError(f"height: must be an even number >= 16, got {self.height}")
        if not 1 <= self.views_min <= self.views_max:
            raise ValueError(f"views: need 1 <= views_min <= views_max, got {self.views_min}, {self.views_max}")
        if self.supersample < 1:
            raise ValueError(f"supersample: must be >= 1, got {self.supersample}")
        if self.jitter < 0:
            raise ValueError(f"jitter: must be >= 0, got {self.jitter}")
        for s in self.shapes:
            if s not in SHAPES:
                raise ValueError(f"shapes: {s!r} is not one of {SHAPES}")


def scene_rng(seed: int, index: int) -> np.random.Generator:
    """The generator of scene ``index`` of a run seeded with ``seed``."""
    return np.random.default_rng([int(seed), int(index)])


def random_look(rng: np.random.Generator, room: SyntheticRoom, style: str, smooth: bool = False) -> Look:
    """Materials and light for ``room``: ``style`` is ``"textured"`` or ``"flat"``."""
    if smooth:

        def mat(kind: str) -> Material:
            return procedural_texture(rng, "noise", smooth=True)
    elif style == "flat":

        def mat(kind: str) -> Material:
            return random_material(rng, "flat")
    else:

        def mat(kind: str) -> Material:
            if kind == "ceiling":
                return random_material(rng, "flat") if rng.random() < 0.6 else random_material(rng, "procedural")
            return random_material(rng, "textured")

    wall, floor, ceiling = mat("wall"), mat("floor"), mat("ceiling")
    door = flat_material(rng.uniform(0.2, 0.5, 3)) if style == "flat" or smooth else (procedural_texture(rng, "wood"))
    window = flat_material(np.clip(np.array([0.8, 0.88, 0.97]) + rng.uniform(-0.05, 0.03, 3), 0, 1), emissive=True)
    objects = [mat("object") for _ in room.objects]
    poly = Polygon(room.polygon)
    p = poly.representative_point() if not poly.convex_hull.equals(poly) else poly.centroid
    light = np.array([p.x, p.y, room.ceiling_z - 0.3])
    return Look(wall, floor, ceiling, door, window, objects, light)


def _yaw_pose(yaw: float, t: np.ndarray) -> np.ndarray:
    """``(4, 4)`` float64 numpy pose: :func:`layoutmvs.geometry.yaw_pose` for one camera."""
    return yaw_pose(torch.tensor(yaw, dtype=torch.float64), torch.as_tensor(t, dtype=torch.float64)).numpy()


def generate_scene(seed: int, index: int, config: GeneratorConfig | None = None, name: str | None = None) -> Scene:
    """Draw and render scene ``index`` of a run seeded ``seed``.

    Returns:
        A :class:`Scene` with one room ``"r0"`` and panoramas ``"p0" ...`` carrying
        image, semantic, depth, layout_depth and ``layout`` (Layout2D),
        ``extras["element_index"]`` (int16 ``(H, W)``), ``extras["element_planes"]``
        (float64 ``(E, 4)``); ``metadata`` holds the settings and the scene seed.
    """
    config = config or GeneratorConfig()
    config.validate()
    rng = scene_rng(seed, index)
    preset = str(rng.choice(PRESETS[:4])) if config.preset == "mixed" else config.preset
    views = int(rng.integers(config.views_min, config.views_max + 1))
    real = None
    for _attempt in range(50):
        shape = str(rng.choice(list(config.shapes)))
        if preset == "real":
            real = random_real_scene(
                rng, shape, views, FURNITURE[preset], config.per_view_height, config.smooth_textures
            )
            if real is not None:
                room, real_look, cams = real
                break
            continue
        room = random_room(rng, shape, furniture=FURNITURE[preset])
        while True:
            placed = random_cameras(rng, room.polygon, room.objects, views, per_view_height=config.per_view_height)
            if placed is not None or not room.objects:
                break
            room.objects.pop()  # too cluttered for the cameras: remove a piece and retry
        if placed is not None:
            cams = placed
            break
    else:
        raise RuntimeError(f"scene {index}: could not place {views} cameras")
    if real is None:
        look = random_look(rng, room, "flat" if preset == "textureless" else "textured", config.smooth_textures)
    else:
        look = real_look.look
    panoramas = []
    cameras = []
    for v, c in enumerate(cams):
        T = _yaw_pose(float(rng.uniform(-math.pi, math.pi)), c)
        if real is not None:
            fx = random_camera_effects(rng, float(c[2] - room.floor_z))
            out, info = render_real_view(room, real_look, T, config.height, config.supersample, fx)
            cameras.append({**fx.metadata(), **info})
        elif config.jitter > 0:
            exposure = float(math.exp(rng.uniform(-config.jitter, config.jitter)))
            wb = cast(
                "tuple[float, float, float]",
                tuple(float(x) for x in 1.0 + rng.uniform(-config.jitter / 3, config.jitter / 3, 3)),
            )
        else:
            exposure, wb = 1.0, (1.0, 1.0, 1.0)
        if real is None:
            out = render_view(room, look, T, config.height, config.supersample, exposure, wb)
        panoramas.append(out.panorama(f"p{v}", T, "r0"))
    metadata: dict[str, Any] = {
        **generator_metadata(config, seed, index, preset),
        "shape": room.shape,
        "openings": [asdict(o) for o in room.openings],
        "objects": [_object_meta(o) for o in room.objects],
        "materials": {k: getattr(look, k).name for k in ("wall", "floor", "ceiling", "door", "window")},
    }
    if real is not None:
        metadata["fixtures"] = real_look.fixtures.metadata()
        metadata["camera"] = cameras
    room_gt = Room("r0", room.floor_z, room.ceiling_z, room.polygon.copy())
    return Scene(name or f"scene_{index:05d}", panoramas, [room_gt], metadata)


def generator_metadata(config: GeneratorConfig, seed: int, index: int, preset: str) -> dict[str, Any]:
    """What every generated scene's ``metadata`` starts with: the generator, its settings, the seed and the
    scene's index, and the preset the scene was drawn with."""
    settings = asdict(config)
    settings["shapes"] = list(config.shapes)
    return {
        "generator": "layoutmvs.synthetic",
        "settings": settings,
        "seed": int(seed),
        "index": int(index),
        "scene_seed": [int(seed), int(index)],
        "preset": preset,
    }


def _object_meta(o: Any) -> dict[str, Any]:
    d = asdict(o)
    d["type"] = type(o).__name__.lower()
    return {k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in d.items()}


def _scene_job(job: tuple[int, int, GeneratorConfig, str, bool, Any]) -> str:
    seed, index, config, out_dir, overwrite, storey = job
    # lazy: keeps this module free of PIL until it is needed
    from layoutmvs.formats.folder import write_scene

    torch.set_num_threads(1)
    if storey is None:
        scene = generate_scene(seed, index, config)
    else:
        from .storey_scene import generate_storey_scene

        scene = generate_storey_scene(seed, index, config, storey)
    return str(write_scene(scene, Path(out_dir) / scene.name, overwrite=overwrite))


def generate_scenes(
    out_dir: str | Path,
    scenes: int,
    seed: int,
    config: GeneratorConfig | None = None,
    workers: int = 1,
    overwrite: bool = False,
    progress: bool = True,
    storey: Any = None,
) -> list[Path]:
    """Generate and write ``scenes`` scene folders ``out_dir/scene_00000 ...`` (parallel over ``workers``).

    The bytes written depend on ``(seed, index, config, storey)`` only, not on ``workers``. ``storey``: a
    :class:`~.storey.StoreyConfig` to write one multi-room storey per folder (:mod:`.storey_scene`).
    """
    # lazy: keeps this module free of PIL until it is needed
    from layoutmvs.io.progress import Progress

    config = config or GeneratorConfig()
    config.validate()
    if scenes < 1:
        raise ValueError(f"scenes: must be >= 1, got {scenes}")
    if workers < 1:
        raise ValueError(f"workers: must be >= 1, got {workers}")
    # lazy: keeps this module free of PIL until it is needed
    from layoutmvs.io.outdir import check_output

    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise FileExistsError(f"out: {str(out)!r} exists and is not a folder")
    for i in range(scenes):  # every scene folder is checked before any is written
        check_output(out / f"scene_{i:05d}", "scene", overwrite, what="scene folder")
    out.mkdir(parents=True, exist_ok=True)
    if storey is not None:
        storey.validate()
    jobs = [(seed, i, config, str(out), overwrite, storey) for i in range(scenes)]
    bar = Progress(scenes, "generate", "scene", enabled=progress)
    paths: list[Path] = []
    if workers == 1:
        threads = torch.get_num_threads()
        try:
            for job in jobs:
                paths.append(Path(_scene_job(job)))
                bar.update()
        finally:
            torch.set_num_threads(threads)
    else:
        import multiprocessing as mp

        ctx = mp.get_context("spawn")
        with ctx.Pool(min(workers, scenes)) as pool:
            for p in pool.imap(_scene_job, jobs):
                paths.append(Path(p))
                bar.update()
    bar.close()
    return paths
