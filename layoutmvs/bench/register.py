"""``layoutmvs bench register``: poses from the panoramas alone, against the truth.

On synthetic storeys (``layoutmvs generate --storey``; their ``scene.json`` holds the true poses) every
storey's ``rgb/`` is registered (:func:`~layoutmvs.pipeline.register.register_panoramas`), with the 2D layouts
``layouts``: ``true`` (the storey's ``layout/``: the method's own error), ``network`` or ``line-prior``. Per
storey and over all: the fraction of the panoramas in the largest component, and in it, after a 2D similarity
alignment (Umeyama) of the estimated camera positions onto the true ones in camera heights, the median and
90th-percentile position error (camera heights) and the median yaw error (degrees), seconds per panorama,
and the kept pairs per kind with how many of them are *wrong* (their relative pose more than ``WRONG_YAW``
degrees or ``WRONG_T`` camera heights off the truth's).
The real ZInD pair (``real``: a folder with ``pair.json``) is registered with the network's layouts and
compared with its relative pose (camera heights, degrees): the best hypothesis, the nearest, and the best
cross-room one (through a doorway); it is skipped when the folder is absent.
"""

from __future__ import annotations

import math
import platform
import tempfile
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["umeyama_2d", "pose_errors", "bench_register"]


def umeyama_2d(src: np.ndarray, dst: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """``(scale, R (2, 2), t)`` minimising ``|s R src + t - dst|`` over the rows (Umeyama 1991)."""
    ms, md = src.mean(0), dst.mean(0)
    xs, xd = src - ms, dst - md
    cov = xd.T @ xs / len(src)
    U, D, Vt = np.linalg.svd(cov)
    S = np.eye(2)
    if np.linalg.det(U) * np.linalg.det(Vt) < 0:
        S[1, 1] = -1
    R = U @ S @ Vt
    var = (xs**2).sum() / len(src)
    s = float(np.trace(np.diag(D) @ S) / var) if var > 0 else 1.0
    return s, R, md - s * R @ ms


def pose_errors(est_xy: np.ndarray, est_yaw: np.ndarray, true_xy: np.ndarray, true_yaw: np.ndarray) -> dict[str, Any]:
    """Position errors (in ``true_xy``'s units) and yaw errors (degrees) after a 2D similarity alignment."""
    if len(est_xy) < 2:
        return {"views": len(est_xy)}
    s, R, t = umeyama_2d(est_xy, true_xy)
    err = np.linalg.norm(s * est_xy @ R.T + t - true_xy, axis=1)
    rot = math.atan2(R[1, 0], R[0, 0])
    dyaw = np.degrees(np.abs((est_yaw + rot - true_yaw + math.pi) % (2 * math.pi) - math.pi))
    return {
        "views": len(est_xy),
        "scale": round(s, 4),
        "median_position_error": round(float(np.median(err)), 4),
        "p90_position_error": round(float(np.percentile(err, 90)), 4),
        "median_yaw_error_deg": round(float(np.median(dyaw)), 3),
        "max_yaw_error_deg": round(float(np.max(dyaw)), 3),
    }


#: a kept pair is *wrong* when its relative pose is off the truth's by more than these (degrees, camera heights)
WRONG_YAW, WRONG_T = 5.0, 0.25


def _right(h: Mapping[str, Any], ta: np.ndarray, tb: np.ndarray, cam_h: float) -> bool:
    """Whether the hypothesis record ``h`` (B's pose in A's frame) is within ``WRONG_YAW``, ``WRONG_T`` of the
    truth's (``ta``, ``tb``: the two cameras' true ``T_world_cam``)."""
    rel = np.linalg.inv(ta) @ tb
    dyaw = (h["yaw_deg"] - math.degrees(math.atan2(rel[1, 0], rel[0, 0])) + 180) % 360 - 180
    dt = float(np.linalg.norm(np.asarray(h["t"], dtype=float) - rel[:2, 3] / cam_h))
    return abs(dyaw) <= WRONG_YAW and dt <= WRONG_T


def _storey(
    folder: Path,
    layouts: str,
    height: int,
    seed: int,
    cross_room: bool,
    floor_search: bool = True,
    features: bool = False,
) -> tuple[dict[str, Any], tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]]:
    """One storey's row of the payload, and its largest component's estimated and true positions and yaws
    (``est_xy``, ``est_yaw``, ``true_xy``, ``true_yaw``: pooled over the storeys by :func:`bench_register`)."""
    # lazy: keeps this module free of PIL, kornia, scipy, shapely, torch, tqdm until it is needed
    from layoutmvs.formats.folder import read_scene
    from layoutmvs.pipeline.register import RegisterConfig, register_panoramas

    truth = read_scene(folder, load_images=False)
    cam_h = float(np.median([p.T_world_cam[2, 3] for p in truth.panoramas])) - float(
        np.median([r.floor_z for r in truth.rooms])
    )
    source = "network" if layouts == "true" else layouts
    cfg = RegisterConfig(
        height=height,
        seed=seed,
        layout_source=source,
        layouts_dir=str(folder / "layout") if layouts == "true" else None,
        cross_room=cross_room,
        floor_search=floor_search,
        features=features,
    )
    with tempfile.TemporaryDirectory(prefix="layoutmvs-bench-register-") as tmp:
        rec = register_panoramas(folder / "rgb", Path(tmp) / "scene", cfg)
    rows = {r.id: r for r in rec.panoramas}
    true_pose = {p.id: p.T_world_cam for p in truth.panoramas}
    big = rec.components[0].panoramas if rec.components else ()
    est = np.array([[rows[i].x, rows[i].y] for i in big], dtype=np.float64).reshape(-1, 2)
    eyaw = np.radians(np.array([rows[i].yaw_deg for i in big], dtype=np.float64))
    txy = np.array([true_pose[i][:2, 3] / cam_h for i in big]).reshape(-1, 2)
    tyaw = np.array([math.atan2(true_pose[i][1, 0], true_pose[i][0, 0]) for i in big])
    n = len(rec.panoramas)
    kept = {"same-room": 0, "cross-room": 0}
    wrong = {"same-room": 0, "cross-room": 0}
    for row in rec.pairs:
        if row.status == "kept" and row.kind is not None:
            h = row.hypotheses[0]  # a kept pair's accepted hypothesis (B in A's frame)
            kept[row.kind] += 1
            wrong[row.kind] += not _right(h, true_pose[row.a], true_pose[row.b], cam_h)
    rooms = {p.room for p in truth.panoramas}
    big_rooms = {p.room for p in truth.panoramas if p.id in set(big)}
    return {
        "storey": folder.name,
        "panoramas": n,
        "rooms": len(rooms),
        "components": len(rec.components),
        "component_sizes": [len(c.panoramas) for c in rec.components],
        "unregistered": len(rec.unregistered),
        "largest_component_fraction": round(len(big) / n, 4),
        "largest_component_rooms": len(big_rooms),
        "pairs": len(rec.pairs),
        "pairs_kept": sum(p.status == "kept" for p in rec.pairs),
        "pairs_dropped": sum(p.status == "dropped" for p in rec.pairs),
        "pairs_kept_by_kind": kept,
        "wrong_pairs_kept": wrong,
        "largest_component": pose_errors(est, eyaw, txy, tyaw),
        "seconds_per_panorama": rec.seconds_per_panorama,
    }, (est, eyaw, txy, tyaw)


