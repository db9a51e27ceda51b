"""``layoutmvs bench room-solve``: what the room solve does to the walls, on synthetic rooms with known walls.

Per scene (generated, or the scene folders of ``--scenes-dir``, e.g. a demo's ``OUT/scenes``), per 2D
layout source (``predicted``: the shipped layout network; ``true``: the scenes' own layouts) and per
method, the views are estimated once (:func:`~layoutmvs.pipeline.reconstruct.estimate_view`) and put
through the floor consensus; then three states of the same views are scored against the true room:

* ``prior``: every wall at its 2D layout's position at the consensus scale (the room solve's prior);
* ``consensus``: what ``reconstruct --no-room-solve`` writes (the consensus keeps the walls the method
  measured at the room's scale);
* ``room_solve``: after the room solve (:mod:`layoutmvs.pipeline.room_solve`).

Figures (means over walls or panoramas; medians beside them):

* ``wall_error`` (m): per view, each predicted wall matched to a true wall (same orientation within 15
  degrees, overlapping stretches; the match is made once, on the prior); the error is the distance from
  the middle of the matched stretch on the true wall to the predicted wall's plane. ``per_view``: every
  view's walls; ``per_view_gated``: those whose prior is within :data:`GATE` (0.5 m) of their true wall
  (a wall the 2D layout missed or invented cannot be mended by moving it; the same walls in every state);
  ``fused``: each world wall of the room solve once (the ``prior`` and ``consensus`` rows
  average their members' signed errors, i.e. the mean plane of the views' walls);
* ``coherency`` (m): :func:`~layoutmvs.metrics.coherency` of the views' layout ranges, as
  ``layoutmvs evaluate`` computes it (every pixel with both predictions: in a non-convex room it also counts
  what one view sees and the other's walls hide, 0.15 m with the true layouts on the 12-room split);
  ``coherency_covisible``: the same over the pixels whose true layout point both views see;
  ``depth_rmse``, ``scale_error`` (m) per panorama;
* ``ratio``: room solve over prior (wall error; target <= 0.6) and over consensus (coherency);
* ``seconds``: the method's seconds per view and the room solve's per room, and its share.
"""

from __future__ import annotations

import copy
import math
import os
import statistics
import tempfile
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from layoutmvs.bench.estimates_cache import SavedEstimates, cache_path, read_estimates, write_estimates
from layoutmvs.io.hashing import file_sha256

__all__ = [
    "wall_matches",
    "wall_errors",
    "solve_states",
    "scene_states",
    "score_states",
    "bench_room_solve",
    "speed_figures",
]

_COS_MATCH = math.cos(math.radians(15.0))
#: ``per_view_gated``: the walls whose prior (the 2D layout at the room's scale) is within this many metres of
#: the matched true wall, i.e. walls the 2D layout got right up to their offset (not a missed or spurious one).
GATE = 0.5
_ROW_METRICS = ("coherency", "coherency_covisible", "depth_rmse", "scale_error")


def _view_walls(T: np.ndarray, planes: np.ndarray, layout: Any) -> list[tuple[np.ndarray, float, np.ndarray]]:
    """Per wall element ``(world normal xy, world offset, world xy segment at the planes' scale)``."""
    # lazy: keeps this module free of PIL, kornia, shapely until it is needed
    from layoutmvs.layout.lift import layout_to_room

    h = float(planes[1, 3])
    corners = layout_to_room(layout, 1.0).corners_xy * h
    N = len(corners)
    R, t = T[:3, :3], T[:3, 3]
    out = []
    for k in range(N):
        n_w = R @ planes[2 + k, :3]
        d_w = float(planes[2 + k, 3] + n_w @ t)
        seg = corners[[k, (k + 1) % N]] @ R[:2, :2].T + t[:2]
        out.append((n_w[:2] / max(float(np.linalg.norm(n_w[:2])), 1e-12), d_w, seg))
    return out


