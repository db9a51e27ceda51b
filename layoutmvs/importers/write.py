r"""Importers: real datasets, one's own captures and other tools' 2D layouts into this project's folders.

:func:`import_zind`, :func:`import_s2d3d`, :func:`import_poses` (a pose file,
:mod:`~layoutmvs.importers.pose_file`), :func:`import_colmap` / :func:`import_opensfm` (structure from motion,
:mod:`~layoutmvs.importers.sfm_import`) and :func:`import_layouts` (HorizonNet, LGT-Net, PanoAnnotator 2D
layouts). Everything is written through :func:`~layoutmvs.io.outdir.staged_output` (kind ``"scene"``, or
``"layouts"``). The pose-file format, the image rules (inside the input folder, ``max_width``,
``metadata.image_sources``) and PanoAnnotator's axes are docs/design.md's, section "Pose files for
``layoutmvs import poses``"; the SfM import's, section "SfM models for ``layoutmvs import colmap`` /
``import opensfm``".
"""

from __future__ import annotations

import math
import os
import warnings
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from layoutmvs.formats.folder import write_scene
from layoutmvs.formats.layout_io import (
    layout_from_corner_pairs,
    read_horizonnet_json,
    read_label_cor,
    write_horizonnet_json,
)
from layoutmvs.formats.scene import Panorama, Scene
from layoutmvs.formats.validate import pano_id_problem
from layoutmvs.geometry import latitude_to_row, longitude_to_column
from layoutmvs.importers.colmap import read_colmap_model
from layoutmvs.importers.opensfm import read_opensfm
from layoutmvs.importers.pose_file import UNITS, PoseEntry, finite_number, read_pose_file, sanitise_id
from layoutmvs.importers.s2d3d import read_s2d3d_area
from layoutmvs.importers.sfm_import import import_sfm
from layoutmvs.importers.zind import polygon_layout2d, read_zind
from layoutmvs.io.images import MAX_WIDTH, check_max_width, import_rgb_panorama, resolve_inside
from layoutmvs.io.jsonfile import read_json_file
from layoutmvs.io.outdir import check_output, staged_output
from layoutmvs.layout.layout2d import Layout2D

__all__ = [
    "UNITS",
    "PoseEntry",
    "sanitise_id",
    "import_zind",
    "import_s2d3d",
    "read_pose_file",
    "import_poses",
    "panoannotator_layout",
    "import_layouts",
    "LAYOUT_FORMATS",
    "import_colmap",
    "import_opensfm",
]

LAYOUT_FORMATS = ("horizonnet", "lgtnet", "panoannotator")


# --------------------------------------------------------------------------------------------
# ZInD and 2D-3D-S
# --------------------------------------------------------------------------------------------


def _check_parent(out: Path, inp: Path) -> None:
    """The parent folder of several outputs must not equal, contain or lie inside the input."""
    o, i = out.resolve(), inp.resolve()
    if o == i or i in o.parents or o in i.parents:
        rel = "is" if o == i else ("lies inside" if i in o.parents else "contains")
        raise FileExistsError(f"--out {str(out)!r}: {rel} the input {str(inp)!r}; choose another folder")
    if out.exists() and not out.is_dir():
        raise FileExistsError(f"--out {str(out)!r}: exists and is not a folder")