def _real_pair(
    folder: Path, height: int, seed: int, cross_room: bool, floor_search: bool = True, features: bool = False
) -> dict[str, Any]:
    # lazy: keeps this module free of PIL, kornia, scipy, shapely, torch, tqdm until it is needed
    from layoutmvs.io.images import import_rgb_panorama
    from layoutmvs.io.jsonfile import read_json_file
    from layoutmvs.pipeline.register import RegisterConfig, predict_layouts, register_views

    pair = read_json_file(folder / "pair.json", "pair.json")
    zx, zy = pair["pano2_coordinates_relative_to_pano1"][0]
    truth_t = np.array([zy, zx])  # ZInD (x, y) is (y, x) in this project's frame (README)
    rot = math.radians(pair["pano2_rotation_relative_to_pano1"])
    truth_yaw = math.degrees(math.atan2(math.sin(rot), math.cos(rot)))
    ids = ["floor_01_partial_room_08_pano_18", "floor_01_partial_room_05_pano_12"]  # pano 1 (reference), pano 2
    cfg = RegisterConfig(height=height, seed=seed, cross_room=cross_room, floor_search=floor_search, features=features)
    images = [import_rgb_panorama(folder / f"{i}.jpg", "panorama", 2048)[0] for i in ids]
    t0 = time.perf_counter()
    layouts = predict_layouts(ids, images, cfg, lambda line: None)
    graph, pairs, rec = register_views(ids, images, layouts, cfg, predicted=[True, True])
    out: dict[str, Any] = {
        "truth": {"x": round(float(truth_t[0]), 4), "y": round(float(truth_t[1]), 4), "yaw_deg": round(truth_yaw, 3)},
        "seconds_per_panorama": round((time.perf_counter() - t0) / 2, 3),
        "pair": {k: getattr(rec.pairs[0], k) for k in ("status", "why", "score", "margin", "ratio")}
        if rec.pairs
        else None,
        "registered": bool(graph.component[0] >= 0 and graph.component[0] == graph.component[1]),
    }

    def errors(yaw: float, t: np.ndarray) -> dict[str, Any]:
        cos = float(t @ truth_t / max(np.linalg.norm(t) * np.linalg.norm(truth_t), 1e-12))
        return {
            "x": round(float(t[0]), 4),
            "y": round(float(t[1]), 4),
            "yaw_deg": round(math.degrees(yaw), 3),
            "position_error": round(float(np.linalg.norm(t - truth_t)), 4),
            "direction_error_deg": round(math.degrees(math.acos(min(1.0, max(-1.0, cos)))), 3),
            "yaw_error_deg": round(abs((math.degrees(yaw) - truth_yaw + 180) % 360 - 180), 3),
        }

    if pairs and pairs[0].hypotheses:  # the best hypothesis, kept or not (what the ratio test saw)
        best = pairs[0].hypotheses[0]
        out["best_hypothesis"] = errors(best.yaw, best.t)
        near = min(pairs[0].hypotheses, key=lambda h: float(np.linalg.norm(h.t - truth_t)))
        out["nearest_hypothesis"] = {**errors(near.yaw, near.t), "score": round(near.score, 4)}
        cross = [h for h in pairs[0].hypotheses if h.kind == "cross-room"]
        if cross:  # the best cross-room hypothesis (through a doorway), kept or not
            out["best_cross_room_hypothesis"] = {**errors(cross[0].yaw, cross[0].t), "score": round(cross[0].score, 4)}
    return out


