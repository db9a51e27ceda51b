"""``layoutmvs bench photometric``: seconds per view of the training-free ``photometric`` method.

One synthetic room (``preset``, ``1 + K`` panoramas at ``height x 2 height``) gives a reference view,
its ``K`` sources and its true 2D layout. As the reconstruction pipeline does
(:func:`~layoutmvs.pipeline.reconstruct._prepare_view`), the images are resized to the method's
``working_height(height)`` (option ``height``, default 256) and the layout to that size; the timed
call is the whole method on that :class:`~layoutmvs.methods.base.ViewInput` (element maps, pixel
weights, coarse and fine pass, measured / inferred elements). Median of ``repeats`` after one
warm-up call (wall seconds, ``s_per_view``; and the process's CPU seconds over all its threads,
``cpu_s_per_view``, which other jobs on the machine disturb less); the recovered camera height (the floor's
distance) is reported next to the true one (panorama ``z`` minus the room's ``floor_z``).
"""

from __future__ import annotations

import platform
import statistics
import time
from collections.abc import Mapping
from typing import Any

import torch

__all__ = ["bench_photometric", "synthetic_view"]


def synthetic_view(scene: Any, working_height: int, sources: int, ref: int = 0) -> tuple[Any, float]:
    """``(ViewInput, true camera height)`` of panorama ``ref`` of a generated scene with the next
    ``sources`` panoramas as sources, images and layout resized to ``working_height``."""
    import numpy as np

    from layoutmvs.geometry import relative_pose
    from layoutmvs.geometry.sampling import resize_equirect
    from layoutmvs.methods.base import ViewInput

    n = len(scene.panoramas)
    if sources < 1 or sources + 1 > n:
        raise ValueError(f"sources: need 1 <= sources <= {n - 1}, got {sources}")
    order = [ref] + [j for j in range(n) if j != ref][:sources]
    panos = [scene.panoramas[j] for j in order]
    T = torch.from_numpy(np.stack([p.T_world_cam for p in panos])).double()
    imgs = torch.stack([torch.from_numpy(np.asarray(p.image)).permute(2, 0, 1).float() / 255.0 for p in panos])
    H = int(imgs.shape[-2])
    h = int(working_height)
    if h != H:
        imgs = resize_equirect(imgs, h).clamp_(0.0, 1.0)
    layout = panos[0].layout
    assert layout is not None  # the renderer's true layout
    layout = layout.resized(h) if layout.height != h else layout
    view = ViewInput(
        pano_id=panos[0].id,
        image=imgs[0].contiguous(),
        sources=imgs[1:].contiguous(),
        T_src_ref=relative_pose(T[None, 1:], T[None, 0])[0],
        T_world_cam=T[0],
        layout=layout,
        image_size=(H, 2 * H),
    )
    true_height = float(panos[0].T_world_cam[2, 3] - scene.rooms[0].floor_z)
    return view, true_height


def bench_photometric(
    height: int = 512,
    sources: int = 3,
    repeats: int = 5,
    seed: int = 0,
    threads: int | None = None,
    preset: str = "furnished",
    options: Mapping[str, Any] | None = None,
    device: str = "cpu",
    **more: Any,
) -> dict[str, Any]:
    """Time the ``photometric`` method per view (see the module docstring); returns the JSON-able result.

    Args:
        height: input panorama height (width ``2 * height``).
        sources: source views ``K``.
        repeats: timed calls (the median is reported).
        seed: seed of the room.
        threads: torch threads (default: torch's).
        preset: ``"textured"``, ``"textureless"``, ``"furnished"`` or ``"real"``.
        options, more: options of the ``photometric`` method (``options={"height": 512}`` for the
            working height; :class:`PhotometricConfig` fields also as keywords).
        device: the torch device the method computes on (``"cpu"``, ``"cuda"``; recorded in ``config``).
    """
    # lazy: keeps this module free of kornia, shapely until it is needed
    from layoutmvs.methods.registry import make_method
    from layoutmvs.synthetic.generate import GeneratorConfig, generate_scene

    options = {**dict(options or {}), **more}
    if height < 2 or height % 2:
        raise ValueError(f"height: must be a positive even number, got {height}")
    if sources < 1 or repeats < 1:
        raise ValueError(f"sources and repeats: must be >= 1, got {sources}, {repeats}")
    old_threads = torch.get_num_threads()
    if threads is not None:
        torch.set_num_threads(int(threads))
    try:
        torch.manual_seed(seed)
        config = GeneratorConfig(preset=preset, height=height, views_min=1 + sources, views_max=1 + sources)
        scene = generate_scene(seed, 0, config)
        fn = make_method("photometric", options=options, device=device)
        h = int(fn.working_height(height))
        view, true_height = synthetic_view(scene, h, sources)
        estimate = fn(view)  # warm-up
        times, cpu = [], []
        for _ in range(repeats):
            t0, c0 = time.perf_counter(), time.process_time()
            estimate = fn(view)
            times.append(time.perf_counter() - t0)
            cpu.append(time.process_time() - c0)
        camera_height = float(estimate.planes[1, 3])
        return {
            "benchmark": "photometric",
            "s_per_view": round(statistics.median(times), 4),
            "s_per_view_min": round(min(times), 4),
            "s_per_view_max": round(max(times), 4),
            "times_s": [round(t, 4) for t in times],
            "cpu_s_per_view": round(statistics.median(cpu), 4),
            "camera_height": round(camera_height, 5),
            "true_camera_height": round(true_height, 5),
            "camera_height_error": round(abs(camera_height - true_height), 5),
            "measured_elements": int(sum(bool(m) for m in estimate.measured)),
            "elements": len(estimate.measured),
            "config": {
                "height": height,
                "width": 2 * height,
                "working_height": h,
                "working_width": 2 * h,
                "sources": sources,
                "repeats": repeats,
                "preset": preset,
                "seed": seed,
                "options": {k: (list(v) if isinstance(v, tuple) else v) for k, v in options.items()},
                "threads": torch.get_num_threads(),
                "device": str(device),
            },
            "torch": torch.__version__,
            "machine": platform.machine(),
            "processor": platform.processor() or platform.machine(),
        }
    finally:
        torch.set_num_threads(old_threads)