def import_zind(
    tour_dir: str | os.PathLike[str],
    out: str | os.PathLike[str],
    layout: str = "visible",
    group: str = "room",
    overwrite: bool = False,
    skip_missing: bool = False,
    max_width: int = MAX_WIDTH,
) -> tuple[list[Path], list[str]]:
    """Write a ZInD tour as scene folders ``out/<floor>_<complete room>`` (or ``out/<floor>``).

    Args:
        tour_dir: the tour folder (``zind_data.json``, ``panos/``).
        out: the parent folder of the scene folders.
        layout, group: as in :func:`~layoutmvs.importers.zind.read_zind`.
        overwrite: replace scene folders that layoutmvs wrote (every one is checked before any is written).
        skip_missing: leave out panoramas whose image is missing (a warning line each) instead of refusing.
        max_width: wider panoramas are downscaled to ``max_width x max_width / 2``
            (:func:`~layoutmvs.io.images.import_rgb_panorama`); ``metadata.image_sources`` records each
            image's source path and size.

    Returns:
        ``(paths, warnings)``: the scene folders written and one-line warnings.

    Raises:
        FileNotFoundError: no ``zind_data.json``, or a missing image (the first one) without ``skip_missing``.
        ValueError: malformed annotations or images; FileExistsError: a target folder is in the way.
    """

    max_width = check_max_width(max_width)
    tour_dir, out = Path(tour_dir), Path(out)
    ann = tour_dir / "zind_data.json"
    if not ann.is_file():
        raise FileNotFoundError(f"{tour_dir}: no zind_data.json (expected a ZInD tour folder)")
    _check_parent(out, tour_dir)
    notes: list[str] = []
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        scenes = read_zind(ann, images_root=tour_dir, layout=layout, group=group, load_images=False)  # type: ignore[arg-type]
    notes.extend(" ".join(str(w.message).split()) for w in caught)

    kept: list[tuple[Scene, Path]] = []
    for scene in scenes:
        panos = []
        for p in scene.panoramas:
            assert p.image_path is not None
            if p.image_path.is_file():
                panos.append(p)
            elif skip_missing:
                notes.append(f"skipped panorama {p.id!r} of {scene.name}: image not found: {p.image_path}")
            else:
                raise FileNotFoundError(
                    f"ZInD panorama image not found: {p.image_path} (pass --skip-missing to leave it out)"
                )
        if not panos:
            notes.append(f"skipped scene {scene.name}: none of its panorama images exists")
            continue
        scene.panoramas = panos
        kept.append((scene, out / sanitise_id(scene.name.split("/", 1)[-1].replace("/", "_"))))
    if not kept:
        raise ValueError(f"{ann}: no panorama to import")
    for _scene, target in kept:  # every target before writing any
        check_output(target, "scene", overwrite, inputs=[tour_dir], what="scene folder")
    paths = []
    for scene, target in kept:
        sources = {}
        for p in scene.panoramas:
            assert p.image_path is not None
            p.image, source = import_rgb_panorama(p.image_path, "ZInD panorama image", max_width)
            sources[p.id] = source.as_json()
            h = p.image.shape[0]
            p.layout = polygon_layout2d(
                p.extras["layout_polygon_world"], p.T_world_cam, 0.0, p.extras["ceiling_height"], h
            )
        scene.metadata["tour_dir"] = str(tour_dir)
        scene.metadata["image_sources"] = sources
        paths.append(write_scene(scene, target, overwrite=overwrite))
        for p in scene.panoramas:
            p.image = None  # one scene's images in memory at a time
    return paths, notes


def import_s2d3d(
    area_dir: str | os.PathLike[str],
    out: str | os.PathLike[str],
    overwrite: bool = False,
    max_width: int = MAX_WIDTH,
) -> Path:
    """Write one 2D-3D-S area (:func:`~layoutmvs.importers.s2d3d.read_s2d3d_area`) as the scene folder ``out``
    (panoramas wider than ``max_width`` downscaled, their maps with them)."""

    max_width = check_max_width(max_width)
    check_output(out, "scene", overwrite, inputs=[area_dir], what="--out")
    scene = read_s2d3d_area(area_dir, max_width=max_width)
    return write_scene(scene, out, overwrite=overwrite)


# --------------------------------------------------------------------------------------------
# pose files
# --------------------------------------------------------------------------------------------


