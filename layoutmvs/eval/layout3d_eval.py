"""Evaluation of ``layoutmvs reconstruct`` outputs against a scene's ground-truth rooms (docs/design.md, "Metrics").

Per panorama of the scene (every panorama must have a room and a prediction):

* ``depth_rmse`` (m): the predicted layout range (``PRED/<id>.layout_depth.png``) against the true
  layout range -- the scene's ``layout_depth/<id>.png`` when present, else the room rendered with
  :func:`~layoutmvs.layout.room_layout.room_layout_range` at the image size -- over the pixels where
  the truth is known (> 0); a predicted 0 (unknown) there counts as a range of 0;
* ``delta1``: share of those pixels with ``max(pred / gt, gt / pred) < 1.25``;
* ``scale_error`` (m): ``|camera_height - (cam_z - room.floor_z)|``;
* ``coherency`` (m): :func:`~layoutmvs.metrics.coherency` of the predicted ranges over the
  ordered pairs of panoramas of the same room; per panorama the mean over its partners (as the
  reference); ``None`` for a panorama alone in its room;
* ``iou_2d`` / ``iou_3d``: the predicted world floor polygon (and ``floor_z`` / ``ceiling_z``) against
  the room's; a prediction whose polygon is not simple scores 0 (``invalid_polygon`` true).

When the prediction folder is a fused reconstruction (:mod:`layoutmvs.fusion.fuse`, with
``scene_layout.json``), ``rooms`` scores the fused scene: per true room the best 2D / 3D IoU over the
fused rooms (0 when none overlaps), and ``room_mean`` their means; with ``plan.json`` there, ``plan`` holds
the storey plan's metrics (:func:`~layoutmvs.eval.plan_eval.evaluate_plan`).

``mean`` and ``median`` are over the panoramas with a value. :func:`merge_results` pools the
panoramas of several scenes (one method); :func:`summarise` makes a markdown table of methods.
"""

from __future__ import annotations

import math
import statistics
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch

from layoutmvs.eval.markdown import md_row
from layoutmvs.eval.plan_eval import evaluate_plan
from layoutmvs.formats.folder import read_scene
from layoutmvs.formats.plan import read_plan
from layoutmvs.formats.reconstruction_io import (
    check_scene_identity,
    read_reconstruction,
    read_scene_layout,
    read_view_range,
)
from layoutmvs.io.png16 import read_range_png
from layoutmvs.layout.room_layout import room_layout_range
from layoutmvs.metrics import coherency, delta1, depth_rmse, iou_2d, iou_3d, scale_error

__all__ = [
    "METRICS",
    "true_layout_range",
    "evaluate_reconstruction",
    "evaluate_scene_layout",
    "merge_results",
    "summarise",
]

#: Per-panorama metrics, in table order (``delta1`` is not in the paper's table).
METRICS = ("depth_rmse", "scale_error", "coherency", "iou_2d", "iou_3d", "delta1")
_HEADERS = {
    "depth_rmse": "Depth RMSE (m)",
    "scale_error": "Scale error (m)",
    "coherency": "Coherency (m)",
    "iou_2d": "2D IoU",
    "iou_3d": "3D IoU",
    "delta1": "delta1",
}
_TABLE = ("depth_rmse", "scale_error", "coherency", "iou_2d", "iou_3d")


def _stats(rows: Sequence[Mapping[str, Any]]) -> tuple[dict[str, float | None], dict[str, float | None]]:
    mean: dict[str, float | None] = {}
    median: dict[str, float | None] = {}
    for key in METRICS:
        vals = [float(r[key]) for r in rows if r.get(key) is not None and math.isfinite(float(r[key]))]
        mean[key] = statistics.fmean(vals) if vals else None
        median[key] = statistics.median(vals) if vals else None
    return mean, median


def true_layout_range(pano: Any, room: Any, height: int, width: int) -> torch.Tensor:
    """The true layout range ``(H, W)`` float64 (m, 0 unknown) of a scene panorama in its room.

    The scene's ``layout_depth/<id>.png`` when present (``pano.files``), else the room rendered
    with :func:`~layoutmvs.layout.room_layout.room_layout_range` at ``height x width``.
    """
    files = pano.files
    if "layout_depth" in files:
        path = files["layout_depth"]
        return torch.from_numpy(read_range_png(path, str(path), (height, width)))
    gt, _ = room_layout_range(room.floor_polygon, room.floor_z, room.ceiling_z, pano.T_world_cam, height, width)
    return gt


