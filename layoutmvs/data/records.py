"""The reconstruction folder: the one reader and the one writer of what ``reconstruct`` and ``fuse`` write.

Layout (docs/design.md, "Reconstruction output")::

    OUT/
      summary.json                   the run: method, options, scene identity, per-panorama summary, failures
      views/<id>.json                one record per panorama (camera height, floor / ceiling z, world planes...)
      views/<id>.layout_depth.png    uint16 mm layout range at the input's size, 0 unknown
      scene_layout.json, scene_layout.obj, floor_plan.svg    (fused reconstructions only)
      .layoutmvs-output.json         the manifest (:mod:`layoutmvs.data.outdir`)

Per-view files live under ``views/``, so no panorama id can collide with a file of the folder.

``summary.json`` holds ``"scene_identity"`` (:func:`scene_identity`): the scene's name and, per
panorama, its id, pose and image size. :func:`read_reconstruction` checks every record against it,
and :func:`check_scene_identity` checks it against a scene folder, so predictions are never scored
against, or fused with, another scene's panoramas.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .jsonfile import read_json_file
from .png16 import metres_to_mm, read_range_png, write_png

__all__ = [
    "SUMMARY",
    "VIEWS",
    "RECORD_KEYS",
    "write_json",
    "write_view",
    "write_summary",
    "record_path",
    "range_path",
    "check_record",
    "read_reconstruction",
    "read_view_range",
    "scene_identity",
    "check_scene_identity",
    "check_same_scene",
]

SUMMARY = "summary.json"
VIEWS = "views"
#: Keys every record has.
RECORD_KEYS = (
    "pano_id",
    "method",
    "camera_height",
    "floor_z",
    "ceiling_z",
    "floor_polygon",
    "elements",
    "layout",
    "image_size",
    "T_world_cam",
)
_POSE_ATOL = 1e-6
#: Coordinates (m) beyond which a record is not a room (keeps the polygon library's arithmetic finite).
_MAX_COORD = 1e6


def write_json(path: str | os.PathLike[str], obj: Any) -> None:
    """Deterministic JSON (indent 2, ASCII, no NaN) with a final newline."""
    Path(path).write_text(json.dumps(obj, indent=2, ensure_ascii=True, allow_nan=False) + "\n", encoding="utf-8")


def record_path(folder: str | os.PathLike[str], pano_id: str) -> Path:
    """``folder/views/<id>.json``."""
    return Path(folder) / VIEWS / f"{pano_id}.json"


def range_path(folder: str | os.PathLike[str], pano_id: str) -> Path:
    """``folder/views/<id>.layout_depth.png``."""
    return Path(folder) / VIEWS / f"{pano_id}.layout_depth.png"


def write_view(folder: str | os.PathLike[str], record: Mapping[str, Any], layout_range: Any) -> None:
    """Write one panorama's record and its layout range (metres, ``(H, W)``; stored as uint16 mm)."""
    pid = str(record["pano_id"])
    (Path(folder) / VIEWS).mkdir(exist_ok=True)
    write_json(record_path(folder, pid), dict(record))
    write_png(range_path(folder, pid), metres_to_mm(layout_range))


def write_summary(folder: str | os.PathLike[str], summary: Mapping[str, Any]) -> None:
    """Write ``folder/summary.json``."""
    write_json(Path(folder) / SUMMARY, dict(summary))


