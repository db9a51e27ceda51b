"""``layoutmvs bench adapt``: does self-training on a tour (``layoutmvs adapt``) help? One seeded JSON answer.

The sequence (every step seeded, so a rerun prints the same figures but the timings):

1. generate two sets of synthetic scenes of one preset: the **tour** (``scenes`` rooms, generator seed
   ``seed``) and a **held-out** set (``heldout`` rooms, seed ``seed + 1``) of the same kind;
2. ``evaluate-layout`` of the base checkpoint on both (2D IoU with the true camera height, against the
   whole room and against its visible part, 3D IoU, corner error);
3. the pseudo-labels' quality against the truth (:func:`pseudo_label_errors`): the mean absolute latitude
   error of the labels and of the base network's own predictions, each against the true boundaries, plain
   and weighted by the agreement weights;
4. ``adapt`` on the tour's scene folders (no labels read);
5. ``evaluate-layout`` of the adapted checkpoint on both sets.

:func:`bench_adapt_zind_pair` does the same on the real pair ``zind_pair_1050`` (two panoramas, no truth
but ``pair.json``'s ``joint_visible_layout``, the floor polygon both panoramas see together): the 2D IoU
of the fused room (``layoutmvs fuse``'s defaults) and of each view's floor polygon against it, before and
after adapting on the pair itself.

The tour's figures say whether adapt fits the tour it saw (transductive); the held-out figures whether it
carries over to other rooms of the same appearance. ``preset="real"`` (photo-real scenes) plugs in when the
generator has it; ``scenes_dir`` / ``heldout_dir`` take scene folders made elsewhere instead.
"""

from __future__ import annotations

import os
import tempfile
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["bench_adapt", "bench_adapt_zind_pair", "pseudo_label_errors", "ZIND_PAIR_POSES"]

#: The pose file of the real pair ``zind_pair_1050`` (README "Real captures"): camera heights, ZInD's (x, y)
#: swapped into this project's frame, pano 1 at the origin.
ZIND_PAIR_POSES: dict[str, Any] = {
    "units": "camera-heights",
    "panoramas": [
        {"image": "floor_01_partial_room_08_pano_18.jpg", "x": 0.0, "y": 0.0, "z": 1.0, "yaw_deg": 0.0},
        {"image": "floor_01_partial_room_05_pano_12.jpg", "x": 3.5898, "y": -0.0316, "z": 1.0, "yaw_deg": -0.505},
    ],
}

_KEYS = ("iou_2d_mean", "iou_2d_visible_mean", "iou_3d_mean", "corner_error_mean")


def _scene_dirs(root: Path) -> list[Path]:
    if (root / "scene.json").is_file():
        return [root]
    dirs = sorted(p for p in root.iterdir() if p.is_dir() and (p / "scene.json").is_file())
    if not dirs:
        raise FileNotFoundError(f"{str(root)!r}: no scene folder (no scene.json) in it")
    return dirs


def _scores(ckpt: Any, data: Path, height: int, seed: int) -> dict[str, float]:
    # lazy: keeps this module free of PIL, kornia, shapely, torch, tqdm until it is needed
    from layoutmvs.eval.layout_eval import evaluate_layout

    res = evaluate_layout(ckpt, data, height=height, seed=seed)
    return {k: res[k] for k in _KEYS if k in res} | {"panoramas": res["panoramas"]}


def pseudo_label_errors(
    scene_dirs: Sequence[Path], ckpt: Any, height: int, seed: int, **label_options: Any
) -> dict[str, Any]:
    """Latitude errors (rad) against the true boundaries: the pseudo-labels' and the base network's.

    For every labelled view with a true layout (``layout/<id>.json``): the true boundaries
    (:func:`~layoutmvs.layout.targets.horizonnet_targets` at ``2 height`` columns), the pseudo-label's and
    the network's (the predictor's post-processed layout, as ``reconstruct`` uses it). Returns the means
    over all columns (``label`` / ``prediction``) and weighted by the agreement weight (``label_weighted`` /
    ``prediction_weighted``), the number of views and the mean weight.
    """
    # lazy: keeps this module free of PIL, kornia, shapely, torch, tqdm until it is needed
    from layoutmvs.formats.folder import load_panorama, read_scene
    from layoutmvs.layout.lift import layout_to_room
    from layoutmvs.layout.room_layout import room_to_layout2d
    from layoutmvs.layout.targets import horizonnet_targets, rows_to_boundary
    from layoutmvs.pipeline.adapt import scene_pseudo_labels
    from layoutmvs.systems.layout_predict import LayoutPredictor

    predictor = LayoutPredictor(ckpt)
    W = 2 * int(height)
    err_l, err_p, wts = [], [], []
    for root in scene_dirs:
        with tempfile.TemporaryDirectory(prefix="layoutmvs-bench-adapt-") as tmp:
            got = scene_pseudo_labels(root, predictor.path, height, Path(tmp) / "rec", seed=seed, **label_options)
        scene = read_scene(root, load_images=False)
        by_id = {p.id: p for p in scene.panoramas}
        for lab in got.labels:
            pano = load_panorama(by_id[lab.pano_id], root)
            true = pano.layout
            if true is None:
                continue
            tb, _ = horizonnet_targets(true, width=W)
            assert pano.image is not None  # load_panorama read it
            pred, _ = predictor(pano.image)
            try:
                room = layout_to_room(pred.resized(int(height)), 1.0)
                lay = room_to_layout2d(room.polygon_xy, room.floor_z, room.ceiling_z, np.eye(4), int(height), W)
            except ValueError:
                continue
            assert lay.ceiling_boundary is not None and lay.floor_boundary is not None  # room_to_layout2d fills them
            pb = np.stack([rows_to_boundary(b, height) for b in (lay.ceiling_boundary, lay.floor_boundary)])
            err_l.append(np.abs(lab.boundary - tb).mean(axis=0))
            err_p.append(np.abs(pb - tb).mean(axis=0))
            wts.append(lab.weight.astype(np.float64))
            pano.image = None
    if not err_l:
        return {"views": 0}
    el, ep, w = np.stack(err_l), np.stack(err_p), np.stack(wts)
    return {
        "views": len(err_l),
        "label": round(float(el.mean()), 5),
        "prediction": round(float(ep.mean()), 5),
        "label_weighted": round(float((el * w).sum() / max(w.sum(), 1e-12)), 5),
        "prediction_weighted": round(float((ep * w).sum() / max(w.sum(), 1e-12)), 5),
        "mean_weight": round(float(w.mean()), 4),
    }