def wall_matches(T: np.ndarray, planes: np.ndarray, layout: Any, polygon: np.ndarray) -> dict[int, np.ndarray]:
    """``{wall index k: point on the matched true wall}`` of a view's walls (element ``2 + k``).

    A true edge matches when its normal (pointing away from the camera) is within 15 degrees of the
    predicted wall's and the two stretches overlap along it; among those, the one nearest to the predicted
    segment's middle. The point is the middle of the overlap, on the true wall.
    """
    poly = np.asarray(polygon, dtype=np.float64)
    cam = T[:2, 3]
    out = {}
    for k, (n, _d, seg) in enumerate(_view_walls(T, planes, layout)):
        best, best_gap = None, math.inf
        for j in range(len(poly)):
            a, b = poly[j], poly[(j + 1) % len(poly)]
            e = b - a
            L = float(np.linalg.norm(e))
            if L < 1e-9:
                continue
            u = e / L
            nt = np.array([u[1], -u[0]])  # outward for a counter-clockwise polygon; turned away from the camera
            if float(nt @ (a - cam)) < 0:
                nt = -nt
            if float(nt @ n) < _COS_MATCH:
                continue
            s = (seg - a) @ u
            lo, hi = max(0.0, float(s.min())), min(L, float(s.max()))
            if hi - lo <= 0.05 * min(L, float(s.max() - s.min())):
                continue
            q = a + u * 0.5 * (lo + hi)
            gap = abs(float(nt @ (seg.mean(axis=0) - a)))
            if gap < best_gap:
                best, best_gap = q, gap
        if best is not None:
            out[k] = best
    return out


def wall_errors(T: np.ndarray, planes: np.ndarray, matches: dict[int, np.ndarray]) -> dict[int, float]:
    """Signed distance (m) from each matched true point to the view's predicted wall plane (``n . q - d``)."""
    R, t = T[:3, :3], T[:3, 3]
    out = {}
    for k, q in matches.items():
        n_w = R @ planes[2 + k, :3]
        d_w = float(planes[2 + k, 3] + n_w @ t)
        out[k] = float(n_w[:2] @ q - d_w)
    return out


def _stats(values: Sequence[float]) -> dict[str, float | None]:
    vals = [float(v) for v in values if v is not None and math.isfinite(v)]
    if not vals:
        return {"mean": None, "median": None, "count": 0}
    return {"mean": round(statistics.fmean(vals), 5), "median": round(statistics.median(vals), 5), "count": len(vals)}


def _ranges(states: dict[int, Any], layouts: dict[int, Any], poses: dict[int, np.ndarray]) -> dict[int, torch.Tensor]:
    """The views' layout ranges as ``reconstruct`` writes them."""
    # lazy: keeps this module free of PIL, kornia, shapely until it is needed
    from layoutmvs.methods.record_builder import estimate_layout_range, solved_layout_range

    out = {}
    for i, est in states.items():
        rng = solved_layout_range(est, poses[i], (layouts[i].height, layouts[i].width))
        out[i] = estimate_layout_range(est, layouts[i]) if rng is None else rng
    return out


def _coherency(
    ranges: dict[int, torch.Tensor],
    poses: dict[int, np.ndarray],
    masks: dict[tuple[int, int], torch.Tensor] | None = None,
) -> dict[int, float | None]:
    """Each view's mean coherency with the others (``evaluate``'s); with ``masks``, over the pixels both views
    see (:func:`_covisible`)."""
    # lazy: keeps this module free of PIL, kornia, shapely until it is needed
    from layoutmvs.metrics import coherency

    out: dict[int, float | None] = {}
    for i in ranges:
        vals = []
        for j in ranges:
            if j == i:
                continue
            mask = None if masks is None else masks[(i, j)]
            try:
                vals.append(coherency(ranges[i], ranges[j], torch.as_tensor(poses[i]), torch.as_tensor(poses[j]), mask))
            except ValueError:
                continue
        out[i] = statistics.fmean(vals) if vals else None
    return out


