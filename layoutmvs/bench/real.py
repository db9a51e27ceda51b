"""2D layout quality of a layout network on real photographs (the real fixtures, ``../shared/fixtures/real``).

Two fixtures (their README says where they come from and under which licences; they are never copied
into this repository):

* ``lgtnet_demo``: one Matterport3D panorama with a hand-made layout (PanoAnnotator JSON, metres,
  camera 1.6 m above the floor). Figures: the 2D IoU of the predicted floor polygon against the
  hand-made one at the true camera height (``iou_2d``), the same for the parts of the floor the camera
  sees (``iou_visible``, :func:`~layoutmvs.layout.lift.visible_floor_polygon` of each layout), and the
  layout-depth RMSE of the two lifted rooms over every pixel (``depth_rmse``, m).
* ``zind_pair_1050``: two ZInD panoramas of one open space with their relative pose and the floor
  polygon visible from both together (``joint_visible_layout``, ZInD units: camera heights, (x, y)
  swapped against docs/design.md). Each view's truth is *the part of that polygon the view sees*: rays
  cast from the view's position, one per image column, to their first crossing of the polygon's
  boundary (the star-shaped visible region). The prediction is the view's visible floor polygon at the
  true camera height (1), moved into pano 1's frame. Figure: ``iou_visible`` per view and their mean.
  With ``reconstruct=True`` (``bench real --reconstruct``) the pair is also reconstructed
  (:func:`zind_pair_reconstruction`: ``photometric``, predicted layouts, the room solve off and on): the
  camera heights (the truth is 1.0) and the 2D IoU of each view's floor polygon and of the fused room
  (:func:`~layoutmvs.fusion.fuse.fuse_records`, default settings) against ``joint_visible_layout``.

Every run also measures the Manhattan line prior (:mod:`layoutmvs.layout.line_prior`, docs/training.md, "A layout
prior from the panorama's lines"): ``out["line_prior"]`` holds both fixtures' figures of the prior alone
(``alone``: :func:`~layoutmvs.layout.line_prior.line_prior_layout`) and of the network combined with it
(``combined``: ``LayoutPredictor(..., line_prior=True)``), the same keys as the network's.

Everything is deterministic (no randomness at inference); ``seed`` is kept for the entry-point rule.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any, cast

import numpy as np
import torch

from layoutmvs.bench.adapt import ZIND_PAIR_POSES

__all__ = [
    "visible_region",
    "lgtnet_demo_figures",
    "zind_pair_figures",
    "zind_pair_reconstruction",
    "line_prior_figures",
    "real_layout_figures",
]


def visible_region(polygon_xy: np.ndarray, origin_xy: np.ndarray, num_rays: int = 1024) -> np.ndarray:
    """The part of a floor polygon seen from a point inside it: ``(num_rays, 2)`` star polygon.

    Vertex ``j`` is the first crossing of the ray at angle ``2 pi (j + 0.5) / num_rays`` with the
    polygon's boundary (so the parts behind a corner are cut off).
    """
    # lazy: keeps this module free of PIL, kornia, scipy, shapely until it is needed
    from layoutmvs.layout.room_layout import wall_hits

    poly = np.asarray(polygon_xy, dtype=np.float64)
    o = np.asarray(origin_xy, dtype=np.float64).reshape(2)
    a = 2 * math.pi * (np.arange(num_rays) + 0.5) / num_rays
    dirs = torch.from_numpy(np.stack([np.cos(a), np.sin(a)], -1))
    r_t, _, _ = wall_hits(poly, o, dirs)
    r = r_t.numpy()
    if not np.isfinite(r).all():
        raise ValueError("visible_region: the origin is not inside the polygon")
    return cast(np.ndarray, o + dirs.numpy() * r[:, None])


def _read_rgb(path: Path) -> np.ndarray:
    from PIL import Image

    with Image.open(path) as im:
        return np.asarray(im.convert("RGB"))


def lgtnet_demo_figures(folder: str | Path, predictor: Any) -> dict[str, float]:
    """Figures of ``predictor`` (a :class:`~layoutmvs.systems.layout_predict.LayoutPredictor`) on ``lgtnet_demo``."""
    # lazy: keeps this module free of PIL, kornia, scipy, shapely until it is needed
    from layoutmvs.importers.write import panoannotator_layout
    from layoutmvs.layout.lift import layout_maps, layout_to_room, visible_floor_polygon
    from layoutmvs.metrics import iou_2d

    folder = Path(folder)
    data = json.loads((folder / "demo.json").read_text(encoding="utf-8"))
    image = _read_rgb(folder / "demo.png")
    H = image.shape[0]
    truth = panoannotator_layout(data, height=H, source=str(folder / "demo.json"))
    cam_h = float(data["cameraHeight"])
    pred, _ = predictor(image)
    r_true, _ = layout_maps(truth, cam_h, dtype=torch.float64)
    r_pred, _ = layout_maps(pred, cam_h, dtype=torch.float64)
    ok = torch.isfinite(r_true) & torch.isfinite(r_pred)
    return {
        "iou_2d": iou_2d(layout_to_room(pred, cam_h).polygon_xy, layout_to_room(truth, cam_h).polygon_xy),
        "iou_visible": iou_2d(visible_floor_polygon(pred, cam_h), visible_floor_polygon(truth, cam_h)),
        "depth_rmse": float(torch.sqrt(((r_pred - r_true)[ok] ** 2).mean())),
    }


def zind_pair_figures(folder: str | Path, predictor: Any) -> dict[str, Any]:
    """Figures of ``predictor`` on ``zind_pair_1050`` (per view and the mean)."""
    # lazy: keeps this module free of PIL, kornia, scipy, shapely until it is needed
    from layoutmvs.layout.lift import visible_floor_polygon
    from layoutmvs.metrics import iou_2d

    folder = Path(folder)
    pair = json.loads((folder / "pair.json").read_text(encoding="utf-8"))
    joint = np.asarray(pair["joint_visible_layout"], dtype=np.float64)[:, ::-1]  # ZInD (x, y) -> ours (y, x)
    views = []
    for entry in ZIND_PAIR_POSES["panoramas"]:  # the README's pose file: pano 1 at the origin
        name, t, yaw = entry["image"], np.array([entry["x"], entry["y"]]), math.radians(entry["yaw_deg"])
        image = _read_rgb(folder / name)
        pred, _ = predictor(image)
        c, s = math.cos(yaw), math.sin(yaw)
        seen = visible_floor_polygon(pred, 1.0) @ np.array([[c, -s], [s, c]]).T + t  # pano 1's frame
        truth = visible_region(joint, t, num_rays=image.shape[1])
        views.append({"panorama": name, "iou_visible": iou_2d(seen, truth)})
    return {"views": views, "iou_visible": float(np.mean([v["iou_visible"] for v in views]))}


def zind_pair_reconstruction(
    folder: str | Path, ckpt: str | Path | None = None, seed: int = 0, max_width: int = 1024
) -> dict[str, Any]:
    """``zind_pair_1050`` reconstructed with ``photometric`` (the layout network's 2D layouts), the room solve
    off and on: per run the camera heights (truth 1.0), each view's and the fused room's 2D IoU against
    ``joint_visible_layout`` (pano 1's frame, camera-height units), the room solve's summary and seconds."""
    import tempfile
    import time

    from layoutmvs.fusion.fuse import fuse_records
    from layoutmvs.importers.write import import_poses
    from layoutmvs.metrics import iou_2d
    from layoutmvs.pipeline.config import ReconstructConfig, RoomSolveConfig
    from layoutmvs.pipeline.reconstruct import reconstruct_scene

    folder = Path(folder)
    pair = json.loads((folder / "pair.json").read_text(encoding="utf-8"))
    joint = np.asarray(pair["joint_visible_layout"], dtype=np.float64)[:, ::-1].copy()  # ZInD (x, y) -> ours
    out: dict[str, Any] = {"truth_camera_height": 1.0}
    with tempfile.TemporaryDirectory(prefix="layoutmvs-bench-real-") as tmp:
        work = Path(tmp)
        (work / "poses.json").write_text(json.dumps(ZIND_PAIR_POSES), encoding="utf-8")
        scene = import_poses(folder, work / "poses.json", work / "scene", max_width=max_width)
        for tag, enabled in (("room_solve_off", False), ("room_solve_on", True)):
            config = ReconstructConfig(
                method="photometric",
                layout_ckpt=None if ckpt is None else str(ckpt),
                seed=seed,
                room_solve=RoomSolveConfig(enabled=enabled),
            )
            t0 = time.perf_counter()
            rec = reconstruct_scene(scene, work / tag, config, progress=False)
            seconds = time.perf_counter() - t0
            records = [v.to_json() for v in rec.views]  # what views/<id>.json holds
            rooms = fuse_records(records).scene["rooms"] if records else []
            out[tag] = {
                "camera_heights": {r["pano_id"]: round(float(r["camera_height"]), 4) for r in records},
                "view_iou_2d": {r["pano_id"]: round(iou_2d(np.asarray(r["floor_polygon"]), joint), 4) for r in records},
                "fused_rooms": len(rooms),
                "fused_iou_2d": round(iou_2d(np.asarray(rooms[0]["floor_polygon"]), joint), 4)
                if len(rooms) == 1
                else None,
                "room_solve": rec.summary.extra["room_solve"],
                "seconds": round(seconds, 2),
            }
    return out


def line_prior_figures(root: Path, ckpt: str | Path | None = None, tta: bool = False) -> dict[str, Any]:
    """The line prior alone and combined with the network on the fixtures under ``root`` (``None`` where absent)."""
    # lazy: keeps this module free of PIL, kornia, scipy, shapely until it is needed
    from layoutmvs.layout.line_prior import line_prior_layout
    from layoutmvs.systems.layout_predict import LayoutPredictor

    demo, pair = root / "lgtnet_demo", root / "zind_pair_1050"

    def alone(image: np.ndarray) -> tuple[Any, None]:
        return line_prior_layout(image)[0], None

    out: dict[str, Any] = {}
    for tag, predictor in (("alone", alone), ("combined", LayoutPredictor(ckpt, tta=tta, line_prior=True))):
        out[tag] = {
            "lgtnet_demo": lgtnet_demo_figures(demo, predictor) if (demo / "demo.json").is_file() else None,
            "zind_pair_1050": zind_pair_figures(pair, predictor) if (pair / "pair.json").is_file() else None,
        }
    return out


def real_layout_figures(
    fixtures: str | Path,
    ckpt: str | Path | None = None,
    tta: bool = False,
    seed: int = 0,
    reconstruct: bool = False,
    line_prior: bool = True,
) -> dict[str, Any]:
    """Both fixtures' figures for a layout checkpoint (``None``: the shipped one); absent fixtures are skipped.

    ``reconstruct``: also :func:`zind_pair_reconstruction` (``out["zind_pair_1050_reconstruction"]``);
    ``line_prior``: also :func:`line_prior_figures` (``out["line_prior"]``)."""
    # lazy: keeps this module free of PIL, kornia, scipy, shapely until it is needed
    from layoutmvs.systems.layout_predict import LayoutPredictor

    torch.manual_seed(seed)
    root = Path(fixtures)
    if not root.is_dir():
        raise FileNotFoundError(f"fixtures: {str(root)!r} is not a folder")
    predictor = LayoutPredictor(ckpt, tta=tta)
    out: dict[str, Any] = {"checkpoint": str(predictor.path), "tta": bool(tta)}
    demo, pair = root / "lgtnet_demo", root / "zind_pair_1050"
    out["lgtnet_demo"] = lgtnet_demo_figures(demo, predictor) if (demo / "demo.json").is_file() else None
    out["zind_pair_1050"] = zind_pair_figures(pair, predictor) if (pair / "pair.json").is_file() else None
    if out["lgtnet_demo"] is None and out["zind_pair_1050"] is None:
        raise FileNotFoundError(f"fixtures: neither lgtnet_demo nor zind_pair_1050 under {str(root)!r}")
    if line_prior:
        out["line_prior"] = line_prior_figures(root, ckpt=ckpt, tta=tta)
    if reconstruct and out["zind_pair_1050"] is not None:
        out["zind_pair_1050_reconstruction"] = zind_pair_reconstruction(pair, ckpt=ckpt, seed=seed)
    return out