def bench_register(
    storeys: str | None,
    layouts: str = "true",
    height: int = 128,
    seed: int = 0,
    real: str | None = None,
    cross_room: bool = False,
    floor_search: bool = True,
    features: bool = False,
) -> dict[str, Any]:
    """The figures of the module docstring as one JSON-ready dict (``features``: ``register --features``)."""
    import torch

    result: dict[str, Any] = {
        "bench": "register",
        "layouts": layouts,
        "cross_room": cross_room,
        "floor_search": floor_search,
        "features": features,
        "height": height,
        "threads": torch.get_num_threads(),
        "cpu": platform.processor() or platform.machine(),
    }
    if storeys is not None:
        folders = sorted(p for p in Path(storeys).iterdir() if (p / "scene.json").is_file())
        if not folders:
            raise ValueError(f"--storeys {storeys!r}: holds no scene folder (layoutmvs generate --storey --out DIR)")
        runs = [_storey(f, layouts, height, seed, cross_room, floor_search, features) for f in folders]
        per, parts = [row for row, _ in runs], [errors for _, errors in runs]
        n = sum(p["panoramas"] for p in per)
        big = sum(round(p["largest_component_fraction"] * p["panoramas"]) for p in per)
        pos, yaw = [], []
        for est, eyaw, txy, tyaw in parts:
            if len(est) >= 2:
                s, R, t = umeyama_2d(est, txy)
                pos.append(np.linalg.norm(s * est @ R.T + t - txy, axis=1))
                rot = math.atan2(R[1, 0], R[0, 0])
                yaw.append(np.degrees(np.abs((eyaw + rot - tyaw + math.pi) % (2 * math.pi) - math.pi)))
        pe = np.concatenate(pos) if pos else np.zeros(0)
        ye = np.concatenate(yaw) if yaw else np.zeros(0)
        result["storeys"] = per
        result["overall"] = {
            "panoramas": n,
            "largest_component_fraction": round(big / n, 4),
            "median_position_error": round(float(np.median(pe)), 4) if len(pe) else None,
            "p90_position_error": round(float(np.percentile(pe, 90)), 4) if len(pe) else None,
            "median_yaw_error_deg": round(float(np.median(ye)), 3) if len(ye) else None,
            "seconds_per_panorama": round(sum(p["seconds_per_panorama"] * p["panoramas"] for p in per) / n, 3),
            "wrong_pairs_kept": {k: sum(p["wrong_pairs_kept"][k] for p in per) for k in ("same-room", "cross-room")},
        }
    if real is not None:
        folder = Path(real)
        if (folder / "pair.json").is_file():
            result["real_pair"] = _real_pair(folder, height, seed, cross_room, floor_search, features)
        else:
            result["real_pair"] = {"skipped": f"{real!r} holds no pair.json (the shared fixtures are absent)"}
    return result