def _covisible(truth: dict[int, torch.Tensor], poses: dict[int, np.ndarray]) -> dict[tuple[int, int], torch.Tensor]:
    """``(i, j)``: the pixels of view ``i`` whose true layout point view ``j`` sees too (its true layout range
    towards the point is the point's distance, within 2 % + 2 cm): not hidden behind another wall."""
    # lazy: keeps this module free of PIL, kornia, shapely until it is needed
    from layoutmvs.geometry import bearing_grid, pixel_to_normalized, project_points, sample_equirect

    out = {}
    for i, gi in truth.items():
        H, W = gi.shape
        b = bearing_grid(H, W, dtype=torch.float64)[0].permute(1, 2, 0)
        Ti = torch.as_tensor(poses[i])
        X = (b * gi.to(torch.float64)[..., None]) @ Ti[:3, :3].T + Ti[:3, 3]
        for j, gj in truth.items():
            if j == i:
                continue
            Tj = torch.as_tensor(poses[j])
            Xj = (X - Tj[:3, 3]) @ Tj[:3, :3]  # R^T (X - t): view j's camera frame
            uv, dist = project_points(Xj, *gj.shape)
            grid = pixel_to_normalized(uv, *gj.shape)[None]
            r = sample_equirect(gj.to(torch.float64)[None, None], grid, mode="nearest")[0, 0]
            out[(i, j)] = (gi > 0) & (r > 0) & ((r - dist).abs() <= 0.02 * dist + 0.02)
    return out


def _prior_state(est: Any, layout: Any) -> Any:
    """The estimate with every wall (and the ceiling) at its 2D layout's position at the consensus scale."""
    # lazy: keeps this module free of PIL, kornia, shapely until it is needed
    from layoutmvs.layout.lift import layout_element_planes

    planes = layout_element_planes(layout, float(est.planes[1, 3]))
    out = copy.copy(est)
    out.planes = planes
    return out


@dataclass(frozen=True)
class SolvedStates:
    """:func:`solve_states`: per state (``prior``, ``consensus``, ``room_solve``) the estimates by view index,
    the room solve's groups (its ``summary.json`` entries) and its time."""

    states: Mapping[str, dict[int, Any]]
    groups: list[dict[str, Any]]
    solve_s: float


@dataclass(frozen=True)
class SceneRun:
    """:func:`scene_states`: one scene's states, with what scoring them needs.

    Attributes:
        scene: the scene (read without images).
        sizes, meta: per view index its input ``(H, W)`` and ``(id, room, T_world_cam, Layout2D)``.
        states, groups: :class:`SolvedStates`'s.
        seconds: ``method`` (per view index), ``consensus`` and ``room_solve`` (the scene's) times.
    """

    scene: Any
    sizes: Mapping[int, tuple[int, int]]
    meta: Mapping[int, tuple[Any, ...]]
    states: Mapping[str, dict[int, Any]]
    groups: list[dict[str, Any]]
    seconds: Mapping[str, Any]


@dataclass(frozen=True)
class ViewScore:
    """One view's figures in one state (:func:`score_states`): depth RMSE, scale error, coherency over every
    pixel and over the covisible ones (``None``: alone in its room)."""

    depth_rmse: float
    scale_error: float
    coherency: float | None
    coherency_covisible: float | None


@dataclass(frozen=True)
class StateScores:
    """One state's scores of one scene: signed wall errors per view index and matched wall, per view
    :class:`ViewScore` (in view order) and one error per fused world wall of the room solve."""

    errors: Mapping[int, Mapping[int, float]]
    rows: list[ViewScore]
    fused: list[float]


def solve_states(meta: dict[int, tuple[Any, ...]], estimates: dict[int, Any], room_solve: Any) -> SolvedStates:
    """The ``prior`` / ``consensus`` / ``room_solve`` states of consensus-scaled estimates (not changed)."""
    # lazy: keeps this module free of PIL, kornia, shapely until it is needed
    from layoutmvs.pipeline.room_solve import room_solve_for_estimates

    consensus = dict(estimates)
    after = dict(estimates)
    t0 = time.perf_counter()
    groups = room_solve_for_estimates(meta, after, room_solve)
    solve_s = time.perf_counter() - t0
    prior = {i: _prior_state(est, meta[i][3]) for i, est in consensus.items()}
    return SolvedStates({"prior": prior, "consensus": consensus, "room_solve": after}, groups, solve_s)


