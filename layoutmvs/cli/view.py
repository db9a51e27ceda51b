"""``layoutmvs view``: one self-contained interactive 3D page of a reconstruction or fused scene."""

from __future__ import annotations

import argparse
import dataclasses

from layoutmvs.cli.options import add_output_options, emit


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "view",
        help="write one interactive 3D page (rooms, cameras, each view's layout) that opens from disk",
        description="Write DIR/index.html: the rooms of RECON_DIR (a `fuse` output; a `reconstruct` output is "
        "fused for the page with fuse's defaults) as meshes, each view's own layout (floor polygon and wall "
        "planes), the cameras and their headings, in one page with its plotly.js inside (nothing fetched: it "
        "opens from disk, offline). Orbit, zoom, and click the legend to hide or show a layer. Needs the "
        "'view' extra (plotly).",
    )
    p.add_argument("recon_dir", metavar="RECON_DIR", help="output folder of `layoutmvs fuse` or `reconstruct`")
    p.add_argument("--out", required=True, metavar="DIR", help="the folder to write (index.html)")
    p.add_argument(
        "--scene",
        default=None,
        metavar="SCENE_DIR",
        help="the scene it was made from, for its units (default: the folder its summary names)",
    )
    p.add_argument("--overwrite", action="store_true", help="replace DIR if `layoutmvs view` wrote it")
    add_output_options(p, quiet=False)
    p.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    # lazy: keeps this module free of PIL until it is needed
    from layoutmvs.report.view3d import write_view

    result = write_view(args.recon_dir, args.out, scene_dir=args.scene, overwrite=args.overwrite)
    how = " (fused for the page with fuse's defaults)" if result.fused_here else ""
    line = (
        f"wrote {result.index} ({result.bytes / 1e6:.1f} MB, self-contained): {len(result.rooms)} room(s)"
        f"{how}, {len(result.views)} view(s), lengths in {result.units_note}"
    )
    emit(args, [line], dataclasses.asdict(result))
    return 0
