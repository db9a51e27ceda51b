"""``layoutmvs demo``: generate synthetic rooms, reconstruct them with every method, evaluate, print the table.

The default is a small run (2 rooms of 3 panoramas at 256 x 512, a few minutes on two CPU cores);
``--rooms 50 --views 3 4`` is the README's benchmark.
"""

from __future__ import annotations

import argparse

from layoutmvs.cli.options import add_device_option, device_from_args, emit, seed_type
from layoutmvs.pipeline.demo import DEMO_METHODS, FUSED_METHODS, compare_methods


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:

    p = sub.add_parser("demo", help="synthetic rooms -> every method -> metrics table and a picture")
    p.add_argument("--out", default="outputs/demo", help="output folder (default: outputs/demo)")
    p.add_argument("--rooms", type=int, default=2, help="rooms (scenes) to generate")
    p.add_argument("--views", type=int, nargs=2, default=(3, 3), metavar=("MIN", "MAX"), help="panoramas per room")
    p.add_argument("--height", type=int, default=256, help="panorama height (width 2x)")
    p.add_argument("--preset", default="furnished", choices=["furnished", "textured", "textureless", "real", "mixed"])
    p.add_argument("--methods", nargs="+", default=list(DEMO_METHODS), help="reconstruction methods")
    p.add_argument("--layouts", choices=["predicted", "true"], default="predicted", help="2D layouts to use")
    p.add_argument("--sources", type=int, default=3, help="source views per reference")
    p.add_argument("--workers", type=int, default=1, help="generator processes")
    p.add_argument(
        "--fuse",
        nargs="*",
        default=list(FUSED_METHODS),
        metavar="METHOD",
        help="methods whose reconstructions are also fused into one scene per room (`<method>+fusion` rows; "
        "`--fuse` alone: none)",
    )
    p.add_argument(
        "--ckpt",
        action="append",
        default=[],
        metavar="METHOD=PATH",
        help="a checkpoint for a method with weights, e.g. --ckpt learned=outputs/x/model.safetensors (repeatable; "
        "default: the shipped ones)",
    )
    p.add_argument("--seed", type=seed_type, default=0)
    add_device_option(p, "the methods and the layout network")
    p.add_argument(
        "--overwrite",
        action="store_true",
        help="replace an existing --out (only a demo output that layoutmvs wrote, holding nothing else)",
    )
    p.add_argument("--no-report", action="store_true", help="skip the HTML reports (OUT/report/)")
    p.add_argument(
        "--no-progress", "-q", "--quiet", dest="no_progress", action="store_true", help="no progress on stderr"
    )
    p.add_argument(
        "--json", action="store_true", help="print the result as one JSON object on stdout instead of the table"
    )
    p.set_defaults(func=_run)


def _ckpts(items: list[str]) -> dict[str, dict[str, str]]:
    out: dict[str, dict[str, str]] = {}
    for item in items:
        method, sep, path = item.partition("=")
        if not sep or not method or not path:
            raise ValueError(f"--ckpt: expected METHOD=PATH, got {item!r}")
        out[method] = {"ckpt": path}
    return out


def _check_counts(args: argparse.Namespace) -> None:
    """The counts, named by their options (the pipeline's messages name its parameters)."""
    for option, value in (("--rooms", args.rooms), ("--sources", args.sources), ("--workers", args.workers)):
        if value < 1:
            raise ValueError(f"{option}: expected an integer >= 1, got {value}")
    lo, hi = args.views
    if not 1 <= lo <= hi:
        raise ValueError(f"--views: expected MIN MAX with 1 <= MIN <= MAX, got {lo} {hi}")
    if args.height < 16 or args.height % 2:
        raise ValueError(f"--height: expected an even number >= 16, got {args.height}")


def _run(args: argparse.Namespace) -> int:

    _check_counts(args)
    device = device_from_args(args)
    result = compare_methods(
        args.out,
        rooms=args.rooms,
        views=tuple(args.views),
        height=args.height,
        preset=args.preset,
        seed=args.seed,
        methods=args.methods,
        layouts=args.layouts,
        sources=args.sources,
        workers=args.workers,
        overwrite=args.overwrite,
        progress=not args.no_progress,
        fuse=args.fuse,
        method_options=_ckpts(args.ckpt),
        report=not args.no_report,
        device=device,
    )
    lines = [result["table"], f"wrote {args.out}/table.md, metrics.json and reconstruction.png"]
    if not args.no_report:
        lines.append(f"report: {args.out}/report/index.html (open it in a browser)")
    data = {"out": args.out, "panoramas": result["panoramas"], "s_per_view": result["s_per_view"]}
    emit(args, lines, {**data, "results": result["results"]})
    return 0