def scene_states(
    scene_dir: Path,
    method: str,
    layouts: str,
    seed: int,
    room_solve: Any = None,
    estimates_dir: str | Path | None = None,
) -> SceneRun:
    """Estimate every view of one scene, then the ``prior`` / ``consensus`` / ``room_solve`` states and timings.

    ``estimates_dir``: keep the method's consensus-scaled estimates there (one safetensors file per scene,
    method and layout source, :mod:`~layoutmvs.bench.estimates_cache`; reading it runs no code) and reuse
    them on the next run, so that the room solve's settings can be compared without running the method
    again. A file there that is not the cache of this scene, method, layout source and seed is refused
    (one line naming it: delete it to recompute).
    """
    # lazy: keeps this module free of PIL, kornia, shapely until it is needed
    from layoutmvs.formats.folder import read_scene
    from layoutmvs.pipeline.config import ReconstructConfig, RoomSolveConfig
    from layoutmvs.pipeline.consensus import consensus_for_estimates
    from layoutmvs.pipeline.reconstruct import ViewFailed, estimate_view, plan_reconstruction

    cache = key = None
    if estimates_dir is not None:
        cache = cache_path(estimates_dir, method, layouts, scene_dir)
        key = {
            "method": method,
            "layouts": layouts,
            "scene": Path(scene_dir).name,
            "seed": int(seed),
            "scene_json_sha256": file_sha256(Path(scene_dir) / "scene.json", "scene.json"),
        }
    if cache is not None and key is not None and os.path.lexists(cache):
        saved = read_estimates(cache, key)
    else:
        cfg = ReconstructConfig(
            method=method, layouts_dir=str(scene_dir / "layout") if layouts == "true" else None, seed=seed
        )
        with tempfile.TemporaryDirectory() as tmp:
            plan = plan_reconstruction(scene_dir, Path(tmp) / "never_written", cfg)
        estimates, seconds = {}, {}
        for i in range(len(plan.views)):
            t0 = time.perf_counter()
            try:
                estimates[i], _, _ = estimate_view(plan, i)
            except ViewFailed:
                continue
            seconds[i] = time.perf_counter() - t0
        meta = {
            i: (plan.views[i].id, plan.scene.panoramas[i].room, plan.views[i].T_world_cam, plan.views[i].layout)
            for i in estimates
        }
        t0 = time.perf_counter()
        consensus_for_estimates(meta, estimates, cfg.consensus.tol)
        sizes = {i: plan.views[i].size for i in meta}
        saved = SavedEstimates(meta, estimates, sizes, seconds, time.perf_counter() - t0)
        if cache is not None and key is not None:
            cache.parent.mkdir(parents=True, exist_ok=True)
            write_estimates(cache, saved, key)
    solved = solve_states(saved.meta, saved.estimates, room_solve or RoomSolveConfig())
    return SceneRun(
        scene=read_scene(scene_dir, load_images=False),
        sizes=saved.sizes,
        meta=saved.meta,
        states=solved.states,
        groups=solved.groups,
        seconds={"method": saved.seconds, "consensus": saved.consensus_s, "room_solve": solved.solve_s},
    )


def score_states(run: SceneRun) -> dict[str, StateScores]:
    """Per state: wall errors (per view, fused), coherency, depth RMSE, scale error of one scene."""
    # lazy: keeps this module free of PIL, kornia, shapely until it is needed
    from layoutmvs.eval.layout3d_eval import true_layout_range
    from layoutmvs.metrics import depth_rmse

    scene, meta, states = run.scene, run.meta, run.states
    rooms = {r.id: r for r in scene.rooms}
    idx = sorted(meta)
    layouts = {i: meta[i][3] for i in idx}
    poses = {i: np.asarray(meta[i][2], dtype=np.float64) for i in idx}
    matches = {}
    for i in idx:
        room = rooms[scene.panoramas[i].room]
        matches[i] = wall_matches(poses[i], states["prior"][i].planes, layouts[i], room.floor_polygon)
    truth = {}
    for i in idx:
        H, W = run.sizes[i]
        truth[i] = true_layout_range(scene.panoramas[i], rooms[scene.panoramas[i].room], H, W)
    masks = _covisible(truth, poses)
    out: dict[str, StateScores] = {}
    for name, st in states.items():
        errs = {i: wall_errors(poses[i], st[i].planes, matches[i]) for i in idx}
        ranges = _ranges(st, layouts, poses)
        coh = _coherency(ranges, poses)
        coh_vis = _coherency(ranges, poses, masks)
        rows = []
        for i in idx:
            true_h = float(poses[i][2, 3]) - rooms[scene.panoramas[i].room].floor_z
            rows.append(
                ViewScore(
                    depth_rmse=depth_rmse(ranges[i].to(torch.float64), truth[i]),
                    scale_error=abs(float(st[i].planes[1, 3]) - true_h),
                    coherency=coh.get(i),
                    coherency_covisible=coh_vis.get(i),
                )
            )
        out[name] = StateScores(errs, rows, [])
    # fused: one error per world wall of the room solve (its elements' world_plane)
    fused: dict[str, list[float]] = {name: [] for name in states}
    walls: dict[tuple[str, int], list[tuple[int, int]]] = {}
    for i in idx:
        info = states["room_solve"][i].info.get("room_solve")
        if info is None:
            continue
        room = scene.panoramas[i].room
        for e, el in enumerate(info["elements"]):
            if e >= 2 and (e - 2) in matches[i]:
                walls.setdefault((str(room), el["room_plane"]), []).append((i, e - 2))
    for members in walls.values():
        for name in states:
            signed = [out[name].errors[i][k] for i, k in members]
            fused[name].append(abs(statistics.fmean(signed)))
    for name in states:
        out[name].fused.extend(fused[name])
    return out