def evaluate_reconstruction(pred_dir: str | Path, scene_dir: str | Path) -> dict[str, Any]:
    """Metrics of a reconstruction (see the module docstring).

    Args:
        pred_dir: an output folder of :func:`~layoutmvs.pipeline.reconstruct.reconstruct_scene`
            (:mod:`layoutmvs.formats.reconstruction_io`).
        scene_dir: the scene folder it was made from, with rooms.

    Returns:
        ``{"scene", "scene_name", "pred_dir", "method", "count", "panoramas": [per panorama: "pano_id",
        "scene", the metrics, "camera_height", "true_camera_height", "invalid_polygon"], "mean", "median"}``.

    Raises:
        FileNotFoundError: no ``summary.json`` (an unfinished run) or a panorama's prediction is missing.
        ValueError: a scene without rooms, a panorama without a room, a malformed prediction.
    """
    pred, root = Path(pred_dir), Path(scene_dir)
    recon = read_reconstruction(pred)
    scene = read_scene(root, load_images=False)
    check_scene_identity(recon.summary, scene, f"reconstruction {str(pred)!r}")
    if not scene.rooms:
        raise ValueError(
            f"scene {scene.name!r} ({root}) has no ground-truth rooms in scene.json; there is nothing to compare with"
        )
    for p in scene.panoramas:
        if p.room is None:
            raise ValueError(f"panorama {p.id!r} of scene {scene.name!r} has no room; cannot evaluate it")
    by_record = {r.pano_id: r for r in recon.views}
    failed = [f.pano_id for f in recon.failed]
    rows: list[dict[str, Any]] = []
    ranges: dict[str, torch.Tensor] = {}
    for p in scene.panoramas:
        if p.id not in by_record:
            if p.id in failed:
                continue  # the run recorded it as failed: listed in the result, not scored
            raise ValueError(f"reconstruction {str(pred)!r}: no record of panorama {p.id!r}")
        room = scene.room(p.room)  # type: ignore[arg-type]
        rec = by_record[p.id]
        H, W = rec.image_size
        pred_range = torch.from_numpy(read_view_range(pred, p.id, (H, W)))
        gt = true_layout_range(p, room, H, W)
        ranges[p.id] = pred_range
        true_h = float(p.T_world_cam[2, 3]) - room.floor_z
        row: dict[str, Any] = {
            "pano_id": p.id,
            "scene": scene.name,
            "depth_rmse": depth_rmse(pred_range, gt),
            "delta1": delta1(pred_range, gt),
            "scale_error": scale_error(rec.camera_height, true_h),
            "camera_height": rec.camera_height,
            "true_camera_height": true_h,
            "coherency": None,
            "invalid_polygon": False,
        }
        try:
            row["iou_2d"] = iou_2d(rec.floor_polygon, room.floor_polygon)
            row["iou_3d"] = iou_3d(
                rec.floor_polygon, rec.floor_z, rec.ceiling_z, room.floor_polygon, room.floor_z, room.ceiling_z
            )
        except ValueError:
            row["iou_2d"], row["iou_3d"], row["invalid_polygon"] = 0.0, 0.0, True
        rows.append(row)
    by_id = {p.id: p for p in scene.panoramas}
    for row in rows:
        ref = by_id[row["pano_id"]]
        T_ref = torch.as_tensor(ref.T_world_cam, dtype=torch.float64)
        vals = []
        for other in scene.panoramas:
            if other.id == ref.id or other.room != ref.room or other.id not in ranges:
                continue
            try:
                vals.append(
                    coherency(
                        ranges[ref.id],
                        ranges[other.id],
                        T_ref,
                        torch.as_tensor(other.T_world_cam, dtype=torch.float64),
                    )
                )
            except ValueError:
                continue  # no covisible pixel with both predictions
        row["coherency"] = statistics.fmean(vals) if vals else None
    mean, median = _stats(rows)
    out: dict[str, Any] = {
        "scene": str(root),
        "scene_name": scene.name,
        "pred_dir": str(pred),
        "method": recon.method,
        "count": len(rows),
        "failed": failed,
        "panoramas": rows,
        "mean": mean,
        "median": median,
    }
    fused = read_scene_layout(pred, set(by_record))
    if fused is not None:
        out["rooms"] = evaluate_scene_layout(fused, scene)
        out["room_mean"] = _room_mean(out["rooms"])

    plan = read_plan(pred)
    if plan is not None:  # a fused folder's storey plan: layoutmvs.eval.plan_eval
        out["plan"] = evaluate_plan(plan, scene, root)
    return out


