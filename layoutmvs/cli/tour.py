"""``layoutmvs tour``: a real capture end to end (import -> adapt -> reconstruct -> fuse -> report), resumable."""

from __future__ import annotations

import argparse
import textwrap

from layoutmvs.cli.importer import add_max_width_option
from layoutmvs.cli.options import add_output_options, emit, progress_logger
from layoutmvs.cli.reconstruct import add_reconstruction_arguments, config_from_args


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    # lazy: keeps this module free of PIL, kornia, torch, tqdm until it is needed
    from layoutmvs.cli.fuse import add_plan_options
    from layoutmvs.fusion.fuse import FUSION_MODES
    from layoutmvs.methods.registry import available_methods

    methods = available_methods()
    p = sub.add_parser(
        "tour",
        help="a real capture end to end: import, adapt, reconstruct, fuse and report into one folder (resumable)",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description=textwrap.fill(
            "Import PANOS_DIR with POSES (a pose file that `layoutmvs import poses` reads, a COLMAP model folder, an "
            "OpenSfM reconstruction.json, or a scene folder; without POSES the panoramas are registered from "
            "their layouts and pixels alone, `layoutmvs register`), "
            "self-train the layout network on the tour when enough of its views see each other (`layoutmvs "
            "adapt`), reconstruct every panorama with it, fuse the views into rooms and write the HTML report. "
            "Every step's output is kept under DIR (scene/, adapt/, reconstruction/, fused/, report/) and "
            "DIR/tour.json says what ran, what was skipped and why. Run it again and a step whose output is "
            "complete and whose inputs and settings did not change is not redone. Exit 3: some panoramas "
            "failed (the others are reconstructed, fused and reported).",
            width=100,
        ),
    )
    p.add_argument("panos_dir", metavar="PANOS_DIR", help="the folder of panoramas the pose file names")
    p.add_argument(
        "poses",
        metavar="POSES",
        nargs="?",
        default=None,
        help="a pose file (JSON or CSV), a COLMAP model folder, an OpenSfM reconstruction.json or a scene folder; "
        "without it the poses come from the panoramas alone (layoutmvs register, the tour's first step)",
    )
    p.add_argument("--out", required=True, metavar="DIR", help="the tour folder (absent, empty or a previous tour)")
    p.add_argument(
        "--units",
        choices=["m", "cm", "mm", "ft", "camera-heights", "unknown"],
        default=None,
        help="overrides the pose file's units (a COLMAP / OpenSfM model: m or unknown, the default)",
    )
    p.add_argument(
        "--camera-height",
        type=float,
        default=None,
        metavar="H",
        help="a COLMAP / OpenSfM model's known camera height (m): makes a tour in unknown units metric; "
        "without POSES: the tripod's height, so the registered scene is metric",
    )
    p.add_argument("--name", default=None, help="scene name (default: PANOS_DIR's name)")
    add_max_width_option(p)
    p.add_argument("--no-adapt", action="store_true", help="do not self-train the layout network on the tour")
    p.add_argument("--adapt-steps", type=int, default=200, help="adapt's fine-tuning steps per round (default 200)")
    p.add_argument("--adapt-rounds", type=int, default=1, help="adapt's label -> fine-tune rounds at most (default 1)")
    p.add_argument(
        "--adapt-min-views",
        type=int,
        default=4,
        metavar="N",
        help="adapt only when at least N views have another view of their room nearby (default 4)",
    )
    p.add_argument(
        "--adapt-max-distance",
        type=float,
        default=8.0,
        metavar="M",
        help="metres within which two views of one room see each other (default 8)",
    )
    add_reconstruction_arguments(p, methods)
    p.add_argument(
        "--fuse-mode",
        choices=FUSION_MODES,
        default="room",
        help="room (default): every view rendered from its room's fused polygon; elements: fuse's default",
    )
    p.add_argument(
        "--fuse-tol",
        type=float,
        default=0.3,
        metavar="D",
        help="distance under which walls fuse, in the poses' units (m unless the capture says otherwise; 0.3)",
    )
    add_plan_options(p)
    p.add_argument("--no-report", action="store_true", help="stop after the fusion")
    add_output_options(p, quiet=True)
    p.set_defaults(func=_run)
    p.unknown_option_hints = {  # type: ignore[attr-defined]  # read by cli.main's unknown-option message
        "--overwrite": "a tour resumes in place: run the same command again and finished steps are kept "
        "(delete DIR to start over)"
    }


def _run(args: argparse.Namespace) -> int:
    # lazy: keeps this module free of PIL, kornia, torch, tqdm until it is needed
    from layoutmvs.cli.fuse import plan_options
    from layoutmvs.pipeline.tour import TourConfig, run_tour

    rc = config_from_args(args)  # the tour sets the adapted layout checkpoint and overwrite itself
    cfg = TourConfig(
        reconstruct=rc,
        units=args.units,
        name=args.name,
        max_width=args.max_width,
        camera_height=args.camera_height,
        adapt=not args.no_adapt,
        adapt_steps=args.adapt_steps,
        adapt_rounds=args.adapt_rounds,
        adapt_min_views=args.adapt_min_views,
        adapt_max_distance=args.adapt_max_distance,
        fuse_options={"mode": args.fuse_mode, "tol": args.fuse_tol, **plan_options(args)},
        report=not args.no_report,
    )
    log = progress_logger("layoutmvs tour", args.quiet, after_s=0.0)
    result = run_tour(args.panos_dir, args.poses, args.out, cfg, log=log)
    steps = result.steps
    heights = steps["reconstruct"].figures.get("camera_heights", [])
    shown = ", ".join(f"{h:.3f}" for h in heights[:6]) + (f" and {len(heights) - 6} more" if len(heights) > 6 else "")
    did = f"wrote the tour to {args.out}" if result.ran else f"the tour in {args.out} is up to date"
    line = f"{did} (adapt {steps['adapt'].status}; camera heights {shown}); " + (
        f"open {steps['report'].figures['index']}" if "report" in steps else f"fused rooms in {result.outputs['fuse']}"
    )
    emit(args, [line], result.to_json())
    return result.exit_code