def speed_figures(views: int = 12, height: int = 256, seed: int = 0, preset: str = "furnished") -> dict[str, Any]:
    """One room of ``views`` panoramas reconstructed with ``photometric``: the room solve's share of the time."""
    # lazy: keeps this module free of PIL, kornia, shapely until it is needed
    from layoutmvs.formats.folder import write_scene
    from layoutmvs.pipeline.config import ReconstructConfig
    from layoutmvs.pipeline.reconstruct import reconstruct_scene
    from layoutmvs.synthetic.generate import GeneratorConfig, generate_scene

    with tempfile.TemporaryDirectory() as tmp:
        cfg = GeneratorConfig(preset=preset, height=height, views_min=views, views_max=views)
        scene = write_scene(generate_scene(seed, 0, cfg), Path(tmp) / "scene")
        rec = reconstruct_scene(scene, Path(tmp) / "out", ReconstructConfig(method="photometric"), progress=False)
    summary = rec.summary
    solve_s = sum(g.get("seconds", 0.0) for g in summary.extra.get("room_solve") or [])
    total = float((summary.timings or {})["total_s"])
    return {
        "views": len(summary.panoramas),
        "total_s": round(total, 3),
        "room_solve_s": round(solve_s, 4),
        "share": round(solve_s / total, 5) if total > 0 else None,
        "target_share": 0.10,
    }


