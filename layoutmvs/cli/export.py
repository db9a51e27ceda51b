"""``layoutmvs export``: a fused scene as GLB / PLY (3D viewers), DXF (CAD) or GeoJSON (maps), one file."""

from __future__ import annotations

import argparse
from typing import Any

from layoutmvs.cli.options import add_output_options, emit


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    # lazy: keeps this module free of PIL until it is needed
    from layoutmvs.fusion.formats import FORMATS

    p = sub.add_parser(
        "export",
        help="write a fused scene's rooms as GLB, PLY, DXF or GeoJSON",
        description="Write the rooms of FUSED_DIR (the output of `layoutmvs fuse`; a `reconstruct` output is "
        "fused here with fuse's defaults) to one FILE: glb / ply (closed meshes, outward normals; needs the "
        "'export' extra), dxf (a floor plan with ROOMS, WALLS, LABELS and NOTES layers; 'export' extra) or "
        "geojson (rooms as polygons in the local metric frame). Lengths are metres unless the capture's scene "
        "says otherwise (e.g. camera heights: then no file claims metres).",
    )
    p.add_argument("fused_dir", metavar="FUSED_DIR", help="output folder of `layoutmvs fuse` (or `reconstruct`)")
    p.add_argument("--out", required=True, metavar="FILE", help="the file to write")
    p.add_argument(
        "--format",
        default=None,
        metavar="{" + ",".join(FORMATS) + "}",
        help="the format (default: from FILE's suffix: .glb, .ply, .dxf, .geojson or .json)",
    )
    p.add_argument(
        "--scene",
        default=None,
        metavar="SCENE_DIR",
        help="the scene it was made from, for its units (default: the folder its summary names)",
    )
    p.add_argument("--overwrite", action="store_true", help="replace FILE if `layoutmvs export` wrote it")
    add_output_options(p, quiet=False)
    p.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    # lazy: keeps this module free of PIL until it is needed
    from layoutmvs.fusion.formats import NEEDS, export_data, format_of, read_fused, require, written_by_export
    from layoutmvs.io.outdir import check_output_file, write_output_file
    from layoutmvs.text import area as area_text

    fmt = format_of(args.format, args.out)
    if fmt in NEEDS:  # before anything is read: a missing extra is one line
        module, extra = NEEDS[fmt]
        require(module, extra, f"{fmt.upper()} export")
    inputs = [args.fused_dir] + ([args.scene] if args.scene else [])
    check_output_file(args.out, args.overwrite, written_by_export, "export file", inputs)
    fused = read_fused(args.fused_dir, args.scene)
    inputs += fused.inputs  # the scene folder the summary names, found here, is an input too
    out = write_output_file(
        args.out,
        export_data(fused, fmt),
        overwrite=args.overwrite,
        owned=written_by_export,
        kind="export file",
        inputs=inputs,
        suffix=f".{fmt}",
    )
    area = sum(_area(room) for room in fused.rooms)
    floor = area_text(area, fused.units)  # layoutmvs.text: the one unit format
    how = " (fused here with fuse's defaults: the folder is a reconstruct output)" if fused.fused_here else ""
    line = (
        f"exported {len(fused.rooms)} room(s) ({floor} of floor){how} as {fmt.upper()}, "
        f"lengths in {fused.units_note}: wrote {out} ({out.stat().st_size} bytes)"
    )
    data = {
        "out": str(out),
        "format": fmt,
        "rooms": [str(r["id"]) for r in fused.rooms],
        "floor_area": area,
        "units": fused.units,
        "units_note": fused.units_note,
        "fused_here": fused.fused_here,
        "bytes": out.stat().st_size,
    }
    emit(args, [line], data)
    return 0


def _area(room: dict[str, Any]) -> float:
    # lazy: keeps this module free of PIL until it is needed
    from layoutmvs.fusion.formats import room_figures

    return room_figures(room).area
