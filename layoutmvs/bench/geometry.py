"""Benchmarks behind ``layoutmvs bench``: each returns a JSON-ready dict.

Times are medians over repeats, with the compared variants interleaved in one
process so machine noise hits both alike; peak memory is measured in a fresh
subprocess per variant (the rise of the process's peak resident set while the
variant runs once).
"""

from __future__ import annotations

import multiprocessing as mp
import platform
import resource
import statistics
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, cast

import torch

from layoutmvs.geometry import (
    bearing_grid,
    layout_homography_grids,
    ray_plane_range,
    relative_pose,
    sphere_sweep_grids,
    warp_volume,
    yaw_pose,
)

__all__ = ["bench_geometry", "box_room_elements"]


def box_room_elements(
    height: int, width: int, size_xy: tuple[float, float], room_height: float, camera: tuple[float, float, float]
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Layout elements of an axis-aligned box room seen from an unrotated camera.

    Args:
        height, width: panorama size (2:1).
        size_xy: room extent along world x and y (m); the room spans ``[0, sx] x [0, sy]``.
        room_height: floor-to-ceiling height (m); the floor is at z = 0.
        camera: camera centre (x, y, z) inside the room.

    Returns:
        ``(normals, distances, index)``: ``(6, 3)`` element normals in the camera
        frame (ceiling, floor, then walls x=sx, y=sy, x=0, y=0), ``(6,)``
        distances and the ``(H, W)`` element index map.
    """
    cx, cy, cz = camera
    sx, sy = size_xy
    normals = torch.tensor([[0, 0, 1], [0, 0, -1], [1, 0, 0], [0, 1, 0], [-1, 0, 0], [0, -1, 0]], dtype=torch.float32)
    distances = torch.tensor([room_height - cz, cz, sx - cx, sy - cy, cx, cy], dtype=torch.float32)
    b = bearing_grid(height, width).permute(0, 2, 3, 1)[0]  # (H, W, 3)
    ranges = []
    for n, d in zip(normals, distances, strict=True):
        r, ok = ray_plane_range(b, n, d)
        ranges.append(torch.where(ok, r, torch.full_like(r, float("inf"))))
    index = torch.stack(ranges).argmin(0)
    return normals, distances, index


@dataclass(frozen=True)
class _WarpInputs:
    """A cost volume's inputs: source ``features (B, V, C, H, W)``, the box room's element ``normals`` and
    per-pixel ``index``, the depth hypotheses ``hyp (B, D)``, the poses ``T_src_ref (B, V, 4, 4)``, and the
    image size."""

    features: torch.Tensor
    normals: torch.Tensor
    index: torch.Tensor
    hyp: torch.Tensor
    T_src_ref: torch.Tensor
    height: int
    width: int


def _inputs(
    batch: int, views: int, channels: int, height: int, depths: int, seed: int, device: str = "cpu"
) -> _WarpInputs:
    gen = torch.Generator().manual_seed(seed)
    width = 2 * height
    normals, _, index = box_room_elements(height, width, (5.0, 4.0), 2.8, (2.2, 1.7, 1.5))
    yaw = torch.rand(batch, views, generator=gen) * 6.283
    offset = (torch.rand(batch, views, 3, generator=gen) - 0.5) * torch.tensor([1.5, 1.5, 0.2])
    T_world_src = yaw_pose(yaw, offset)
    T_world_ref = yaw_pose(torch.zeros(batch), torch.zeros(batch, 3))
    return _WarpInputs(
        features=torch.randn(batch, views, channels, height, width, generator=gen).to(device),
        normals=normals[None].expand(batch, -1, -1).contiguous().to(device),
        index=index[None].expand(batch, -1, -1).contiguous().to(device),
        hyp=torch.linspace(0.3, 10.0, depths)[None].expand(batch, -1).contiguous().to(device),
        T_src_ref=relative_pose(T_world_src, T_world_ref).to(device),
        height=height,
        width=width,
    )


def _run(variant: str, x: _WarpInputs, chunk_size: int | None) -> torch.Tensor:
    if variant == "layout":
        grids, valid = layout_homography_grids(x.normals, x.index, x.hyp, x.T_src_ref)
    else:
        grids, valid = sphere_sweep_grids(x.height, x.width, x.hyp, x.T_src_ref)
    return warp_volume(x.features, grids, valid, chunk_size=chunk_size)


def _peak_rss_mb() -> float:
    """Peak resident set of this process (MB): VmHWM, which a fresh exec starts anew.

    ``ru_maxrss`` is not used on Linux: it survives ``exec`` and would carry
    the parent's peak into a spawned child.
    """
    try:
        with open("/proc/self/status") as fh:
            for line in fh:
                if line.startswith("VmHWM:"):
                    return float(line.split()[1]) / 1024.0
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def _peak_child(queue: mp.Queue[dict[str, float]], variant: str, cfg: dict[str, Any], chunk_size: int | None) -> None:
    threads = cfg.pop("threads")
    if threads:
        torch.set_num_threads(threads)
    x = _inputs(**cfg)
    before = _peak_rss_mb()
    with torch.no_grad():
        vol = _run(variant, x, chunk_size)
    after = _peak_rss_mb()
    queue.put({"peak_rss_mb": after, "volume_mb": vol.numel() * vol.element_size() / 2**20, "rise_mb": after - before})


def _peak_memory(variant: str, cfg: dict[str, Any], chunk_size: int | None) -> dict[str, float]:
    ctx = mp.get_context("spawn")
    queue = ctx.Queue()
    proc = ctx.Process(target=_peak_child, args=(queue, variant, dict(cfg), chunk_size))
    proc.start()
    out = queue.get(timeout=600)
    proc.join()
    return cast(dict[str, float], out)


def _sig(x: float, digits: int = 4) -> float:
    """``x`` rounded to ``digits`` significant digits (keeps tiny timings meaningful)."""
    return float(f"{x:.{digits}g}")


def bench_geometry(
    batch: int = 1,
    views: int = 3,
    channels: int = 32,
    height: int = 128,
    depths: int = 64,
    repeats: int = 7,
    chunk_size: int | None = None,
    threads: int | None = None,
    memory: bool = True,
    seed: int = 0,
    device: str = "cpu",
) -> dict[str, Any]:
    """Time building and sampling the layout-homography volume against the sphere-sweep volume.

    Both produce a ``(B, K, C, D, H, W)`` volume from the same source features
    and hypotheses; the layout variant gathers per-pixel normals from a box
    room's six layout elements. On a CUDA ``device`` the peak memory is the
    allocator's peak (``torch.cuda.max_memory_allocated``) instead of the RSS.
    """
    if repeats < 1:
        raise ValueError(f"repeats: must be >= 1, got {repeats}")
    torch.manual_seed(seed)
    if threads:
        torch.set_num_threads(threads)
    cfg = {"batch": batch, "views": views, "channels": channels, "height": height, "depths": depths, "seed": seed}
    x = _inputs(**cfg, device=device)
    cuda = torch.device(device).type == "cuda"
    sync: Callable[[], None] = torch.cuda.synchronize if cuda else (lambda: None)
    times: dict[str, list[float]] = {"layout": [], "sphere": []}
    gpu_peak: dict[str, float] = {}
    with torch.no_grad():
        for variant in times:  # warm-up
            _run(variant, x, chunk_size)
        for _ in range(repeats):
            for variant in times:
                sync()
                if cuda:
                    torch.cuda.reset_peak_memory_stats()
                t0 = time.perf_counter()
                _run(variant, x, chunk_size)
                sync()
                times[variant].append(time.perf_counter() - t0)
                if cuda:
                    gpu_peak[variant] = torch.cuda.max_memory_allocated() / 2**20
    layout_s = statistics.median(times["layout"])
    sphere_s = statistics.median(times["sphere"])
    result: dict[str, Any] = {
        "benchmark": "geometry",
        "config": {
            **cfg,
            "width": 2 * height,
            "repeats": repeats,
            "chunk_size": chunk_size,
            "threads": torch.get_num_threads(),
            "device": device,
            "torch": torch.__version__,
            "machine": platform.machine(),
        },
        "layout_s": _sig(layout_s),
        "sphere_s": _sig(sphere_s),
        "ratio": round(layout_s / sphere_s, 3),
        "layout_s_all": [_sig(t) for t in times["layout"]],
        "sphere_s_all": [_sig(t) for t in times["sphere"]],
    }
    if cuda:
        result["device_name"] = torch.cuda.get_device_name()
        for variant, mb in gpu_peak.items():
            result[f"{variant}_peak_gpu_mb"] = round(mb, 1)
    elif memory:
        for variant in ("layout", "sphere"):
            mem = _peak_memory(variant, {**cfg, "threads": threads}, chunk_size)
            result[f"{variant}_peak_rss_mb"] = round(mem["peak_rss_mb"], 1)
            result[f"{variant}_peak_rise_mb"] = round(mem["rise_mb"], 1)
            result["volume_mb"] = round(mem["volume_mb"], 1)
        result["memory_ratio"] = round(result["layout_peak_rss_mb"] / result["sphere_peak_rss_mb"], 3)
    return result
