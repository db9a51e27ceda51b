"""``layoutmvs evaluate``: depth RMSE, scale error, coherency, 2D / 3D IoU of a reconstruction."""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "evaluate",
        help="evaluate a reconstruction against the scene's ground-truth rooms (JSON)",
        description="Compare PRED_DIR (written by `layoutmvs reconstruct`) with the rooms of SCENE_DIR: per "
        "panorama and mean depth RMSE, scale error, coherency, 2D / 3D IoU and delta1. Prints the method and the "
        "means as JSON; --out writes everything (per panorama, mean, median).",
    )
    p.add_argument("pred_dir", metavar="PRED_DIR", help="output folder of `layoutmvs reconstruct`")
    p.add_argument("scene_dir", metavar="SCENE_DIR", help="the scene folder, with rooms")
    p.add_argument("--out", default=None, metavar="metrics.json", help="write the full result here")
    p.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    from layoutmvs.eval.layout3d_eval import evaluate_reconstruction

    result = evaluate_reconstruction(args.pred_dir, args.scene_dir)
    if args.out is not None:
        import os

        out = Path(args.out)
        if out.is_dir():
            raise ValueError(f"--out {str(out)!r}: is a folder; name the JSON file to write")
        out.parent.mkdir(parents=True, exist_ok=True)
        tmp = out.parent / f".{out.name}.tmp-{os.getpid()}"
        try:
            tmp.write_text(json.dumps(result, indent=2, allow_nan=False) + "\n", encoding="utf-8")
            os.replace(tmp, out)
        finally:
            tmp.unlink(missing_ok=True)
    brief = {"method": result["method"], "scene": result["scene_name"], "count": result["count"], **result["mean"]}
    if result["failed"]:
        brief["failed"] = result["failed"]
    print(json.dumps(brief, indent=2, allow_nan=False))
    return 0
