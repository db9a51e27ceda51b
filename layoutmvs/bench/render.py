"""``layoutmvs bench render``: throughput of the synthetic renderer (panoramas per second).

Each repeat renders every view of a fixed set of generated rooms with every
output map (RGB supersampled, semantic, full range, layout range, element
index, 2D layout, element planes); the figure is the median over repeats.
Scene drawing (room, furniture, materials) happens once, outside the timing.
"""

from __future__ import annotations

import math
import platform
import statistics
import time
from typing import Any

import numpy as np
import torch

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
    """Time :func:`~layoutmvs.data.synthetic.render.render_view` on ``rooms x views`` views.

    Args:
        height: panorama height (width ``2 * height``).
        supersample: RGB supersampling factor.
        rooms, views: rooms drawn (seeded) and views per room.
        repeats: timed passes over all views (the median pass is reported).
        preset: ``"textured"``, ``"textureless"`` or ``"furnished"`` (clutter and materials).
        threads: torch threads (default: torch's).
        seed: seed of the rooms.

    Returns:
        JSON-ready dict with ``panos_per_s`` (median), ``s_per_pano`` and the config.
    """
    from layoutmvs.data.synthetic.generate import FURNITURE, random_look
    from layoutmvs.data.synthetic.render import render_view
    from layoutmvs.data.synthetic.rooms import SHAPES, random_cameras, random_room

    if height < 2 or height % 2:
        raise ValueError(f"height: must be a positive even number, got {height}")
    if min(rooms, views, repeats, supersample) < 1:
        raise ValueError("rooms, views, repeats and supersample must be >= 1")
    if preset not in FURNITURE:
        raise ValueError(f"preset: expected one of {sorted(FURNITURE)}, got {preset!r}")
    old_threads = torch.get_num_threads()
    if threads is not None:
        torch.set_num_threads(threads)
    try:
        jobs = []
        objects = []
        for i in range(rooms):
            rng = np.random.default_rng([seed, i])
            while True:
                room = random_room(rng, SHAPES[i % len(SHAPES)], furniture=FURNITURE[preset])
                cams = random_cameras(rng, room.polygon, room.objects, views)
                if cams is not None:
                    break
            look = random_look(rng, room, "flat" if preset == "textureless" else "textured")
            objects.append(len(room.objects))
            for c in cams:
                T = np.eye(4)
                yaw = float(rng.uniform(-math.pi, math.pi))
                T[:2, :2] = [[math.cos(yaw), -math.sin(yaw)], [math.sin(yaw), math.cos(yaw)]]
                T[:3, 3] = c
                jobs.append((room, look, T))
        for room, look, T in jobs[:2]:  # warm-up (texture caches, allocator)
            render_view(room, look, T, height, supersample)
        times = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            for room, look, T in jobs:
                render_view(room, look, T, height, supersample)
            times.append((time.perf_counter() - t0) / len(jobs))
        med = statistics.median(times)
        return {
            "benchmark": "render",
            "panos_per_s": round(1.0 / med, 3),
            "s_per_pano": round(med, 5),
            "s_per_pano_min": round(min(times), 5),
            "s_per_pano_max": round(max(times), 5),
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
