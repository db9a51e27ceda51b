"""``layoutmvs bench render``: throughput of the synthetic renderer (panoramas per second).

Each repeat renders every view of a fixed set of generated rooms with every
output map (RGB supersampled, semantic, full range, layout range, element
index, 2D layout, element planes); the figure is the median over repeats.
Scene drawing (room, furniture, materials) happens once, outside the timing;
for the ``real`` preset that includes baking the light maps (reported apart as
``bake_s_per_room``), and each view's render includes the tripod and the whole
camera (exposure ... JPEG). ``preset="all"`` times every preset in one run.
"""

from __future__ import annotations

import math
import os
import platform
import statistics
import time
from typing import TYPE_CHECKING, Any

import numpy as np
import torch

if TYPE_CHECKING:
    from layoutmvs.synthetic.photoreal import RealLook
    from layoutmvs.synthetic.render import Look

__all__ = ["bench_render"]


def bench_render(
    height: int = 256,
    supersample: int = 2,
    rooms: int = 4,
    views: int = 3,
    repeats: int = 5,
    preset: str = "furnished",
    threads: int | None = None,
    seed: int = 0,
) -> dict[str, Any]:
    """Time :func:`~layoutmvs.synthetic.render.render_view` on ``rooms x views`` views (``real``:
    :func:`~layoutmvs.synthetic.photoreal.render_real_view`, tripod and camera included).

    Args:
        height: panorama height (width ``2 * height``).
        supersample: RGB supersampling factor.
        rooms, views: rooms drawn (seeded) and views per room.
        repeats: timed passes over all views (the median pass is reported).
        preset: ``"textured"``, ``"textureless"``, ``"furnished"``, ``"real"`` or ``"all"``.
        threads: torch threads (default: torch's).
        seed: seed of the rooms.

    Returns:
        JSON-ready dict with ``panos_per_s`` (median), ``s_per_pano``, ``cpu_s_per_pano`` (process time:
        less sensitive to other loads), the load average and the config; ``preset="all"``:
        ``{"benchmark": "render", "panos_per_s": {preset: ...}, "presets": {preset: result}}``.
    """
    if preset == "all":
        from layoutmvs.synthetic.generate import FURNITURE

        runs = {p: _bench_one(height, supersample, rooms, views, repeats, p, threads, seed) for p in FURNITURE}
        return {"benchmark": "render", "presets": runs, "panos_per_s": {p: r["panos_per_s"] for p, r in runs.items()}}
    return _bench_one(height, supersample, rooms, views, repeats, preset, threads, seed)


def _bench_one(
    height: int,
    supersample: int,
    rooms: int,
    views: int,
    repeats: int,
    preset: str,
    threads: int | None,
    seed: int,
) -> dict[str, Any]:
    """The timing of one preset (see :func:`bench_render`)."""
    # lazy: keeps this module free of kornia, shapely until it is needed
    from layoutmvs.synthetic.capture import random_camera_effects
    from layoutmvs.synthetic.generate import FURNITURE, random_look
    from layoutmvs.synthetic.photoreal import random_real_scene, render_real_view
    from layoutmvs.synthetic.render import render_view
    from layoutmvs.synthetic.rooms import SHAPES, random_cameras, random_room

    if height < 2 or height % 2:
        raise ValueError(f"height: must be a positive even number, got {height}")
    if min(rooms, views, repeats, supersample) < 1:
        raise ValueError("rooms, views, repeats and supersample must be >= 1")
    if preset not in FURNITURE:
        raise ValueError(f"preset: expected one of {sorted(FURNITURE)} or 'all', got {preset!r}")
    old_threads = torch.get_num_threads()
    if threads is not None:
        torch.set_num_threads(threads)
    try:
        jobs = []
        objects = []
        bake = []
        for i in range(rooms):
            rng = np.random.default_rng([seed, i])
            shape = SHAPES[i % len(SHAPES)]
            look: Look | RealLook  # a RealLook for the real preset
            cams: list[np.ndarray] | None
            while True:
                if preset == "real":
                    t0 = time.perf_counter()
                    drawn = random_real_scene(rng, shape, views, FURNITURE[preset])
                    if drawn is None:
                        continue
                    bake.append(time.perf_counter() - t0)
                    room, look, cams = drawn
                    break
                room = random_room(rng, shape, furniture=FURNITURE[preset])
                cams = random_cameras(rng, room.polygon, room.objects, views)
                if cams is not None:
                    look = random_look(rng, room, "flat" if preset == "textureless" else "textured")
                    break
            objects.append(len(room.objects))
            assert cams is not None  # the loop only ends with cameras placed
            for c in cams:
                T = np.eye(4)
                yaw = float(rng.uniform(-math.pi, math.pi))
                T[:2, :2] = [[math.cos(yaw), -math.sin(yaw)], [math.sin(yaw), math.cos(yaw)]]
                T[:3, 3] = c
                fx = random_camera_effects(rng, float(c[2] - room.floor_z)) if preset == "real" else None
                jobs.append((room, look, T, fx))

        def render(job: tuple[Any, ...]) -> None:  # (room, look, T, camera effects or None)
            room, look, T, fx = job
            if fx is None:
                render_view(room, look, T, height, supersample)
            else:
                render_real_view(room, look, T, height, supersample, fx)

        for job in jobs[:2]:  # warm-up (texture caches, allocator)
            render(job)
        times = []
        cpu0 = time.process_time()
        for _ in range(repeats):
            t0 = time.perf_counter()
            for job in jobs:
                render(job)
            times.append((time.perf_counter() - t0) / len(jobs))
        cpu = (time.process_time() - cpu0) / (repeats * len(jobs))
        med = statistics.median(times)
        return {
            "benchmark": "render",
            "panos_per_s": round(1.0 / med, 3),
            "s_per_pano": round(med, 5),
            "s_per_pano_min": round(min(times), 5),
            "s_per_pano_max": round(max(times), 5),
            "cpu_s_per_pano": round(cpu, 5),
            "bake_s_per_room": round(statistics.median(bake), 4) if bake else None,
            "load_average": [round(x, 2) for x in os.getloadavg()] if hasattr(os, "getloadavg") else None,
            "config": {
                "height": height,
                "width": 2 * height,
                "supersample": supersample,
                "rooms": rooms,
                "views_per_room": views,
                "repeats": repeats,
                "preset": preset,
                "seed": seed,
                "objects_per_room": objects,
                "outputs": [
                    "rgb",
                    "semantic",
                    "depth",
                    "layout_depth",
                    "element_index",
                    "layout2d",
                    "element_planes",
                ],
                "threads": torch.get_num_threads(),
            },
            "torch": torch.__version__,
            "machine": platform.machine(),
            "processor": platform.processor() or platform.machine(),
        }
    finally:
        torch.set_num_threads(old_threads)
