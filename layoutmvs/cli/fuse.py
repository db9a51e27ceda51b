"""``layoutmvs fuse``: fuse the per-view layouts of a reconstruction into one scene (paper Sec. 3.5)."""

from __future__ import annotations

import argparse
from typing import TypedDict

from layoutmvs.cli.options import add_output_options, emit


def _add_options(p: argparse.ArgumentParser) -> None:
    # lazy: keeps this module free of PIL, kornia, torch, tqdm until it is needed
    from layoutmvs.fusion.fuse import FUSION_MODES

    p.add_argument("--tol", type=float, default=0.1, help="distance (m) under which elements fuse (paper: 0.1)")
    p.add_argument("--angle-tol", type=float, default=10.0, help="largest angle (deg) between fused walls")
    p.add_argument("--min-overlap", type=float, default=0.3, help="smallest overlap of fused walls (of the shorter)")
    p.add_argument("--room-overlap", type=float, default=0.5, help="floor-polygon overlap that puts views in one room")
    p.add_argument("--inferred-weight", type=float, default=0.25, help="weight factor of inferred elements")
    p.add_argument(
        "--room-vote", type=float, default=0.0, help="fraction of views that must cover a room point (0: union)"
    )
    p.add_argument(
        "--mode",
        choices=FUSION_MODES,
        default="elements",
        help="elements: per-view layouts with fused planes; room: every view rendered from its fused room",
    )


def add_plan_options(p: argparse.ArgumentParser) -> None:
    """The storey plan's options (``fused/plan.json``), shared with ``layoutmvs tour``."""
    p.add_argument(
        "--manhattan",
        action=argparse.BooleanOptionalAction,
        default=False,
        help="snap the plan's walls to the storey's two dominant directions (default: off)",
    )
    p.add_argument(
        "--wall-thickness",
        type=float,
        default=0.15,
        metavar="T",
        help="the plan's thickness of a wall not seen from both sides, in the scene's units (default 0.15)",
    )
    p.add_argument(
        "--no-merge-open-plan",
        dest="merge_open_plan",
        action="store_false",
        help="keep the fused rooms whose views' floors overlap with no wall between them apart in the plan",
    )


class PlanOptions(TypedDict, total=False):
    """The storey plan's options given on the command line (:data:`~layoutmvs.fusion.plan.PLAN_OPTIONS`)."""

    manhattan: bool
    wall_thickness: float
    merge_open_plan: bool


class _FuseOptions(TypedDict):
    """:func:`~layoutmvs.fusion.fuse.fuse_records`'s options as ``layoutmvs fuse`` gives them."""

    tol: float
    angle_tol: float
    min_overlap: float
    room_overlap: float
    inferred_weight: float
    room_vote: float
    mode: str


def plan_options(args: argparse.Namespace) -> PlanOptions:
    """The plan options given (those left at their defaults are not passed, so fingerprints stay as they were)."""
    out = PlanOptions()
    if args.manhattan is not False:
        out["manhattan"] = args.manhattan
    if args.wall_thickness != 0.15:
        out["wall_thickness"] = args.wall_thickness
    if args.merge_open_plan is not True:
        out["merge_open_plan"] = args.merge_open_plan
    return out


def _options(args: argparse.Namespace) -> _FuseOptions:
    return {
        "tol": args.tol,
        "angle_tol": args.angle_tol,
        "min_overlap": args.min_overlap,
        "room_overlap": args.room_overlap,
        "inferred_weight": args.inferred_weight,
        "room_vote": args.room_vote,
        "mode": args.mode,
    }


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "fuse",
        help="fuse a reconstruction's per-view layouts into one scene (JSON, OBJ mesh, SVG floor plan)",
        description="Fuse PRED_DIR (written by `layoutmvs reconstruct`) into OUT_DIR: the per-view records with "
        "fused planes (evaluate them with `layoutmvs evaluate OUT_DIR SCENE_DIR`), scene_layout.json, "
        "plan.json (the storey plan), scene_layout.obj and floor_plan.svg. With --bench DIR instead, re-fuse "
        "every reconstruction of a "
        "`layoutmvs demo` output and print the table (base and fused rows).",
    )
    p.add_argument(
        "pred_dir", metavar="PRED_DIR", nargs="?", default=None, help="output folder of `layoutmvs reconstruct`"
    )
    p.add_argument("--out", default=None, metavar="OUT_DIR", help="output folder (required with PRED_DIR)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing OUT_DIR")
    p.add_argument("--bench", default=None, metavar="DEMO_DIR", help="a `layoutmvs demo` output to re-fuse")
    p.add_argument("--methods", nargs="+", default=None, help="with --bench: methods to fuse (default: all)")
    p.add_argument("--tag", default="fused", help="with --bench: DEMO_DIR/<tag>/ and <tag>.json / .md")
    _add_options(p)
    add_plan_options(p)
    add_output_options(p, quiet=False)
    p.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    if (args.pred_dir is None) == (args.bench is None):
        raise ValueError("give either PRED_DIR (with --out) or --bench DEMO_DIR")
    if args.bench is not None:
        from layoutmvs.pipeline.demo import fuse_benchmark

        result = fuse_benchmark(args.bench, methods=args.methods, tag=args.tag, **_options(args))
        emit(args, [result["table"], f"wrote {args.bench}/{args.tag}.md and {args.tag}.json"], result)
        return 0
    if args.out is None:
        raise ValueError("--out: required with PRED_DIR")
    # lazy: keeps this module free of PIL, kornia, torch, tqdm until it is needed
    from layoutmvs.fusion.fuse import fuse_reconstruction

    options = {**_options(args), **plan_options(args)}
    summary = fuse_reconstruction(args.pred_dir, args.out, overwrite=args.overwrite, **options)
    fusion = dict(summary.fusion or {})
    assert summary.method is not None  # fuse_reconstruction sets "<method>+fusion"
    how = f"{fusion.get('mode', '?')} mode, tol {fusion.get('tol', '?')} m"
    line = (
        f"fused {summary.method.removesuffix('+fusion')} ({how}) into {fusion.get('rooms', '?')} room(s): "
        f"wrote {args.out}/scene_layout.json, plan.json, scene_layout.obj and floor_plan.svg"
    )
    emit(args, [line], {"out": args.out, "method": summary.method, **fusion})
    return 0