def evaluate_scene_layout(scene_layout: Mapping[str, Any], scene: Any) -> list[dict[str, Any]]:
    """Per true room of ``scene``: the best 2D and 3D IoU over the fused rooms of ``scene_layout``.

    Returns:
        ``[{"room", "iou_2d", "iou_3d", "fused_room"}]`` (``fused_room`` ``None`` and IoUs 0 when no fused
        room overlaps it).
    """
    rooms = scene_layout.get("rooms")
    if not isinstance(rooms, list):
        raise ValueError("fused scene layout: expected a 'rooms' list")
    out = []
    for room in scene.rooms:
        best: dict[str, Any] = {"room": room.id, "iou_2d": 0.0, "iou_3d": 0.0, "fused_room": None}
        for fr in rooms:
            try:
                poly = np.asarray(fr["floor_polygon"], dtype=np.float64)
                i2 = iou_2d(poly, room.floor_polygon)
                i3 = iou_3d(poly, fr["floor_z"], fr["ceiling_z"], room.floor_polygon, room.floor_z, room.ceiling_z)
            except (ValueError, KeyError, TypeError):
                continue
            if i2 > best["iou_2d"]:
                best = {"room": room.id, "iou_2d": i2, "iou_3d": i3, "fused_room": fr.get("id")}
        out.append(best)
    return out


def _room_mean(rooms: Sequence[Mapping[str, Any]]) -> dict[str, float | None]:
    return {k: (statistics.fmean(r[k] for r in rooms) if rooms else None) for k in ("iou_2d", "iou_3d")}


def merge_results(results: Sequence[Mapping[str, Any]], method: str | None = None) -> dict[str, Any]:
    """Pool the panoramas of several :func:`evaluate_reconstruction` results (e.g. one method on many scenes).

    Args:
        results: the per-scene results.
        method: the name to give the pooled result (default: the results' common ``method``).

    Returns:
        ``{"method", "scenes", "count", "panoramas", "mean", "median"}`` over all panoramas.
    """
    if not results:
        raise ValueError("results: nothing to merge")
    rows = [row for r in results for row in r["panoramas"]]
    if method is None:
        names = {r.get("method") for r in results}
        method = names.pop() if len(names) == 1 else "mixed"
    mean, median = _stats(rows)
    out: dict[str, Any] = {
        "method": method,
        "scenes": len(results),
        "count": len(rows),
        "failed": [f for r in results for f in r.get("failed", [])],
        "panoramas": rows,
        "mean": mean,
        "median": median,
    }
    if all("rooms" in r for r in results):
        out["rooms"] = [room for r in results for room in r["rooms"]]
        out["room_mean"] = _room_mean(out["rooms"])
    return out


def _fmt(value: Any, digits: int) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "-"
    return f"{float(value):.{digits}f}"


def summarise(
    results: Sequence[Mapping[str, Any]],
    names: Sequence[str] | None = None,
    stat: str = "mean",
    digits: int = 3,
    columns: Sequence[str] = _TABLE,
) -> str:
    """A markdown table like the paper's: one row per result (method), columns depth RMSE, scale error,
    coherency, 2D IoU, 3D IoU.

    Args:
        results: results of :func:`evaluate_reconstruction` or :func:`merge_results`.
        names: row names (default each result's ``method``).
        stat: ``"mean"`` or ``"median"``.
        digits: decimals.
        columns: which of :data:`METRICS`, in order.

    Returns:
        The table (lines joined by ``\\n``, ending with a newline); ``-`` where a value is missing; the
        names escaped for Markdown (:func:`~layoutmvs.eval.markdown.md_cell`).
    """
    if stat not in ("mean", "median"):
        raise ValueError(f"stat: expected 'mean' or 'median', got {stat!r}")
    bad = [c for c in columns if c not in METRICS]
    if bad:
        raise ValueError(f"columns: unknown {bad}; choose from {list(METRICS)}")
    if names is not None and len(names) != len(results):
        raise ValueError(f"names: {len(names)} names for {len(results)} results")
    header = ["Method", *(_HEADERS[c] for c in columns)]
    lines = [md_row(header), "|" + "|".join(["---"] + ["---:"] * len(columns)) + "|"]
    for i, r in enumerate(results):
        name = names[i] if names is not None else str(r.get("method") or f"result {i}")
        values = r.get(stat) or {}
        lines.append(md_row([name, *(_fmt(values.get(c), digits) for c in columns)]))  # every cell escaped
    return "\n".join(lines) + "\n"