def import_poses(
    panos_dir: str | os.PathLike[str],
    poses_file: str | os.PathLike[str],
    out: str | os.PathLike[str],
    units: str | None = None,
    name: str | None = None,
    overwrite: bool = False,
    max_width: int = MAX_WIDTH,
    log: Callable[[str], None] | None = None,
) -> Path:
    """Write one's own captures (panoramas + a pose file) as the scene folder ``out``.

    Args:
        panos_dir: the folder the pose file's ``image`` names are relative to.
        poses_file: the pose file (module docstring).
        out: the scene folder to write.
        units: overrides the file's ``units`` (default ``m``).
        name: the scene's name (default: the name of ``panos_dir``).
        overwrite: replace a scene folder that layoutmvs wrote.
        max_width: wider panoramas are downscaled to ``max_width x max_width / 2``; each image's path and
            size are kept in ``metadata.image_sources[<id>]`` (``path``, ``width``, ``height``,
            ``resized_to``).
        log: called with one progress line per panorama (the CLI prints them on stderr).

    Every ``image`` must resolve, symbolic links followed, inside ``panos_dir``
    (:func:`~layoutmvs.io.images.resolve_inside`).
    """
    max_width = check_max_width(max_width)
    panos_dir, poses_file, out = Path(panos_dir), Path(poses_file), Path(out)
    if not panos_dir.is_dir():
        raise FileNotFoundError(f"panoramas folder not found: {panos_dir}")
    check_output(out, "scene", overwrite, inputs=[panos_dir, poses_file])
    entries, file_units = read_pose_file(poses_file)
    unit = units or file_units or "m"
    if unit not in UNITS:
        raise ValueError(f"--units: expected one of {', '.join(UNITS)}, got {unit!r}")
    factor = UNITS[unit]
    panos = []
    sources: dict[str, Any] = {}
    for k, e in enumerate(entries):
        field = f"{e.where}.image" if e.where.endswith("]") else f"{e.where}: image"  # as read_pose_file names it
        image_path = panos_dir / e.image
        real = resolve_inside(panos_dir, e.image, field, "PANOS_DIR")
        if not real.is_file():
            raise FileNotFoundError(f"{field}: not found: {image_path}")
        try:
            image, source = import_rgb_panorama(real, "panorama image", max_width, source_name=str(image_path))
        except ValueError as err:
            raise ValueError(f"{field}: {err}") from None
        sources[e.id] = source.as_json()
        if log is not None:
            size = f"{image.shape[1]}x{image.shape[0]}"
            log(f"{k + 1}/{len(entries)} {e.id}: {e.image} ({size}{', downscaled' if source.resized_to else ''})")
        T = e.T_world_cam.copy()
        T[:3, 3] *= factor
        panos.append(Panorama(id=e.id, T_world_cam=T, image=image, image_path=image_path))
    meta: dict[str, Any] = {"source": "poses", "poses_file": str(poses_file), "image_sources": sources}
    if unit not in ("m", "camera-heights"):
        meta["source_units"] = unit  # converted to metres
    if unit == "camera-heights":
        meta["units_note"] = (
            "lengths are in camera heights (the pose file's numbers, not metres): metric scale is what "
            "the reconstruction recovers"
        )
    rooms = {e.id: e.room for e in entries if e.room is not None}
    if rooms:
        meta["pano_rooms"] = rooms
    units = "camera-heights" if unit == "camera-heights" else "m"
    scene = Scene(name=name or panos_dir.resolve().name, panoramas=panos, metadata=meta, units=units)
    return write_scene(scene, out, overwrite=overwrite)


# --------------------------------------------------------------------------------------------
# structure from motion
# --------------------------------------------------------------------------------------------


def import_colmap(
    model_dir: str | os.PathLike[str], images_dir: str | os.PathLike[str], out: str | os.PathLike[str], **options: Any
) -> Path:
    """Write the panoramas of the COLMAP model in ``model_dir`` (:func:`~layoutmvs.importers.colmap.read_colmap_model`)
    as the scene folder ``out``; ``options`` are :func:`~layoutmvs.importers.sfm_import.import_sfm`'s."""

    check_output(out, "scene", bool(options.get("overwrite", False)), inputs=[model_dir, images_dir])
    return import_sfm(read_colmap_model(model_dir), images_dir, out, **options)


def import_opensfm(
    reconstruction: str | os.PathLike[str],
    images_dir: str | os.PathLike[str],
    out: str | os.PathLike[str],
    index: int = 0,
    **options: Any,
) -> Path:
    """Write the panoramas of reconstruction ``index`` of an OpenSfM ``reconstruction.json``
    (:func:`~layoutmvs.importers.opensfm.read_opensfm`) as the scene folder ``out``; ``options`` are
    :func:`~layoutmvs.importers.sfm_import.import_sfm`'s."""

    check_output(out, "scene", bool(options.get("overwrite", False)), inputs=[reconstruction, images_dir])
    return import_sfm(read_opensfm(reconstruction, index), images_dir, out, **options)


# --------------------------------------------------------------------------------------------
# 2D layouts
# --------------------------------------------------------------------------------------------


def panoannotator_layout(data: Mapping[str, Any], height: int = 512, source: str = "PanoAnnotator JSON") -> Layout2D:
    """The 2D layout ``(height x 2 height)`` of a PanoAnnotator / LGT-Net JSON (module docstring)."""

    def num(obj: Any, key: str, where: str) -> float:
        if not isinstance(obj, Mapping) or key not in obj:
            raise ValueError(f"{source}: {where}{key}: missing")
        return finite_number(obj[key], f"{source}: {where}{key}")

    cam_h = num(data, "cameraHeight", "")
    lay_h = num(data, "layoutHeight", "")
    if cam_h <= 0:
        raise ValueError(f"{source}: cameraHeight: must be > 0, got {cam_h}")
    if lay_h <= cam_h:
        raise ValueError(f"{source}: layoutHeight: must exceed cameraHeight ({cam_h}), got {lay_h}")
    lp = data.get("layoutPoints")
    points = lp.get("points") if isinstance(lp, Mapping) else None
    if not isinstance(points, list) or len(points) < 3:
        raise ValueError(f"{source}: layoutPoints.points: expected a list of at least 3 corners")
    width = 2 * height
    pts = []
    for i, p in enumerate(points):
        where = f"layoutPoints.points[{i}]."
        xyz = p.get("xyz") if isinstance(p, Mapping) else None
        if not isinstance(xyz, list) or len(xyz) != 3:
            raise ValueError(f"{source}: {where}xyz: expected [x, y, z]")
        x, _, z = (finite_number(c, f"{source}: {where}xyz") for c in xyz)
        r = math.hypot(x, z)
        if r < 1e-9:
            raise ValueError(f"{source}: {where}xyz: a corner at the camera's position")
        theta = math.atan2(-x, -z)  # docs/design.md longitude: x_cam = -z, y_cam = -x
        u = longitude_to_column(theta, width) % width
        v_ceil = latitude_to_row(math.atan2(lay_h - cam_h, r), height)
        v_floor = latitude_to_row(-math.atan2(cam_h, r), height)
        pts += [[u, v_ceil], [u, v_floor]]
    layout, _ = layout_from_corner_pairs(np.asarray(pts), height, width, source=source)
    return layout


