"""``layoutmvs bench fuse --views N``: time and peak memory of the fusion and the floor consensus on one tour of
``N`` views, generated in memory.

**The tour.** A grid of box rooms (4 x 3 m to 6 x 4.5 m, 2.6 to 3.0 m high, side by side on one storey),
``views_per_room`` panoramas in each (the last room takes what is left), each at a random position inside
its room, a random yaw and a camera height of 1.4 to 1.7 m. Each view's record is built as a method would
write it (:func:`~layoutmvs.methods.record_builder.record_from_estimate`): the room's true 2D layout seen from the
view (``height x 2 height`` pixels), its planes moved by a few centimetres of noise (the per-view errors
that fusion removes), confidence 0.3 to 0.9. The same views give the floor consensus its input
(:class:`~layoutmvs.pipeline.consensus.ConsensusView`: the planes, and a floor and a ceiling cost curve
of 64 bins with its minimum at the view's own estimate), with **no rooms**, so the consensus groups them
by storey: one group of ``N`` views, the worst case (with rooms, each room is its own small group).

**What is timed.** ``fuse_records`` on the ``N`` records (rooms by floor-polygon overlap, element
clusters, the per-view layouts and ranges, the scene) and ``floor_consensus`` on the ``N`` views, each
once (wall clock, ``time.perf_counter``); the tour's construction is reported apart. Peak memory is the
process's peak resident set (``ru_maxrss``) after each step, which includes the interpreter, numpy, torch
and the tour itself.
"""

from __future__ import annotations

import math
import platform
import resource
import sys
import time
from typing import Any

import numpy as np

__all__ = ["bench_fuse", "synthetic_tour"]


def _peak_rss_mb() -> float:
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return round(peak / (2**20 if sys.platform == "darwin" else 2**10), 1)  # bytes on macOS, KiB on Linux


def _pose(yaw: float, x: float, y: float, z: float) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0, x], [s, c, 0, y], [0, 0, 1, z], [0, 0, 0, 1]], dtype=np.float64)


