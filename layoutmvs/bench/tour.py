"""``layoutmvs bench tour``: a synthetic tour through every step of ``layoutmvs tour``, and where the time goes.

A multi-room storey (``layoutmvs generate --storey``: rooms, doorways, passages; about three panoramas a room)
is rendered at ``height x 2 height``, written as a user's capture would come -- a folder of panoramas and a
pose file (positions, yaws and room labels, in metres) -- and run through
:func:`~layoutmvs.pipeline.tour.run_tour` with the tour's defaults (import, adapt when the views allow it,
reconstruct, fuse, report). The result (one JSON object):

* ``steps``: per step its status, seconds and seconds per panorama (from ``tour.json``);
* ``total_seconds`` / ``seconds_per_panorama``: the whole tour (the rendering is not counted: ``render_seconds``);
* ``peak_rss_mb``: the process's peak resident memory after the tour (``getrusage``; the rendering included),
  ``render_peak_rss_mb`` the same after the rendering (the rendered storey is dropped before the tour runs: a
  ``peak_rss_mb`` above it is the tour's);
* ``threads``: torch's intra-op threads during the run;
* ``accuracy``: the outputs against the storey's truth (:func:`tour_accuracy`): camera height errors, and the
  plan's rooms against the true rooms (2D IoU);
* ``profile``: with ``profile=True`` (cProfile, which slows Python-heavy code a little), the inclusive seconds of
  the functions where the time goes (:data:`PROFILE_POINTS`: the layout network, the cost volume and inside
  it the NCC, the refinement pass, the floor consensus, the room solve, image decoding, adapt's pseudo-labels
  and fine-tuning, the fusion, the report), each with its call count. Categories nest (the NCC is inside the
  cost volume, both inside reconstruct), so they do not add up to the total.
"""

from __future__ import annotations

import cProfile
import json
import math
import pstats
import resource
import shutil
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["PROFILE_POINTS", "bench_tour", "tour_accuracy", "write_capture"]

#: Where the time goes: a name -> the ``(file suffix, function name)`` entry points it counts (inclusive time).
PROFILE_POINTS: dict[str, tuple[tuple[str, str], ...]] = {
    "layout network": (("systems/layout_predict.py", "__call__"),),
    "cost volume": (("models/photometric.py", "_element_curves"),),
    "ncc": (("models/ncc.py", "ncc_gray"),),
    "refinement": (("models/photometric.py", "_fine_pass"),),
    "consensus": (("pipeline/consensus.py", "consensus_for_estimates"),),
    "room solve": (("pipeline/room_solve.py", "room_solve_for_estimates"),),
    "decode images": (("io/images.py", "read_rgb_panorama"), ("io/images.py", "import_rgb_panorama")),
    "adapt labels": (("pipeline/adapt.py", "scene_pseudo_labels"),),
    "adapt fine-tune": (("systems/layout_finetune.py", "finetune_layout"),),
    "fuse": (("fusion/fuse.py", "fuse_reconstruction"),),
    "report": (("report/build.py", "write_report"),),
}


def write_capture(scene_dir: Path, panos: Path, poses: Path) -> int:
    """A scene folder's panoramas as a user's capture: ``panos/<id>.png`` and ``poses`` (JSON, metres, each
    panorama's position, yaw and room). Returns the panorama count."""
    # lazy: keeps this module free of PIL, kornia, shapely, torch, tqdm until it is needed
    from layoutmvs.formats.folder import read_scene

    scene = read_scene(scene_dir, load_images=False)
    panos.mkdir(parents=True)
    rows = []
    for p in scene.panoramas:
        name = f"{p.id}.png"
        shutil.copyfile(scene_dir / "rgb" / name, panos / name)
        T = np.asarray(p.T_world_cam, dtype=np.float64)
        yaw = math.degrees(math.atan2(T[1, 0], T[0, 0]))
        x, y, z = (float(v) for v in T[:3, 3])
        rows.append({"image": name, "x": x, "y": y, "z": z, "yaw_deg": yaw, "room": p.room})
    poses.write_text(json.dumps({"units": "m", "panoramas": rows}, indent=1) + "\n", encoding="utf-8")
    return len(rows)


def tour_accuracy(storey_dir: Path, tour_dir: Path) -> dict[str, Any]:
    """The tour's outputs against the storey's truth: each reconstructed view's camera height (``|measured -
    true|``, m, mean and max over the views) and each true room's floor polygon against the plan room that
    overlaps it most (2D IoU, mean and min over the true rooms; no plan: ``None``)."""
    # lazy: keeps this module free of PIL, kornia, shapely, torch, tqdm until it is needed
    from shapely.geometry import Polygon

    from layoutmvs.formats.folder import read_scene
    from layoutmvs.formats.plan import read_plan
    from layoutmvs.formats.reconstruction_io import read_reconstruction

    scene = read_scene(storey_dir, load_images=False)
    floor = {r.id: float(r.floor_z) for r in scene.rooms}
    true_h = {p.id: float(np.asarray(p.T_world_cam)[2, 3]) - floor.get(p.room or "", 0.0) for p in scene.panoramas}
    done = (tour_dir / "reconstruction" / "summary.json").is_file()
    views = read_reconstruction(tour_dir / "reconstruction").views if done else []
    errors = [abs(float(v.camera_height) - true_h[v.pano_id]) for v in views if v.pano_id in true_h]
    out: dict[str, Any] = {
        "views": len(errors),
        "camera_height_error_mean": round(float(np.mean(errors)), 5) if errors else None,
        "camera_height_error_max": round(float(np.max(errors)), 5) if errors else None,
        "room_iou_mean": None,
        "room_iou_min": None,
    }
    plan = read_plan(tour_dir / "fused") if (tour_dir / "fused" / "plan.json").is_file() else None
    if plan is not None and plan.rooms:
        mine = [Polygon(r.polygon).buffer(0) for r in plan.rooms]
        ious = []
        for room in scene.rooms:
            truth = Polygon(room.floor_polygon).buffer(0)
            ious.append(max(truth.intersection(m).area / max(truth.union(m).area, 1e-12) for m in mine))
        out.update(room_iou_mean=round(float(np.mean(ious)), 4), room_iou_min=round(float(np.min(ious)), 4))
    return out