def _read_one_layout(fmt: str, path: Path, height: int) -> tuple[Layout2D, dict[str, Any]]:
    width = 2 * height
    if fmt == "horizonnet" and path.suffix.lower() == ".txt":
        return read_label_cor(path, height, width), {}
    if fmt == "horizonnet":
        return read_horizonnet_json(path, height, width)
    try:
        data = read_json_file(path, "layout file")
    except OSError as e:
        raise ValueError(f"{path}: not a readable JSON file ({e})") from None
    if fmt == "lgtnet" and isinstance(data, dict) and "uv" in data:
        return read_horizonnet_json(data, height, width, source=str(path))
    if not isinstance(data, dict):
        raise ValueError(f"{path}: expected a JSON object")
    return panoannotator_layout(data, height, source=str(path)), {}


def import_layouts(
    fmt: str,
    src: str | os.PathLike[str],
    out: str | os.PathLike[str],
    overwrite: bool = False,
    pano_id: str | None = None,
    height: int = 512,
) -> list[Path]:
    """Convert other tools' 2D layouts into ``out/<id>.json`` HorizonNet inference JSON.

    Args:
        fmt: one of :data:`LAYOUT_FORMATS` (module docstring).
        src: a file or a folder of files (``*.json``; ``horizonnet`` also ``*.txt``).
        out: the layouts folder to write (manifest kind ``"layouts"``).
        overwrite: replace a layouts folder that layoutmvs wrote.
        pano_id: the id of a single file (default: its sanitised stem; not allowed for a folder).
        height: image height for ``label_cor`` pixels (the output is normalised, so the size only
            matters for ``label_cor`` input).

    Returns:
        the files written (their final paths).
    """
    if fmt not in LAYOUT_FORMATS:
        raise ValueError(f"layout format: expected one of {', '.join(LAYOUT_FORMATS)}, got {fmt!r}")
    if height < 2:
        raise ValueError(f"--height: must be >= 2, got {height}")
    src, out = Path(src), Path(out)
    suffixes = (".json", ".txt") if fmt == "horizonnet" else (".json",)
    if src.is_dir():
        if pano_id is not None:
            raise ValueError(f"--id: only for a single file, but {src} is a folder")
        files: Sequence[Path] = sorted(
            p for p in src.iterdir() if p.is_file() and p.suffix.lower() in suffixes and not p.name.startswith(".")
        )
        if not files:
            raise ValueError(f"{src}: no layout files ({' or '.join('*' + s for s in suffixes)})")
    elif src.is_file():
        files = [src]
    else:
        raise FileNotFoundError(f"layout source not found: {src}")
    if pano_id is not None and pano_id_problem(pano_id) is not None:
        raise ValueError(f"--id: {pano_id_problem(pano_id)}")
    check_output(out, "layouts", overwrite, inputs=[src])
    layouts: dict[str, tuple[Layout2D, dict[str, Any], Path]] = {}
    for path in files:
        pid = pano_id or sanitise_id(path.stem)
        if pid.lower() in layouts:
            raise ValueError(f"{path}: id {pid!r} is also given by {layouts[pid.lower()][2]}")
        layout, info = _read_one_layout(fmt, path, height)
        layouts[pid.lower()] = (layout, info, path)
    written = []
    with staged_output(out, "layouts", overwrite, inputs=[src]) as tmp:
        for layout, info, path in layouts.values():
            pid = pano_id or sanitise_id(path.stem)
            write_horizonnet_json(layout, tmp / f"{pid}.json", z0=info.get("z0"), z1=info.get("z1"))
            written.append(out / f"{pid}.json")
    return written