def bench_adapt(
    preset: str = "textureless",
    scenes: int = 6,
    heldout: int = 6,
    height: int = 128,
    seed: int = 0,
    steps: int = 300,
    ckpt: str | os.PathLike[str] | None = None,
    views: tuple[int, int] = (3, 5),
    jitter: float = 0.0,
    work_dir: str | os.PathLike[str] | None = None,
    scenes_dir: str | os.PathLike[str] | None = None,
    heldout_dir: str | os.PathLike[str] | None = None,
    diagnose: bool = True,
    adapt_options: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """Run the module docstring's sequence and return its figures (JSON-ready).

    Args:
        preset: the generator preset of both sets.
        scenes, heldout: rooms in the tour and in the held-out set.
        height: panorama height of the generated scenes and the network's input height.
        seed: generator seed of the tour (the held-out set: ``seed + 1``), and the seed of adapt.
        steps: adapt's fine-tuning steps.
        ckpt: the base layout checkpoint (default the shipped one).
        views: panoramas per room ``(min, max)``.
        jitter: the generator's per-view exposure / white-balance jitter.
        work_dir: where the scenes and the adapted checkpoint go (default a temporary folder, removed).
        scenes_dir, heldout_dir: existing scene folders (or folders of them) instead of generating.
        diagnose: also compute :func:`pseudo_label_errors` (one more reconstruction per tour scene).
        adapt_options: more :class:`~layoutmvs.pipeline.adapt.AdaptConfig` settings (``lr``, ``anchor_weight``,
            ``tau``, ...).
    """
    # lazy: keeps this module free of PIL, kornia, shapely, torch, tqdm until it is needed
    from layoutmvs.pipeline.adapt import AdaptConfig, adapt_layout
    from layoutmvs.synthetic.generate import GeneratorConfig, generate_scenes

    t0 = time.perf_counter()
    opts = dict(adapt_options or {})
    base = None if ckpt is None else str(ckpt)
    adapt_config = AdaptConfig.from_settings(  # checked before anything is generated
        steps=int(steps), seed=int(seed), ckpt=base, height=int(height), overwrite=True, **opts
    )
    with tempfile.TemporaryDirectory(prefix="layoutmvs-bench-adapt-") as tmp:
        work = Path(work_dir) if work_dir is not None else Path(tmp)
        work.mkdir(parents=True, exist_ok=True)
        config = GeneratorConfig(
            preset=preset, height=int(height), views_min=int(views[0]), views_max=int(views[1]), jitter=float(jitter)
        )
        if scenes_dir is None:
            generate_scenes(work / "tour", int(scenes), int(seed), config, overwrite=True, progress=False)
            tour = work / "tour"
        else:
            tour = Path(scenes_dir)
        if heldout_dir is None and int(heldout) > 0:
            generate_scenes(work / "heldout", int(heldout), int(seed) + 1, config, overwrite=True, progress=False)
            held: Path | None = work / "heldout"
        else:
            held = Path(heldout_dir) if heldout_dir is not None else None
        tour_dirs = _scene_dirs(tour)
        gen_s = time.perf_counter() - t0
        result: dict[str, Any] = {
            "preset": preset,
            "jitter": float(jitter),
            "height": int(height),
            "seed": int(seed),
            "steps": int(steps),
            "tour": {"scenes": len(tour_dirs), "before": _scores(ckpt, tour, height, seed)},
        }
        if held is not None:
            result["heldout"] = {"scenes": len(_scene_dirs(held)), "before": _scores(ckpt, held, height, seed)}
        if diagnose:
            names = ("tau", "single_weight", "method", "sources", "label", "distance_weighting", "room_vote", "votes")
            label_keys = {k: opts[k] for k in names if k in opts}
            result["pseudo_label_error_rad"] = pseudo_label_errors(tour_dirs, ckpt, height, seed, **label_keys)
        out = work / "adapted.safetensors"
        t1 = time.perf_counter()
        report = adapt_layout(tour_dirs, out, adapt_config)
        adapt_s = time.perf_counter() - t1
        result["tour"]["after"] = _scores(out, tour, height, seed)
        if held is not None:
            result["heldout"]["after"] = _scores(out, held, height, seed)
        record = report.to_json()
        result["adapt"] = {
            "views": len(report.views),
            "settings": record["settings"],
            "loss_before": record["loss_before"],
            "loss_after": record["loss_after"],
            "mean_weight": round(float(np.mean([v.mean_weight for v in report.views])), 4),
            "rounds": [{k: r[k] for k in ("round", "labelled", "agreement", "fine_tuned")} for r in record["rounds"]],
            "stopped": report.stopped,
            "timings": record["timings"],
        }
        for part in ("tour", "heldout"):
            if part in result:
                b, a = result[part]["before"], result[part]["after"]
                result[part]["delta"] = {k: round(a[k] - b[k], 4) for k in _KEYS if k in a and k in b}
        result["timings"] = {
            "generate_s": round(gen_s, 2),
            "adapt_s": round(adapt_s, 2),
            "total_s": round(time.perf_counter() - t0, 2),
        }
    return result


def _pair_scores(scene: Path, rec: Path, ckpt: Any, truth: np.ndarray, seed: int) -> dict[str, Any]:
    # lazy: keeps this module free of PIL, kornia, shapely, torch, tqdm until it is needed
    from layoutmvs.formats.reconstruction_io import read_reconstruction
    from layoutmvs.fusion.fuse import fuse_records
    from layoutmvs.metrics import iou_2d
    from layoutmvs.pipeline.config import ReconstructConfig
    from layoutmvs.pipeline.reconstruct import reconstruct_scene

    config = ReconstructConfig(layout_ckpt=None if ckpt is None else str(ckpt), seed=seed, overwrite=True)
    reconstruct_scene(scene, rec, config, progress=False)
    views = read_reconstruction(rec).views
    rooms = fuse_records(views).scene["rooms"]
    out: dict[str, Any] = {
        "camera_heights": {v.pano_id: round(v.camera_height, 4) for v in views},
        "view_iou_2d": {v.pano_id: round(iou_2d(v.floor_polygon, truth), 4) for v in views},
        "rooms": len(rooms),
    }
    if len(rooms) == 1:
        out["fused_iou_2d"] = round(iou_2d(np.asarray(rooms[0]["floor_polygon"]), truth), 4)
    return out


def bench_adapt_zind_pair(
    fixture: str | os.PathLike[str],
    steps: int = 300,
    seed: int = 0,
    ckpt: str | os.PathLike[str] | None = None,
    work_dir: str | os.PathLike[str] | None = None,
    adapt_options: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """2D IoU against ``joint_visible_layout`` of ``zind_pair_1050`` before and after adapting on the pair.

    Args:
        fixture: the folder ``zind_pair_1050`` (the two JPEGs and ``pair.json``).
        steps, seed, ckpt, adapt_options: :class:`~layoutmvs.pipeline.adapt.AdaptConfig` settings.
        work_dir: keep the scene folder, the reconstructions and the adapted checkpoint here.
    """
    import json

    from layoutmvs.importers.write import import_poses
    from layoutmvs.io.jsonfile import read_json_file
    from layoutmvs.pipeline.adapt import AdaptConfig, adapt_layout

    t0 = time.perf_counter()
    base = None if ckpt is None else str(ckpt)
    adapt_config = AdaptConfig.from_settings(
        steps=int(steps), seed=int(seed), ckpt=base, overwrite=True, **dict(adapt_options or {})
    )
    fx = Path(fixture)
    pair = read_json_file(fx / "pair.json", "zind_pair_1050 pair.json", dict)
    truth = np.asarray(pair["joint_visible_layout"], dtype=np.float64)[:, ::-1].copy()  # ZInD (x, y) -> (y, x)
    with tempfile.TemporaryDirectory(prefix="layoutmvs-bench-adapt-") as tmp:
        work = Path(work_dir) if work_dir is not None else Path(tmp)
        work.mkdir(parents=True, exist_ok=True)
        (work / "poses.json").write_text(json.dumps(ZIND_PAIR_POSES, indent=1), encoding="utf-8")
        scene = import_poses(fx, work / "poses.json", work / "scene", overwrite=True)
        result: dict[str, Any] = {"fixture": str(fx), "seed": int(seed), "steps": int(steps)}
        result["before"] = _pair_scores(scene, work / "rec_before", ckpt, truth, seed)
        out = work / "adapted.safetensors"
        report = adapt_layout([scene], out, adapt_config)
        result["after"] = _pair_scores(scene, work / "rec_after", out, truth, seed)
        record = report.to_json()
        result["adapt"] = {k: record[k] for k in ("views", "loss_before", "loss_after", "settings", "timings")}
        result["timings"] = {"total_s": round(time.perf_counter() - t0, 2)}
    return result
