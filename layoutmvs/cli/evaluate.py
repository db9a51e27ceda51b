"""``layoutmvs evaluate``: depth RMSE, scale error, coherency, 2D / 3D IoU of a reconstruction."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

#: The ``written_by`` of the ``--out`` file: ``--overwrite`` replaces only such a file.
WRITTEN_BY = "layoutmvs evaluate"


def register(sub: argparse._SubParsersAction) -> None:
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
    p.set_defaults(func=_run)


def _owned(path: Path) -> bool:
    from layoutmvs.data.outdir import json_written_by

    return json_written_by(path, WRITTEN_BY)


def _run(args: argparse.Namespace) -> int:
    from layoutmvs.data.outdir import check_output_file, write_output_file
    from layoutmvs.eval.layout3d_eval import evaluate_reconstruction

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
    print(json.dumps(brief, indent=2, allow_nan=False))
    return 0
