"""``layoutmvs register``: poses from the panoramas alone (a scene folder with ``registration.json``)."""

from __future__ import annotations

import argparse
import textwrap

from layoutmvs.cli.importer import add_max_width_option
from layoutmvs.cli.options import (
    add_device_option,
    add_output_options,
    device_from_args,
    emit,
    progress_logger,
    seed_type,
)
from layoutmvs.pipeline.config import LAYOUT_SOURCES


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "register",
        help="poses from the panoramas alone: a scene folder (import format) with registration.json",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description=textwrap.fill(
            "Estimate the poses of the panoramas of PANOS_DIR from their 2D layouts and pixels (no SfM): every "
            "pair aligned corner-to-corner and wall-to-wall under the Manhattan yaw offsets, verified by "
            "photometry through the layouts' planes (warp and top view, ratio test), then yaw averaging and a "
            "translation solve over the verified pairs. Writes SCENE (units camera-heights, or m with "
            "--camera-height) with registration.json: the components, per pair the hypotheses and scores, per "
            "panorama its confidence or why it is unregistered. Unregistered panoramas get no pose. Exit 3: "
            "some panoramas are unregistered.",
            width=100,
        ),
    )
    p.add_argument("panos_dir", metavar="PANOS_DIR", help="the folder of panoramas (2:1 equirectangular)")
    p.add_argument("--out", required=True, metavar="SCENE", help="the scene folder to write")
    p.add_argument(
        "--camera-height", type=float, default=None, metavar="H", help="the tripod's height (m): a metric scene"
    )
    add_max_width_option(p)
    add_device_option(p, "the layout network")
    p.add_argument("--seed", type=seed_type, default=0)
    p.add_argument(
        "--layout-source",
        choices=LAYOUT_SOURCES,
        default="network",
        help="where the 2D layouts come from: the shipped layout network (default) or the line prior",
    )
    p.add_argument(
        "--layouts", default=None, metavar="DIR", help="HorizonNet JSON layouts <id>.json, used where present"
    )
    p.add_argument(
        "--cross-room",
        action="store_true",
        help="also link rooms through their doorways (experimental: joins more rooms, some at wrong poses)",
    )
    p.add_argument(
        "--features",
        action="store_true",
        help="also try each pair's SIFT matches (an upright pose by RANSAC, scaled by the layouts; needs pycolmap)",
    )
    p.add_argument(
        "--no-floor-search",
        dest="floor_search",
        action="store_false",
        help="register pairs with predicted layouts by the layouts alone, without the floor search",
    )
    p.add_argument("--overwrite", action="store_true", help="replace a scene folder that layoutmvs wrote")
    add_output_options(p, quiet=True)
    p.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    # lazy: keeps this module free of kornia, scipy, shapely, torch, tqdm until it is needed
    from layoutmvs.pipeline.register import RegisterConfig, register_panoramas

    cfg = RegisterConfig(
        camera_height=args.camera_height,
        max_width=args.max_width,
        device=device_from_args(args),
        seed=args.seed,
        layout_source=args.layout_source,
        layouts_dir=args.layouts,
        cross_room=args.cross_room,
        floor_search=args.floor_search,
        features=args.features,
    )
    if args.layouts is not None:
        from layoutmvs.io.filekind import check_folder

        check_folder(args.layouts, "--layouts", f"--layouts {args.layouts!r}: not a folder")
    log = progress_logger("layoutmvs register", args.quiet)
    rec = register_panoramas(args.panos_dir, args.out, cfg, overwrite=args.overwrite, log=log)
    n = len(rec.panoramas)
    sizes = [len(c.panoramas) for c in rec.components]
    unregistered = rec.unregistered
    line = (
        f"wrote {args.out}: {n - len(unregistered)} of {n} panoramas registered in {len(sizes)} "
        f"component(s) {sizes} ({rec.units})"
    )
    if unregistered:
        shown = ", ".join(unregistered[:5]) + (" ..." if len(unregistered) > 5 else "")
        line += f"; unregistered: {shown}"
    emit(args, [line], rec.to_json())
    return 3 if unregistered else 0
