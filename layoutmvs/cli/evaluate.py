"""``layoutmvs evaluate``: depth RMSE, scale error, coherency, 2D / 3D IoU of a reconstruction."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from layoutmvs.cli.options import add_output_options, emit

#: The ``written_by`` of the ``--out`` file: ``--overwrite`` replaces only such a file.
WRITTEN_BY = "layoutmvs evaluate"


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "evaluate",
        help="evaluate a reconstruction against the scene's ground-truth rooms (JSON)",
        description="Compare PRED_DIR (written by `layoutmvs reconstruct`) with the rooms of SCENE_DIR: per "
        "panorama and mean depth RMSE, scale error, coherency, 2D / 3D IoU and delta1. Prints the method and the "
        'means as JSON; --out writes everything (per panorama, mean, median; with "written_by": '
        f'"{WRITTEN_BY}"). --out is never inside PRED_DIR or SCENE_DIR, and replaces an existing file only with '
        "--overwrite and only a file that evaluate wrote.",
    )
    p.add_argument("pred_dir", metavar="PRED_DIR", help="output folder of `layoutmvs reconstruct`")
    p.add_argument("scene_dir", metavar="SCENE_DIR", help="the scene folder, with rooms")
    p.add_argument("--out", default=None, metavar="metrics.json", help="write the full result here")
    p.add_argument(
        "--overwrite", action="store_true", help="replace an existing --out (only a file that evaluate wrote)"
    )
    add_output_options(p, quiet=False)
    p.set_defaults(func=_run)


def _owned(path: Path) -> bool:
    # lazy: keeps this module free of PIL, kornia, shapely, torch, tqdm until it is needed
    from layoutmvs.io.outdir import json_written_by

    return json_written_by(path, WRITTEN_BY)


def _run(args: argparse.Namespace) -> int:
    # lazy: keeps this module free of PIL, kornia, shapely, torch, tqdm until it is needed
    from layoutmvs.eval.layout3d_eval import evaluate_reconstruction
    from layoutmvs.io.outdir import check_output_file, write_output_file

    inputs = [args.pred_dir, args.scene_dir]
    kind = 'evaluate output (JSON with "written_by": "layoutmvs evaluate")'
    if args.out is not None:  # before the work
        check_output_file(args.out, args.overwrite, _owned, kind, inputs)
    result = evaluate_reconstruction(args.pred_dir, args.scene_dir)
    if args.out is not None:
        text = json.dumps({"written_by": WRITTEN_BY, **result}, indent=2, allow_nan=False) + "\n"
        write_output_file(args.out, text, overwrite=args.overwrite, owned=_owned, kind=kind, inputs=inputs)
    brief = {"method": result["method"], "scene": result["scene_name"], "count": result["count"], **result["mean"]}
    if result["failed"]:
        brief["failed"] = result["failed"]
    m = result["mean"]
    names: tuple[tuple[str, str, str], ...] = (
        ("depth_rmse", "depth RMSE", " m"),
        ("scale_error", "scale error", " m"),
        ("coherency", "coherency", " m"),
    )
    names += (("iou_2d", "2D IoU", ""), ("iou_3d", "3D IoU", ""))
    figures = ", ".join(f"{label} {m[k]:.3f}{unit}" for k, label, unit in names if isinstance(m.get(k), int | float))
    lines = [
        f"{result['method']} on {result['scene_name']}, {result['count']} panorama(s), means: {figures}",
        "(lower is better for the errors in metres, higher for the IoUs)",
    ]
    plan = result.get("plan")
    if plan is not None:
        brief["plan"] = {
            k: plan[k]
            for k in (
                "plan_iou",
                "room_iou",
                "area_error",
                "rooms",
                "overlap",
                "opening_recall",
                "opening_precision",
                "wall_thickness_error",
            )
        }
        shown = {
            k: "-" if plan[k] is None else f"{plan[k]:.3f}"
            for k in ("room_iou", "area_error", "opening_recall", "opening_precision")
        }
        lines.append(
            f"storey plan: plan IoU {plan['plan_iou']:.3f}, room IoU {shown['room_iou']}, area error "
            f"{shown['area_error']}, rooms {plan['rooms']['plan']} (true {plan['rooms']['true']}), overlap "
            f"{plan['overlap']:.4f}, opening recall {shown['opening_recall']}, "
            f"precision {shown['opening_precision']}"
        )
    if result["failed"]:
        lines.append(f"{len(result['failed'])} panorama(s) had failed to reconstruct and are not scored")
    if args.out is not None:
        lines.append(f"wrote {args.out}")
    emit(args, lines, brief)
    return 0
