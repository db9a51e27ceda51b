"""``layoutmvs import``: real datasets, one's own captures and other tools' 2D layouts into scene folders.

Sub-commands (formats: :mod:`layoutmvs.data.importers` and docs/design.md, "Pose files for
``layoutmvs import poses``"):

* ``import zind TOUR_DIR --out DIR``: one scene folder per room (or floor) of a ZInD tour;
* ``import s2d3d AREA_DIR --out DIR``: one 2D-3D-S area as a scene folder;
* ``import poses PANOS_DIR POSES_FILE --out DIR``: one's own panoramas and their poses;
* ``import layouts FORMAT SRC --out DIR``: 2D layouts (HorizonNet, LGT-Net, PanoAnnotator) as the
  HorizonNet JSON folder that ``layoutmvs reconstruct --layouts`` reads.
"""

from __future__ import annotations

import argparse
import sys

from layoutmvs.cli.options import progress_logger

_MAX_WIDTH_HELP = (
    "panoramas wider than W are downscaled to W x W/2 at import (default 8192, the largest a scene folder "
    "holds; an even number from 64 to 8192); the source path and size are kept in scene.json's "
    "metadata.image_sources"
)


def _max_width_option(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--max-width", type=int, default=8192, metavar="W", help=_MAX_WIDTH_HELP)


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "import",
        help="bring datasets (ZInD, 2D-3D-S), own captures and 2D layouts into this project's folders",
        description="Import real data: ZInD tours and 2D-3D-S areas as scene folders, one's own panoramas "
        "with a pose file (JSON or CSV) as a scene folder, other tools' 2D layouts as a --layouts folder.",
    )
    isub = p.add_subparsers(dest="source", metavar="SOURCE")
    isub.required = True

    z = isub.add_parser("zind", help="a ZInD tour (zind_data.json + panos/) -> scene folders DIR/<room or floor>")
    z.add_argument("tour_dir", metavar="TOUR_DIR")
    z.add_argument("--out", required=True, metavar="DIR", help="parent folder of the scene folders")
    z.add_argument("--layout", choices=["visible", "complete", "raw"], default="visible")
    z.add_argument("--group", choices=["room", "floor"], default="room", help="one scene per complete room or floor")
    z.add_argument("--skip-missing", action="store_true", help="leave out panoramas whose image is missing")
    z.add_argument("--overwrite", action="store_true", help="replace scene folders layoutmvs wrote")
    _max_width_option(z)
    z.set_defaults(func=_zind)

    s = isub.add_parser("s2d3d", help="a 2D-3D-S area -> one scene folder")
    s.add_argument("area_dir", metavar="AREA_DIR")
    s.add_argument("--out", required=True, metavar="DIR")
    s.add_argument("--overwrite", action="store_true")
    _max_width_option(s)
    s.set_defaults(func=_s2d3d)

    q = isub.add_parser(
        "poses",
        help="own panoramas + a pose file (JSON or CSV) -> one scene folder",
        description='POSES_FILE: JSON {"panoramas": [{"image", "id"?, "T_world_cam" | "x", "y", "z", '
        '"yaw_deg", "room"?}], "units"?} or CSV with the header image,x,y,z,yaw_deg[,room][,id] '
        "(docs/design.md, 'Pose files for layoutmvs import poses'). Every image must be a relative path that "
        "resolves inside PANOS_DIR; 2:1, at least 64 x 32, at most 16384 x 8192.",
    )
    q.add_argument("panos_dir", metavar="PANOS_DIR")
    q.add_argument("poses_file", metavar="POSES_FILE")
    q.add_argument("--out", required=True, metavar="DIR")
    q.add_argument(
        "--units", choices=["m", "cm", "mm", "ft", "camera-heights"], default=None, help="overrides the file's units"
    )
    q.add_argument("--name", default=None, help="scene name (default: PANOS_DIR's name)")
    q.add_argument("--overwrite", action="store_true")
    _max_width_option(q)
    q.add_argument("-q", "--quiet", action="store_true", help="no progress on stderr")
    q.set_defaults(func=_poses)

    lay = isub.add_parser("layouts", help="other tools' 2D layouts -> DIR/<id>.json (HorizonNet JSON)")
    lay.add_argument("format", choices=["horizonnet", "lgtnet", "panoannotator"], metavar="FORMAT")
    lay.add_argument("src", metavar="SRC", help="a layout file or a folder of them")
    lay.add_argument("--out", required=True, metavar="DIR")
    lay.add_argument("--id", default=None, help="panorama id of a single file (default: its file stem)")
    lay.add_argument("--height", type=int, default=512, help="image height of label_cor pixels (width 2H)")
    lay.add_argument("--overwrite", action="store_true")
    lay.set_defaults(func=_layouts)


def _zind(args: argparse.Namespace) -> int:
    from layoutmvs.data.importers import import_zind

    paths, notes = import_zind(
        args.tour_dir,
        args.out,
        layout=args.layout,
        group=args.group,
        overwrite=args.overwrite,
        skip_missing=args.skip_missing,
        max_width=args.max_width,
    )
    for note in notes:
        print(f"layoutmvs import: warning: {note}", file=sys.stderr)
    print(f"wrote {len(paths)} scene folder(s) to {args.out}")
    return 0


def _s2d3d(args: argparse.Namespace) -> int:
    from layoutmvs.data.importers import import_s2d3d

    path = import_s2d3d(args.area_dir, args.out, overwrite=args.overwrite, max_width=args.max_width)
    print(f"wrote scene folder {path}")
    return 0


def _poses(args: argparse.Namespace) -> int:
    from layoutmvs.data.importers import import_poses

    path = import_poses(
        args.panos_dir,
        args.poses_file,
        args.out,
        units=args.units,
        name=args.name,
        overwrite=args.overwrite,
        max_width=args.max_width,
        log=progress_logger("layoutmvs import", args.quiet),
    )
    print(f"wrote scene folder {path}")
    return 0


def _layouts(args: argparse.Namespace) -> int:
    from layoutmvs.data.importers import import_layouts

    paths = import_layouts(
        args.format, args.src, args.out, overwrite=args.overwrite, pano_id=args.id, height=args.height
    )
    print(f"wrote {len(paths)} layout(s) to {args.out}")
    return 0
