"""``layoutmvs import``: real datasets, one's own captures and other tools' 2D layouts into scene folders.

Sub-commands (formats: :mod:`layoutmvs.importers.write` and docs/design.md, "Pose files for
``layoutmvs import poses``"):

* ``import zind TOUR_DIR --out DIR``: one scene folder per room (or floor) of a ZInD tour;
* ``import s2d3d AREA_DIR --out DIR``: one 2D-3D-S area as a scene folder;
* ``import poses PANOS_DIR POSES_FILE --out DIR``: one's own panoramas and their poses;
* ``import colmap MODEL_DIR --images DIR --out DIR``: a COLMAP model's panoramas (EQUIRECTANGULAR cameras or
  COLMAP's panorama rigs), levelled;
* ``import opensfm RECONSTRUCTION_JSON --images DIR --out DIR``: an OpenSfM reconstruction's spherical
  panoramas, levelled;
* ``import layouts FORMAT SRC --out DIR``: 2D layouts (HorizonNet, LGT-Net, PanoAnnotator) as the
  HorizonNet JSON folder that ``layoutmvs reconstruct --layouts`` reads.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from typing import TypedDict

from layoutmvs.cli.options import add_output_options, emit, progress_logger

_MAX_WIDTH_HELP = (
    "panoramas wider than W are downscaled to W x W/2 at import (default 8192, the largest a scene folder "
    "holds; an even number from 64 to 8192); the source path and size are kept in scene.json's "
    "metadata.image_sources"
)


def add_max_width_option(parser: argparse.ArgumentParser) -> None:
    """``--max-width W`` of every import (and of ``tour``'s import step)."""
    parser.add_argument("--max-width", type=int, default=8192, metavar="W", help=_MAX_WIDTH_HELP)


def _sfm_options(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--images", required=True, metavar="DIR", help="the folder the model's image names are in")
    parser.add_argument("--out", required=True, metavar="DIR")
    parser.add_argument(
        "--units",
        choices=["m", "unknown"],
        default="unknown",
        help="m: the model is metric; unknown (default): its own scale, kept and said so in scene.json",
    )
    parser.add_argument(
        "--camera-height",
        type=float,
        default=None,
        metavar="H",
        help="the cameras' known height above the floor in metres (a tripod), recorded in scene.json; "
        "`layoutmvs tour` makes a tour in unknown units metric from it",
    )
    parser.add_argument(
        "--level-tol",
        type=float,
        default=2.0,
        metavar="DEG",
        help="a panorama tilted more than this from the tour's up is resampled upright (default 2)",
    )
    parser.add_argument(
        "--max-tilt",
        type=float,
        default=20.0,
        metavar="DEG",
        help="a panorama tilted more than this is refused: the tour was not captured levelled (default 20)",
    )
    parser.add_argument(
        "--no-resample", action="store_true", help="refuse a panorama tilted more than --level-tol instead"
    )
    parser.add_argument("--name", default=None, help="scene name (default: the model's folder or file name)")
    parser.add_argument("--overwrite", action="store_true")
    add_max_width_option(parser)
    add_output_options(parser)


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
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
    add_max_width_option(z)
    z.set_defaults(func=_zind)

    s = isub.add_parser("s2d3d", help="a 2D-3D-S area -> one scene folder")
    s.add_argument("area_dir", metavar="AREA_DIR")
    s.add_argument("--out", required=True, metavar="DIR")
    s.add_argument("--overwrite", action="store_true")
    add_max_width_option(s)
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
    add_max_width_option(q)
    q.add_argument("-q", "--quiet", action="store_true", help="no progress on stderr")
    q.set_defaults(func=_poses)

    c = isub.add_parser(
        "colmap",
        help="a COLMAP model (text or binary) of panoramas -> one levelled scene folder",
        description="MODEL_DIR holds cameras, images (and rigs, frames, points3D) as .bin or .txt. Panoramas: "
        "images of EQUIRECTANGULAR cameras, or frames of a rig of pinhole virtual cameras as COLMAP's "
        "panorama_sfm.py writes them (images '<camera folder>/<panorama name>'). Needs the extra 'colmap' "
        "(pycolmap).",
    )
    c.add_argument("model_dir", metavar="MODEL_DIR")
    _sfm_options(c)
    c.set_defaults(func=_colmap)

    o = isub.add_parser(
        "opensfm",
        help="an OpenSfM reconstruction.json of spherical panoramas -> one levelled scene folder",
        description="RECONSTRUCTION_JSON: OpenSfM's reconstruction.json (shots of spherical / equirectangular "
        "cameras; rotation and translation world-to-camera).",
    )
    o.add_argument("reconstruction", metavar="RECONSTRUCTION_JSON")
    o.add_argument(
        "--reconstruction",
        dest="index",
        type=int,
        default=0,
        metavar="N",
        help="which reconstruction of the file (default 0, the largest)",
    )
    _sfm_options(o)
    o.set_defaults(func=_opensfm)

    lay = isub.add_parser("layouts", help="other tools' 2D layouts -> DIR/<id>.json (HorizonNet JSON)")
    lay.add_argument("format", choices=["horizonnet", "lgtnet", "panoannotator"], metavar="FORMAT")
    lay.add_argument("src", metavar="SRC", help="a layout file or a folder of them")
    lay.add_argument("--out", required=True, metavar="DIR")
    lay.add_argument("--id", default=None, help="panorama id of a single file (default: its file stem)")
    lay.add_argument("--height", type=int, default=512, help="image height of label_cor pixels (width 2H)")
    lay.add_argument("--overwrite", action="store_true")
    lay.set_defaults(func=_layouts)


def _zind(args: argparse.Namespace) -> int:
    # lazy: keeps this module free of PIL, kornia, shapely, torch, tqdm until it is needed
    from layoutmvs.importers.write import import_zind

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
    # lazy: keeps this module free of PIL, kornia, shapely, torch, tqdm until it is needed
    from layoutmvs.importers.write import import_s2d3d

    path = import_s2d3d(args.area_dir, args.out, overwrite=args.overwrite, max_width=args.max_width)
    print(f"wrote scene folder {path}")
    return 0


def _poses(args: argparse.Namespace) -> int:
    # lazy: keeps this module free of PIL, kornia, shapely, torch, tqdm until it is needed
    from layoutmvs.importers.write import import_poses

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


class _SfmOptions(TypedDict):
    """:func:`~layoutmvs.importers.sfm_import.import_sfm`'s options as ``import colmap`` / ``import opensfm``
    give them."""

    units: str | None
    camera_height: float | None
    level_tol_deg: float
    max_tilt_deg: float
    resample: bool
    max_width: int
    name: str | None
    overwrite: bool
    log: Callable[[str], None] | None


def _sfm_kwargs(args: argparse.Namespace) -> _SfmOptions:
    return {
        "units": args.units,
        "camera_height": args.camera_height,
        "level_tol_deg": args.level_tol,
        "max_tilt_deg": args.max_tilt,
        "resample": not args.no_resample,
        "max_width": args.max_width,
        "name": args.name,
        "overwrite": args.overwrite,
        "log": progress_logger("layoutmvs import", args.quiet),
    }


def _sfm_summary(args: argparse.Namespace, path: object) -> int:
    from pathlib import Path

    from layoutmvs.io.jsonfile import read_json_file

    data = read_json_file(Path(str(path)) / "scene.json", "scene.json")
    meta, units = data["metadata"], data["units"]
    lev = meta["levelling"]
    for note in meta.get("notes", []):
        print(f"layoutmvs import: warning: {note}", file=sys.stderr)
    n, tilt = len(meta["model_names"]), lev["tilt"]
    line = (
        f"wrote scene folder {path}: {n} panorama(s), units {units}, the cameras' ups within "
        f"{tilt['max_deg']:.2f} degrees of the tour's up (median {tilt['median_deg']:.2f}), "
        f"{len(lev['resampled'])} resampled upright"
    )
    data = {
        "scene": str(path),
        "panoramas": n,
        "units": units,
        "camera_height": meta.get("camera_height"),
        "tilt": tilt,
        "resampled": lev["resampled"],
        "notes": meta.get("notes", []),
    }
    emit(args, [line], data)
    return 0


def _colmap(args: argparse.Namespace) -> int:
    # lazy: keeps this module free of PIL, kornia, shapely, torch, tqdm until it is needed
    from layoutmvs.importers.write import import_colmap

    return _sfm_summary(args, import_colmap(args.model_dir, args.images, args.out, **_sfm_kwargs(args)))


def _opensfm(args: argparse.Namespace) -> int:
    # lazy: keeps this module free of PIL, kornia, shapely, torch, tqdm until it is needed
    from layoutmvs.importers.write import import_opensfm

    path = import_opensfm(args.reconstruction, args.images, args.out, index=args.index, **_sfm_kwargs(args))
    return _sfm_summary(args, path)


def _layouts(args: argparse.Namespace) -> int:
    # lazy: keeps this module free of PIL, kornia, shapely, torch, tqdm until it is needed
    from layoutmvs.importers.write import import_layouts

    paths = import_layouts(
        args.format, args.src, args.out, overwrite=args.overwrite, pano_id=args.id, height=args.height
    )
    print(f"wrote {len(paths)} layout(s) to {args.out}")
    return 0