def bench_room_solve(
    rooms: int = 12,
    views: tuple[int, int] = (3, 4),
    height: int = 256,
    preset: str = "furnished",
    seed: int = 100,
    layouts: Sequence[str] = ("predicted", "true"),
    methods: Sequence[str] = ("photometric",),
    scenes_dir: str | Path | None = None,
    room_solve: Any = None,
    speed_views: int = 0,
    estimates_dir: str | Path | None = None,
    progress: bool = False,
) -> dict[str, Any]:
    """The figures of the module docstring, as one JSON-ready dict."""
    # lazy: keeps this module free of PIL, kornia, shapely until it is needed
    from layoutmvs.pipeline.config import RoomSolveConfig
    from layoutmvs.synthetic.generate import GeneratorConfig, generate_scenes

    for lay in layouts:
        if lay not in ("predicted", "true"):
            raise ValueError(f"layouts: expected 'predicted' or 'true', got {lay!r}")
    rs = room_solve or RoomSolveConfig()
    t_start = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        if scenes_dir is None:
            config = GeneratorConfig(
                preset=preset, height=int(height), views_min=int(views[0]), views_max=int(views[1])
            )
            scenes = generate_scenes(Path(tmp) / "scenes", rooms, seed=seed, config=config, progress=False)
        else:
            root = Path(scenes_dir)
            scenes = sorted(p for p in root.iterdir() if (p / "scene.json").is_file())[:rooms]
            if not scenes:
                raise FileNotFoundError(f"scenes-dir: no scene folder under {str(root)!r}")
        results: dict[str, Any] = {}
        for method in methods:
            for lay in layouts:
                key = f"{method}/{lay}"
                pooled: dict[str, dict[str, list[Any]]] = {}
                secs: dict[str, list[float]] = {"method": [], "room_solve": [], "consensus": []}
                iters, solved_walls, shared = [], [], []
                for s in scenes:
                    run = scene_states(Path(s), method, lay, seed, rs, estimates_dir)
                    scored = score_states(run)
                    for name, sc in scored.items():
                        p = pooled.setdefault(
                            name,
                            {k: [] for k in ("per_view", "gated", "fused", *_ROW_METRICS)},
                        )
                        p["per_view"] += [abs(e) for errs in sc.errors.values() for e in errs.values()]
                        prior_errs = scored["prior"].errors
                        p["gated"] += [
                            abs(e)
                            for i, errs in sc.errors.items()
                            for k, e in errs.items()
                            if abs(prior_errs[i][k]) < GATE
                        ]
                        p["fused"] += sc.fused
                        for row in sc.rows:
                            for m in _ROW_METRICS:
                                p[m].append(getattr(row, m))
                    secs["method"] += list(run.seconds["method"].values())
                    secs["room_solve"].append(run.seconds["room_solve"])
                    secs["consensus"].append(run.seconds["consensus"])
                    for g in run.groups:
                        if g.get("solved"):
                            iters.append(g["iterations"])
                            solved_walls.append(g["walls"])
                            shared.append(g["shared_walls"])
                    if progress:
                        print(f"[bench room-solve] {key} {Path(s).name}", flush=True)
                res: dict[str, Any] = {
                    name: {
                        "wall_error": {
                            "per_view": _stats(p["per_view"]),
                            "per_view_gated": _stats(p["gated"]),
                            "fused": _stats(p["fused"]),
                        },
                        **{m: _stats(p[m]) for m in _ROW_METRICS},
                    }
                    for name, p in pooled.items()
                }
                res["ratio"] = _ratios(res)
                view_s = sum(secs["method"])
                res["seconds"] = {
                    "method_per_view": round(view_s / max(len(secs["method"]), 1), 4),
                    "room_solve_per_room": round(statistics.fmean(secs["room_solve"]), 4),
                    "room_solve_share": round(sum(secs["room_solve"]) / max(view_s + sum(secs["room_solve"]), 1e-9), 5),
                }
                res["solve"] = {
                    "rooms": len(iters),
                    "walls_per_room": _stats(solved_walls)["mean"],
                    "shared_walls_per_room": _stats(shared)["mean"],
                    "iterations": _stats(iters),
                }
                res["panoramas"] = len(pooled["prior"]["depth_rmse"])
                results[key] = res
    out: dict[str, Any] = {
        "settings": {
            "rooms": len(scenes),
            "views": list(views),
            "height": height,
            "preset": preset,
            "seed": seed,
            "layouts": list(layouts),
            "methods": list(methods),
            "scenes_dir": None if scenes_dir is None else str(scenes_dir),
            "estimates_dir": None if estimates_dir is None else str(estimates_dir),
            "room_solve": {k: v for k, v in vars(rs).items()},
        },
        "results": results,
    }
    if speed_views:
        out["speed"] = speed_figures(speed_views, height, seed, preset)
    out["seconds"] = round(time.perf_counter() - t_start, 2)
    return out


def _ratios(res: dict[str, Any]) -> dict[str, float | None]:
    def r(a: Any, b: Any) -> float | None:
        return round(a / b, 4) if a is not None and b not in (None, 0) else None

    rs, pr, co = res["room_solve"], res["prior"], res["consensus"]
    return {
        "wall_error_per_view_vs_prior": r(rs["wall_error"]["per_view"]["mean"], pr["wall_error"]["per_view"]["mean"]),
        "wall_error_per_view_gated_vs_prior": r(
            rs["wall_error"]["per_view_gated"]["mean"], pr["wall_error"]["per_view_gated"]["mean"]
        ),
        "wall_error_fused_vs_prior": r(rs["wall_error"]["fused"]["mean"], pr["wall_error"]["fused"]["mean"]),
        "wall_error_per_view_vs_consensus": r(
            rs["wall_error"]["per_view"]["mean"], co["wall_error"]["per_view"]["mean"]
        ),
        "coherency_vs_consensus": r(rs["coherency"]["mean"], co["coherency"]["mean"]),
        "coherency_covisible_vs_consensus": r(rs["coherency_covisible"]["mean"], co["coherency_covisible"]["mean"]),
        "depth_rmse_vs_consensus": r(rs["depth_rmse"]["mean"], co["depth_rmse"]["mean"]),
    }