def check_record(rec: Any, name: str) -> None:
    """Raise ``ValueError`` naming ``name`` unless ``rec`` is a well-formed record."""
    if not isinstance(rec, Mapping):
        raise ValueError(f"{name}: expected a JSON object, got {type(rec).__name__}")
    for key in RECORD_KEYS:
        if key not in rec:
            raise ValueError(f"{name}: missing key {key!r} (not a layoutmvs reconstruction record)")
    for key in ("camera_height", "floor_z", "ceiling_z"):
        v = rec[key]
        if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(float(v)):
            raise ValueError(f"{name}: {key} must be a finite number, got {v!r}")
    try:
        T = np.asarray(rec["T_world_cam"], dtype=np.float64)
    except (TypeError, ValueError):
        T = np.zeros(0)
    if T.shape != (4, 4) or not np.isfinite(T).all():
        raise ValueError(f"{name}: 'T_world_cam' must be a finite 4 x 4 matrix")
    size = rec["image_size"]
    if not (isinstance(size, list) and len(size) == 2 and all(type(s) is int and s > 0 for s in size)):
        raise ValueError(f"{name}: 'image_size' must be [H, W] positive integers")
    try:
        poly = np.asarray(rec["floor_polygon"], dtype=np.float64)
    except (TypeError, ValueError):
        poly = np.zeros(0)
    if poly.ndim != 2 or poly.shape[1:] != (2,) or len(poly) < 3 or not np.isfinite(poly).all():
        raise ValueError(f"{name}: 'floor_polygon' must be a list of at least 3 finite [x, y] points")
    if np.abs(poly).max() > _MAX_COORD or np.abs(T[:3, 3]).max() > _MAX_COORD:
        raise ValueError(f"{name}: coordinates beyond {_MAX_COORD:g} m (not a room)")
    if not isinstance(rec["layout"], Mapping) or not isinstance(rec["layout"].get("uv"), list):
        raise ValueError(f"{name}: 'layout' must be a HorizonNet JSON object with a 'uv' list")
    ids = rec.get("source_ids", [])
    if not isinstance(ids, list) or not all(isinstance(i, str) for i in ids):
        raise ValueError(f"{name}: 'source_ids' must be a list of panorama ids")
    if not isinstance(rec.get("method_info", {}), Mapping):
        raise ValueError(f"{name}: 'method_info' must be a JSON object")
    for key in ("polygon_source", "layout_source"):
        if key in rec and rec[key] is not None and not isinstance(rec[key], str):
            raise ValueError(f"{name}: {key!r} must be a string")
    els = rec["elements"]
    if not isinstance(els, list) or len(els) < 5:
        raise ValueError(f"{name}: 'elements' must list the ceiling, the floor and at least 3 walls")
    for k, el in enumerate(els):
        want = ("ceiling", "floor")[k] if k < 2 else "wall"
        if not isinstance(el, Mapping) or el.get("kind") != want:
            raise ValueError(f"{name}: element {k} must be a {want!r} element")
        if el.get("frame", "world") != "world":
            raise ValueError(f"{name}: element {k} is not in the world frame")
        try:
            n = np.asarray(el.get("normal"), dtype=np.float64)
        except (TypeError, ValueError):
            n = np.zeros(0)
        if n.shape != (3,) or not np.isfinite(n).all() or abs(np.linalg.norm(n) - 1) > 1e-3:
            raise ValueError(f"{name}: element {k}: 'normal' must be a unit 3-vector")
        d = el.get("distance")
        if isinstance(d, bool) or not isinstance(d, int | float) or not math.isfinite(d) or abs(d) > _MAX_COORD:
            raise ValueError(f"{name}: element {k}: 'distance' must be a finite number (m)")
        c = el.get("confidence", 0.0)
        if isinstance(c, bool) or not isinstance(c, int | float) or not math.isfinite(c):
            raise ValueError(f"{name}: element {k}: 'confidence' must be a finite number")
        if not isinstance(el.get("measured", False), bool):
            raise ValueError(f"{name}: element {k}: 'measured' must be true or false")


def scene_identity(name: str, panoramas: Sequence[tuple[str, Any, tuple[int, int]]]) -> dict[str, Any]:
    """``{"name", "panoramas": [{"id", "T_world_cam", "image_size"}]}`` of ``(id, pose, (H, W))`` triples."""
    return {
        "name": str(name),
        "panoramas": [
            {
                "id": str(pid),
                "T_world_cam": [[float(c) for c in row] for row in np.asarray(T, dtype=np.float64)],
                "image_size": [int(size[0]), int(size[1])],
            }
            for pid, T, size in panoramas
        ],
    }


def _identity_map(identity: Any, where: str) -> dict[str, tuple[np.ndarray, tuple[int, int]]]:
    if not isinstance(identity, Mapping) or not isinstance(identity.get("panoramas"), list):
        raise ValueError(f"{where}: no 'scene_identity' (not written by this version of layoutmvs reconstruct)")
    out = {}
    for p in identity["panoramas"]:
        try:
            T = np.asarray(p["T_world_cam"], dtype=np.float64)
            size = tuple(int(s) for s in p["image_size"])
            ok = T.shape == (4, 4) and bool(np.isfinite(T).all()) and len(size) == 2 and min(size) > 0
            ok = ok and isinstance(p["id"], str)
        except (KeyError, TypeError, ValueError, OverflowError):
            ok = False
        if not ok:
            raise ValueError(f"{where}: a malformed 'scene_identity' entry (id, 4 x 4 T_world_cam, [H, W] image_size)")
        out[p["id"]] = (T, size)
    return out


def _compare(ident: dict, pid: str, T: Any, size: Any, where: str, other: str) -> None:
    if pid not in ident:
        raise ValueError(f"{where}: panorama {pid!r} is not in {other}")
    T0, size0 = ident[pid]
    if tuple(int(s) for s in size) != tuple(size0):
        raise ValueError(f"{where}: panorama {pid!r} is {size0[1]}x{size0[0]} in {other} but {size[1]}x{size[0]} here")
    if not np.allclose(np.asarray(T, dtype=np.float64), T0, atol=_POSE_ATOL, rtol=0):
        raise ValueError(f"{where}: the pose of panorama {pid!r} differs from {other}'s")