def _profile_summary(prof: cProfile.Profile) -> dict[str, dict[str, float]]:
    stats = pstats.Stats(prof).stats  # type: ignore[attr-defined]  # pstats keeps its table untyped
    out: dict[str, dict[str, float]] = {}
    for name, points in PROFILE_POINTS.items():
        seconds, calls = 0.0, 0
        for (path, _line, func), (_cc, nc, _tt, ct, _callers) in stats.items():
            if any(path.replace("\\", "/").endswith(suffix) and func == fn for suffix, fn in points):
                seconds += ct
                calls += nc
        out[name] = {"seconds": round(seconds, 3), "calls": calls}
    return out


def bench_tour(
    views: int = 24,
    height: int = 512,
    seed: int = 0,
    threads: int | None = None,
    device: str = "cpu",
    profile: bool = True,
    adapt: bool = True,
    report: bool = True,
    keep: str | Path | None = None,
) -> dict[str, Any]:
    """Render a storey of about ``views`` panoramas and run a whole tour on it (see the module docstring).

    Args:
        views: panoramas wanted (rooms of three; the storey generator decides the exact count, reported).
        height: panorama height (width ``2 height``), even, 64 to 2048.
        seed: the storey's seed (the tour's own seed is the reconstruction's default).
        threads: torch threads for the run (default: torch's).
        device: the methods' device (``cpu``, ``cuda``, ``auto``).
        profile: profile the tour with cProfile (``profile`` in the result).
        adapt, report: run those steps (the tour's defaults: both).
        keep: a folder to keep the capture and the tour folder in (default: a temporary folder, removed).
    """
    import torch

    from layoutmvs.pipeline.config import ReconstructConfig, resolve_device
    from layoutmvs.pipeline.tour import TourConfig, run_tour
    from layoutmvs.synthetic.generate import GeneratorConfig
    from layoutmvs.synthetic.storey import StoreyConfig
    from layoutmvs.synthetic.storey_scene import generate_storey_scene

    if isinstance(views, bool) or not isinstance(views, int) or not 2 <= views <= 200:
        raise ValueError(f"--views: expected 2 to 200 panoramas, got {views!r}")
    if isinstance(height, bool) or not isinstance(height, int) or height % 2 or not 64 <= height <= 2048:
        raise ValueError(f"--height: expected an even number of rows from 64 to 2048, got {height!r}")
    if threads is not None and (isinstance(threads, bool) or not isinstance(threads, int) or threads < 1):
        raise ValueError(f"--threads: expected a whole number >= 1, got {threads!r}")
    resolved = resolve_device(device)
    previous = torch.get_num_threads()
    if threads is not None:
        torch.set_num_threads(threads)
    rooms = max(1, round(views / 3))
    storey = StoreyConfig(rooms_min=rooms, rooms_max=rooms, views_min=3, views_max=3)
    root = Path(keep) if keep is not None else Path(tempfile.mkdtemp(prefix="layoutmvs-bench-tour-"))
    try:
        root.mkdir(parents=True, exist_ok=True)
        t0 = time.perf_counter()
        scene = generate_storey_scene(seed, 0, GeneratorConfig(preset="textured", height=height), storey)
        from layoutmvs.formats.folder import write_scene

        write_scene(scene, root / "storey")
        n_rooms = len(scene.rooms)
        del scene  # its images, depths and semantics (about 6 MB a panorama at 1024 x 512) are on disk now
        n = write_capture(root / "storey", root / "panos", root / "poses.json")
        render_s = time.perf_counter() - t0
        render_peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # KiB on Linux
        cfg = TourConfig(reconstruct=ReconstructConfig(device=resolved), adapt=adapt, report=report)
        prof = cProfile.Profile() if profile else None
        t1 = time.perf_counter()
        if prof is not None:
            prof.enable()
        try:
            summary = run_tour(root / "panos", root / "poses.json", root / "tour", cfg)
        finally:
            if prof is not None:
                prof.disable()
        total = time.perf_counter() - t1
        steps = {
            name: {
                "status": s.status,
                "seconds": s.seconds,
                "seconds_per_panorama": None if s.seconds is None else round(float(s.seconds) / n, 3),
            }
            for name, s in summary.steps.items()
        }
        peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # KiB on Linux
        result: dict[str, Any] = {
            "panoramas": n,
            "rooms": n_rooms,
            "height": height,
            "device": resolved,
            "threads": torch.get_num_threads(),
            "render_seconds": round(render_s, 3),
            "total_seconds": round(total, 3),
            "seconds_per_panorama": round(total / n, 3),
            "steps": steps,
            "peak_rss_mb": round(peak, 1),
            "render_peak_rss_mb": round(render_peak, 1),
            "exit_code": summary.exit_code,
            "accuracy": tour_accuracy(root / "storey", root / "tour"),
        }
        if prof is not None:
            result["profile"] = _profile_summary(prof)
        return result
    finally:
        torch.set_num_threads(previous)
        if keep is None:
            shutil.rmtree(root, ignore_errors=True)