def synthetic_tour(
    views: int, views_per_room: int = 4, height: int = 32, seed: int = 0
) -> tuple[list[Any], list[Any], int]:
    """``(records, consensus views, rooms)`` of a tour of ``views`` panoramas (see the module docstring)."""
    # lazy: keeps this module free of PIL, kornia, shapely, torch, tqdm until it is needed
    from layoutmvs.layout.lift import layout_element_planes
    from layoutmvs.layout.room_layout import room_to_layout2d
    from layoutmvs.methods.base import ViewEstimate
    from layoutmvs.methods.record_builder import record_from_estimate
    from layoutmvs.pipeline.consensus import ConsensusView

    if isinstance(views, bool) or not isinstance(views, int) or views < 1:
        raise ValueError(f"--views: expected an integer >= 1, got {views!r}")
    if isinstance(views_per_room, bool) or not isinstance(views_per_room, int) or views_per_room < 1:
        raise ValueError(f"--views-per-room: expected an integer >= 1, got {views_per_room!r}")
    if isinstance(height, bool) or not isinstance(height, int) or height < 16 or height % 2:
        raise ValueError(f"--height: expected an even integer >= 16, got {height!r}")
    rng = np.random.default_rng(seed)
    rooms = math.ceil(views / views_per_room)
    per_row = max(1, math.ceil(math.sqrt(rooms)))
    records: list[Any] = []
    cviews: list[Any] = []
    grid = np.linspace(0.5, 3.0, 64)
    for r in range(rooms):
        w, d = rng.uniform(4.0, 6.0), rng.uniform(3.0, 4.5)
        x0, y0 = (r % per_row) * 7.0, (r // per_row) * 5.5  # rooms 1 m apart at least
        box = np.array([[x0, y0], [x0 + w, y0], [x0 + w, y0 + d], [x0, y0 + d]])
        floor_z, ceil_z = 0.0, rng.uniform(2.6, 3.0)
        for _ in range(min(views_per_room, views - len(records))):
            pid = f"v{len(records):06d}"
            cam_z = rng.uniform(1.4, 1.7)
            T = _pose(
                rng.uniform(-math.pi, math.pi), x0 + rng.uniform(0.8, w - 0.8), y0 + rng.uniform(0.8, d - 0.8), cam_z
            )
            layout = room_to_layout2d(box, floor_z, ceil_z, T, height, 2 * height)
            planes = layout_element_planes(layout, cam_z - floor_z)
            planes[:, 3] += rng.normal(0.0, 0.02, planes.shape[0])
            E: int = planes.shape[0]
            conf = rng.uniform(0.3, 0.9, E)
            est = ViewEstimate(planes, np.ones(E, dtype=bool), conf, "synthetic")
            records.append(record_from_estimate(pid, T, (height, 2 * height), est, layout))
            curves = {}
            for k in (0, 1):
                cost = (grid - planes[k, 3]) ** 2 + rng.uniform(0.0, 0.01, grid.shape)
                curves[k] = (grid.copy(), cost)
            cviews.append(
                ConsensusView(
                    id=pid,
                    room=None,
                    cam_z=cam_z,
                    planes=planes,
                    measured=np.ones(E, dtype=bool),
                    confidence=conf,
                    unit=layout_element_planes(layout, 1.0)[:, 3],
                    curves=curves,
                    weight=np.array([1.0, 1.0]),
                )
            )
    return records, cviews, rooms


def bench_fuse(
    views: int = 1000, views_per_room: int = 4, height: int = 32, seed: int = 0, threads: int | None = 1
) -> dict[str, Any]:
    """Time ``fuse_records`` and ``floor_consensus`` on a synthetic tour of ``views`` views (module docstring).

    Returns:
        ``{"views", "rooms", "views_per_room", "height", "seed", "seconds": {"build", "fuse", "consensus",
        "total"}, "ms_per_view", "peak_rss_mb": {"after_build", "after_fuse", "after_consensus"},
        "fused_rooms", "clusters", "consensus_groups", "floor_z", "threads", "python", "numpy"}``.

    ``threads``: torch's threads (default 1: the fusion's tensors are small, and more threads only wait on
    each other; ``None``: torch's default).
    """
    import torch

    from layoutmvs.fusion.fuse import fuse_records
    from layoutmvs.pipeline.consensus import floor_consensus

    if threads is not None:
        if isinstance(threads, bool) or not isinstance(threads, int) or threads < 1:
            raise ValueError(f"--threads: expected an integer >= 1, got {threads!r}")
        torch.set_num_threads(threads)

    t0 = time.perf_counter()
    records, cviews, rooms = synthetic_tour(views, views_per_room, height, seed)
    t1 = time.perf_counter()
    rss_build = _peak_rss_mb()
    fused = fuse_records(records)
    t2 = time.perf_counter()
    rss_fuse = _peak_rss_mb()
    groups = floor_consensus(cviews)
    t3 = time.perf_counter()
    rss_cons = _peak_rss_mb()
    fuse_s, cons_s = t2 - t1, t3 - t2
    return {
        "views": views,
        "rooms": rooms,
        "views_per_room": views_per_room,
        "height": height,
        "seed": seed,
        "seconds": {
            "build": round(t1 - t0, 3),
            "fuse": round(fuse_s, 3),
            "consensus": round(cons_s, 3),
            "total": round(fuse_s + cons_s, 3),
        },
        "ms_per_view": round(1e3 * (fuse_s + cons_s) / views, 3),
        "peak_rss_mb": {"after_build": rss_build, "after_fuse": rss_fuse, "after_consensus": rss_cons},
        "fused_rooms": len(fused.scene["rooms"]),
        "clusters": fused.scene["stats"]["clusters"],
        "consensus_groups": len(groups),
        "floor_z": [g["floor_z"] for g in groups],
        "threads": torch.get_num_threads(),
        "python": platform.python_version(),
        "numpy": np.__version__,
    }
