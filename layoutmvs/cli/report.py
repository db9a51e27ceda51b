"""``layoutmvs report``: a static HTML page (index.html + PNG pictures) of a reconstruction."""

from __future__ import annotations

import argparse

from layoutmvs.cli.options import add_output_options, emit, seed_type


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "report",
        help="an HTML report of a reconstruction: layouts over the panoramas, errors, floor plan, 3D views",
        description="Write REPORT_DIR/index.html and its pictures (img/*.jpg, img/*.png): per panorama the 2D layout "
        "over the image, each element's distance, measured / inferred flag, confidence and cost curve, the range-error "
        "map when the scene has its rooms; per room the fused floor plan, its dimensions and the mesh from four "
        "viewpoints; with --compare the reconstructions side by side with their metrics and error histogram. "
        "No script, no network: it opens from disk.",
    )
    p.add_argument("recon_dir", metavar="RECON_DIR", help="output folder of `layoutmvs reconstruct` or `fuse`")
    p.add_argument(
        "--scene",
        default=None,
        metavar="SCENE_DIR",
        help="the scene it was made from (default: the folder its summary.json names, when it still matches)",
    )
    p.add_argument(
        "--compare",
        nargs="+",
        default=[],
        metavar="OTHER_RECON_DIR",
        help="other reconstructions of the same scene, shown side by side",
    )
    p.add_argument("--out", required=True, metavar="REPORT_DIR", help="the report folder")
    p.add_argument("--max-width", type=int, default=1024, help="widest panorama picture in pixels (default 1024)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing report that layoutmvs wrote")
    p.add_argument(
        "--seed", type=seed_type, default=0, help="accepted like every command's; the report draws no random numbers"
    )
    add_output_options(p, quiet=False)
    p.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    # lazy: keeps this module free of PIL, kornia, shapely, torch, tqdm until it is needed
    from layoutmvs.report.build import write_report

    result = write_report(
        args.recon_dir,
        args.out,
        scene_dir=args.scene,
        compare=args.compare,
        overwrite=args.overwrite,
        max_width=args.max_width,
    )
    lines = [f"wrote {result.index} ({len(result.figures)} pictures); open it in a browser"]
    lines += [f"note: {n}" for n in result.notes]
    emit(args, lines, {k: getattr(result, k) for k in ("index", "reconstructions", "ground_truth", "notes")})
    return 0