def check_scene_identity(summary: Mapping[str, Any], scene: Any, where: str) -> None:
    """Raise ``ValueError`` unless the reconstruction ``summary`` was made from ``scene`` (a :class:`Scene`).

    Same panorama ids, the same poses (to 1e-6) and the same image sizes (read from the PNG headers).
    """
    from PIL import Image

    ident = _identity_map(summary.get("scene_identity"), where)
    ids = {p.id for p in scene.panoramas}
    missing = sorted(set(ident) - ids)
    if missing:
        raise ValueError(
            f"{where}: was made from another scene: panorama(s) {missing[:3]} are not in scene {scene.name!r}"
        )
    extra = sorted(ids - set(ident))
    if extra:
        raise ValueError(f"{where}: holds no prediction for panorama(s) {extra[:3]} of scene {scene.name!r}")
    for p in scene.panoramas:
        if p.image is not None:
            size = p.image.shape[:2]
        else:
            with Image.open(p.image_path) as im:
                size = (im.size[1], im.size[0])
        _compare(ident, p.id, p.T_world_cam, size, where, f"scene {scene.name!r}")


def check_same_scene(summary: Mapping[str, Any], other: Mapping[str, Any], where: str, other_name: str) -> None:
    """Raise ``ValueError`` unless two reconstruction summaries were made from the same scene.

    Same panorama ids, the same poses (to 1e-6) and the same image sizes in their ``scene_identity``.
    """
    mine = _identity_map(summary.get("scene_identity"), where)
    theirs = _identity_map(other.get("scene_identity"), other_name)
    if set(mine) != set(theirs):
        diff = sorted(set(mine) ^ set(theirs))
        raise ValueError(f"{where}: was made from another scene than {other_name} (panorama(s) {diff[:3]} differ)")
    for pid, (T, size) in mine.items():
        try:
            _compare(theirs, pid, T, (size[0], size[1]), "", "the other")
        except ValueError as e:
            detail = str(e).removeprefix(": ")
            raise ValueError(f"{where}: was made from another scene than {other_name} ({detail})") from None


def read_reconstruction(folder: str | os.PathLike[str]) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """``(summary, records)`` of a finished reconstruction folder, records in the summary's order.

    Every record is checked (:func:`check_record`) and must match the summary's scene identity.
    Panoramas the run could not reconstruct (``summary["failed"]``) have no record.

    Raises:
        FileNotFoundError: no folder, no ``summary.json`` (an unfinished run), a missing record.
        ValueError: a file that is not valid JSON, a malformed record, a record of another scene.
    """
    pred = Path(folder)
    if not pred.is_dir():
        raise FileNotFoundError(f"reconstruction folder {str(pred)!r}: no such folder")
    path = pred / SUMMARY
    if not path.is_file():
        raise FileNotFoundError(f"{path}: not found; {str(pred)!r} is not a finished reconstruction")
    summary = read_json_file(path, "reconstruction summary", dict)
    if not isinstance(summary.get("panoramas"), list) or not all(
        isinstance(p, Mapping) and isinstance(p.get("id"), str) for p in summary["panoramas"]
    ):
        raise ValueError(f"{path}: expected a reconstruction summary with a 'panoramas' list of {{'id': ...}}")
    failed = summary.get("failed", [])
    if not isinstance(failed, list) or not all(isinstance(f, Mapping) and isinstance(f.get("id"), str) for f in failed):
        raise ValueError(f"{path}: 'failed' must be a list of {{'id': ..., 'error': ...}}")
    ident = _identity_map(summary.get("scene_identity"), str(path))
    records = []
    for p in summary["panoramas"]:
        rp = record_path(pred, p["id"])
        if rp.parent.resolve() != (pred / VIEWS).resolve():
            raise ValueError(f"{path}: bad panorama id {p['id']!r}")
        rec = read_json_file(rp, "reconstruction record (the summary lists it)", dict)
        check_record(rec, str(rp))
        if rec["pano_id"] != p["id"]:
            raise ValueError(f"{rp}: holds panorama {rec['pano_id']!r}, not {p['id']!r}")
        _compare(ident, rec["pano_id"], rec["T_world_cam"], rec["image_size"], str(rp), "the summary's scene")
        records.append(rec)
    return summary, records


def read_view_range(folder: str | os.PathLike[str], pano_id: str, shape: tuple[int, int]) -> np.ndarray:
    """The layout range ``(H, W)`` float64 metres of one panorama of a reconstruction (0 unknown)."""
    path = range_path(folder, pano_id)
    return read_range_png(path, str(path), shape)
