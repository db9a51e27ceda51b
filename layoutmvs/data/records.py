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

Everything read back is validated here, once, for every command and notebook that reads a
reconstruction (fuse, report, evaluate, the pseudo-labels): :func:`check_summary` (``summary.json``:
every id a panorama id of its ``scene_identity``), :func:`check_record` (``views/<id>.json``: its
``pano_id`` is its file's, the rules of :mod:`layoutmvs.data.validate` for ids, coordinates, the floor
polygon and the 2D layout) and :func:`check_scene_layout` (``scene_layout.json``). Each failure is one
``ValueError`` naming the file, the field and the rule.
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
from .png16 import MAX_PANORAMA_WIDTH, metres_to_mm, read_range_png, write_png
from .validate import (
    MAX_COORD,
    MAX_ID_LENGTH,
    check_number,
    check_pano_id,
    check_polygon,
    check_vector,
    id_list_problem,
    is_number,
    polygon_problem,
    show,
)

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
    "check_summary",
    "check_scene_layout",
    "read_reconstruction",
    "read_scene_layout",
    "read_view_range",
    "scene_identity",
    "check_scene_identity",
    "check_same_scene",
]

SUMMARY = "summary.json"
VIEWS = "views"
SCENE_LAYOUT = "scene_layout.json"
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
#: The SE(3) tolerance of a pose read back (``scene.json``'s).
_SE3_ATOL = 1e-4
#: How far a confidence may stray outside [0, 1] (float rounding of the methods' formulas).
_CONF_TOL = 1e-6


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


def _field_error(name: str, key: str, rule: str) -> ValueError:
    return ValueError(f"{name}: {key!r} {rule}")


def _check_pose(T: Any, name: str, key: str = "T_world_cam") -> np.ndarray:
    """A finite 4 x 4 SE(3) pose (to 1e-4, as ``scene.json``'s) with its position within ``MAX_COORD``."""
    from layoutmvs.geometry.checks import check_se3

    ok = isinstance(T, list) and len(T) == 4
    ok = ok and all(isinstance(r, list) and len(r) == 4 and all(is_number(c) for c in r) for r in T)
    try:
        M = np.asarray(T, dtype=np.float64) if ok else np.zeros(0)
    except (TypeError, ValueError, OverflowError):
        M = np.zeros(0)
    if M.shape != (4, 4) or not np.isfinite(M).all():
        raise _field_error(name, key, "must be a finite 4 x 4 matrix")
    if np.abs(M[:3, 3]).max() > MAX_COORD:
        raise ValueError(f"{name}: {key}: coordinates beyond {MAX_COORD:g} m (not a room)")
    try:
        import torch

        check_se3(torch.as_tensor(M), key, atol=_SE3_ATOL)
    except (ValueError, TypeError) as e:
        raise ValueError(f"{name}: {e}") from None
    return M


def _check_image_size(size: Any, name: str, key: str = "image_size") -> tuple[int, int]:
    if not (isinstance(size, list) and len(size) == 2 and all(type(s) is int and s > 0 for s in size)):
        raise _field_error(name, key, "must be [H, W] positive integers")
    h, w = size
    if w != 2 * h or w > MAX_PANORAMA_WIDTH:
        raise ValueError(f"{name}: {key!r} must be [H, 2H] with W <= {MAX_PANORAMA_WIDTH} (a panorama), got {size}")
    return h, w


def check_record(rec: Any, name: str) -> None:
    """Raise ``ValueError`` naming ``name`` (the file) and the field unless ``rec`` is a well-formed record.

    The rules (docs/design.md, "Reconstruction output"; bounds of :mod:`layoutmvs.data.validate`): every key
    of :data:`RECORD_KEYS`; ``pano_id`` a panorama id; ``method`` a string; finite ``camera_height`` > 0,
    ``floor_z`` < ``ceiling_z`` (m, within ``MAX_COORD``); ``T_world_cam`` a finite SE(3) pose; ``image_size``
    ``[H, 2H]``; ``floor_polygon`` a simple polygon of 3 to ``MAX_CORNERS`` corners; ``layout`` a HorizonNet
    JSON of at most ``MAX_CORNERS`` corners at ``image_size`` with one wall element per corner;
    ``elements`` the ceiling, the floor and the walls, each a world plane with a unit normal, a finite
    distance, ``measured`` true / false and ``confidence`` in [0, 1]; ``source_ids`` panorama ids;
    ``method_info`` (and ``fusion``, when present) JSON objects.
    """
    from .layout_io import read_horizonnet_json

    if not isinstance(rec, Mapping):
        raise ValueError(f"{name}: expected a JSON object, got {type(rec).__name__}")
    for key in RECORD_KEYS:
        if key not in rec:
            raise ValueError(f"{name}: missing key {key!r} (not a layoutmvs reconstruction record)")
    check_pano_id(rec["pano_id"], f"{name}: pano_id")
    if not isinstance(rec["method"], str):
        raise _field_error(name, "method", f"must be a string, got {show(rec['method'])}")
    for key in ("camera_height", "floor_z", "ceiling_z"):
        v = rec[key]
        if not is_number(v) or not _finite(v):
            raise ValueError(f"{name}: {key} must be a finite number, got {show(v)}")
        if abs(float(v)) > MAX_COORD:
            raise ValueError(f"{name}: {key}: coordinates beyond {MAX_COORD:g} m (not a room)")
    if not float(rec["camera_height"]) > 0:
        raise ValueError(f"{name}: camera_height must be above 0 m, got {rec['camera_height']!r}")
    if not float(rec["ceiling_z"]) > float(rec["floor_z"]):
        raise ValueError(f"{name}: ceiling_z = {rec['ceiling_z']!r} must be above floor_z = {rec['floor_z']!r}")
    _check_pose(rec["T_world_cam"], name)
    H, W = _check_image_size(rec["image_size"], name)
    poly, problem = polygon_problem(rec["floor_polygon"])
    if poly is None:
        raise ValueError(f"{name}: 'floor_polygon': {problem}")
    if not isinstance(rec["layout"], Mapping) or not isinstance(rec["layout"].get("uv"), list):
        raise ValueError(f"{name}: 'layout' must be a HorizonNet JSON object with a 'uv' list")
    layout, _ = read_horizonnet_json(rec["layout"], H, W, source=f"{name}: layout")
    ids = rec.get("source_ids", [])
    if not isinstance(ids, list) or not all(isinstance(i, str) for i in ids):
        raise ValueError(f"{name}: 'source_ids' must be a list of panorama ids")
    for i in ids:
        check_pano_id(i, f"{name}: source_ids")
    if not isinstance(rec.get("method_info", {}), Mapping):
        raise ValueError(f"{name}: 'method_info' must be a JSON object")
    if rec.get("fusion") is not None and not isinstance(rec["fusion"], Mapping):
        raise ValueError(f"{name}: 'fusion' must be a JSON object")
    for key in ("polygon_source", "layout_source"):
        if key in rec and rec[key] is not None and not isinstance(rec[key], str):
            raise ValueError(f"{name}: {key!r} must be a string")
    els = rec["elements"]
    if not isinstance(els, list) or len(els) < 5:
        raise ValueError(f"{name}: 'elements' must list the ceiling, the floor and at least 3 walls")
    if len(els) != 2 + layout.num_corners:
        raise ValueError(
            f"{name}: 'elements': {len(els)} elements for a 2D layout of {layout.num_corners} corners "
            "(expected the ceiling, the floor and one wall per corner)"
        )
    for k, el in enumerate(els):
        _check_element(el, k, name)


def _finite(v: Any) -> bool:
    try:
        return math.isfinite(float(v))
    except OverflowError:
        return False


def _check_element(el: Any, k: int, name: str) -> None:
    want = ("ceiling", "floor")[k] if k < 2 else "wall"
    if not isinstance(el, Mapping) or el.get("kind") != want:
        raise ValueError(f"{name}: element {k} must be a {want!r} element")
    if el.get("frame", "world") != "world":
        raise ValueError(f"{name}: element {k} is not in the world frame")
    n = el.get("normal")
    try:
        n = np.asarray(n, dtype=np.float64) if isinstance(n, list) and all(is_number(c) for c in n) else np.zeros(0)
    except OverflowError:
        n = np.zeros(0)
    if n.shape != (3,) or not np.isfinite(n).all() or abs(np.linalg.norm(n) - 1) > 1e-3:
        raise ValueError(f"{name}: element {k}: 'normal' must be a unit 3-vector")
    d = el.get("distance")
    if not is_number(d) or not _finite(d) or abs(d) > MAX_COORD:
        raise ValueError(f"{name}: element {k}: 'distance' must be a finite number (m)")
    c = el.get("confidence", 0.0)
    if not is_number(c) or not _finite(c):
        raise ValueError(f"{name}: element {k}: 'confidence' must be a finite number")
    if not -_CONF_TOL <= c <= 1 + _CONF_TOL:
        raise ValueError(f"{name}: element {k}: 'confidence' must be in [0, 1], got {c!r}")
    if not isinstance(el.get("measured", False), bool):
        raise ValueError(f"{name}: element {k}: 'measured' must be true or false")


def check_summary(summary: Any, where: str) -> dict[str, tuple[np.ndarray, tuple[int, int]]]:
    """Raise ``ValueError`` naming ``where`` (the file) and the field unless ``summary`` is a well-formed
    ``summary.json``.

    The rules: ``scene_identity`` names the scene's panoramas (ids unique even ignoring case, SE(3) poses,
    ``[H, 2H]`` sizes); ``panoramas`` (the reconstructed ones) and ``failed`` list ids of it, each at most
    once, none in both; ``method``, ``scene``, ``scene_name`` are strings, ``warnings`` a list of strings,
    ``floor_consensus`` a list of objects whose ``views`` / ``used`` / ``outliers`` are ids of the scene.

    Returns:
        Per panorama id of the scene identity its ``(pose (4, 4), (H, W))``.
    """
    if not isinstance(summary, Mapping):
        raise ValueError(f"{where}: expected a JSON object, got {type(summary).__name__}")
    ident = _identity_map(summary.get("scene_identity"), where)
    if not isinstance(summary.get("panoramas"), list) or not all(
        isinstance(p, Mapping) and "id" in p for p in summary["panoramas"]
    ):
        raise ValueError(f"{where}: expected a reconstruction summary with a 'panoramas' list of {{'id': ...}}")
    failed = summary.get("failed", [])
    if not isinstance(failed, list) or not all(isinstance(f, Mapping) and "id" in f for f in failed):
        raise ValueError(f"{where}: 'failed' must be a list of {{'id': ..., 'error': ...}}")
    seen: dict[str, str] = {}
    for key, entries in (("panoramas", summary["panoramas"]), ("failed", failed)):
        for i, p in enumerate(entries):
            pid = check_pano_id(p["id"], f"{where}: {key}[{i}].id")
            if pid not in ident:
                raise ValueError(f"{where}: {key}[{i}].id: panorama {pid!r} is not in the summary's scene_identity")
            if pid in seen:
                raise ValueError(f"{where}: {key}[{i}].id: panorama {pid!r} is listed twice ({seen[pid]} and {key})")
            seen[pid] = key
        if key == "failed" and not all(isinstance(f.get("error", ""), str) for f in entries):
            raise ValueError(f"{where}: failed: each 'error' must be a string")
    for key in ("method", "scene", "scene_name"):
        if summary.get(key) is not None and not isinstance(summary[key], str):
            raise ValueError(f"{where}: {key!r} must be a string, got {show(summary[key])}")
    warnings = summary.get("warnings", [])
    if not isinstance(warnings, list) or not all(isinstance(w, str) for w in warnings):
        raise ValueError(f"{where}: 'warnings' must be a list of strings")
    groups = summary.get("floor_consensus") or []
    if not isinstance(groups, list) or not all(isinstance(g, Mapping) for g in groups):
        raise ValueError(f"{where}: 'floor_consensus' must be a list of JSON objects")
    for i, g in enumerate(groups):
        for key in ("views", "used", "outliers"):
            problem = id_list_problem(g.get(key, []), ident)
            if problem is not None:
                raise ValueError(f"{where}: floor_consensus[{i}].{key}: {problem}")
    return ident


def check_scene_layout(scene_layout: Any, where: str, ids: Any = None) -> None:
    """Raise ``ValueError`` naming ``where`` and the field unless ``scene_layout`` is a well-formed fused scene
    (``scene_layout.json``): ``rooms``, each with a string ``id``, ``views`` (panorama ids, of ``ids`` when
    given), ``floor_z`` < ``ceiling_z``, a simple ``floor_polygon`` of 3 to ``MAX_CORNERS`` corners and
    ``walls`` (a finite 2 x 2 ``segment``, a unit ``normal``, a finite ``distance``, ``views``)."""
    if not isinstance(scene_layout, Mapping) or not isinstance(scene_layout.get("rooms"), list):
        raise ValueError(f"{where}: expected a 'rooms' list")
    for r, room in enumerate(scene_layout["rooms"]):
        f = f"{where}: rooms[{r}]"
        if not isinstance(room, Mapping):
            raise ValueError(f"{f}: expected a JSON object")
        rid = room.get("id")
        if not isinstance(rid, str) or not rid or len(rid) > MAX_ID_LENGTH:
            raise ValueError(f"{f}.id: expected a room id (a string of 1 to {MAX_ID_LENGTH} characters)")
        problem = id_list_problem(room.get("views", []), ids)
        if problem is not None:
            raise ValueError(f"{f}.views: {problem}")
        fz = check_number(room.get("floor_z"), f"{f}.floor_z")
        cz = check_number(room.get("ceiling_z"), f"{f}.ceiling_z")
        if not cz > fz:
            raise ValueError(f"{f}.ceiling_z: ceiling_z = {cz:g} must be above floor_z = {fz:g}")
        check_polygon(room.get("floor_polygon"), f"{f}.floor_polygon")
        walls = room.get("walls", [])
        if not isinstance(walls, list):
            raise ValueError(f"{f}.walls: expected a list")
        for k, wall in enumerate(walls):
            fw = f"{f}.walls[{k}]"
            if not isinstance(wall, Mapping):
                raise ValueError(f"{fw}: expected a JSON object")
            seg = wall.get("segment")
            if not (isinstance(seg, list) and len(seg) == 2):
                raise ValueError(f"{fw}.segment: expected two [x, y] points")
            for j, pt in enumerate(seg):
                check_vector(pt, 2, f"{fw}.segment[{j}]")
            n = check_vector(wall.get("normal"), 3, f"{fw}.normal")
            if abs(np.linalg.norm(n) - 1) > 1e-3:
                raise ValueError(f"{fw}.normal: must be a unit 3-vector")
            check_number(wall.get("distance"), f"{fw}.distance")
            problem = id_list_problem(wall.get("views", []), ids)
            if problem is not None:
                raise ValueError(f"{fw}.views: {problem}")


def read_scene_layout(folder: str | os.PathLike[str], ids: Any = None) -> dict[str, Any] | None:
    """``folder/scene_layout.json`` (a fused reconstruction's scene), checked (:func:`check_scene_layout`);
    ``None`` when the folder has none."""
    path = Path(folder) / SCENE_LAYOUT
    if not path.is_file():
        return None
    data = read_json_file(path, "fused scene layout", dict)
    check_scene_layout(data, str(path), ids)
    return data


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
    """Per panorama id ``(pose, (H, W))`` of a ``scene_identity``, checked (ids, poses, sizes)."""
    if not isinstance(identity, Mapping) or not isinstance(identity.get("panoramas"), list):
        raise ValueError(f"{where}: no 'scene_identity' (not written by this version of layoutmvs reconstruct)")
    name = identity.get("name")
    if name is not None and not isinstance(name, str):
        raise ValueError(f"{where}: scene_identity.name must be a string, got {show(name)}")
    out: dict[str, tuple[np.ndarray, tuple[int, int]]] = {}
    lower: dict[str, str] = {}
    for i, p in enumerate(identity["panoramas"]):
        f = f"{where}: scene_identity.panoramas[{i}]"
        if not isinstance(p, Mapping) or not all(k in p for k in ("id", "T_world_cam", "image_size")):
            raise ValueError(f"{where}: a malformed 'scene_identity' entry (id, 4 x 4 T_world_cam, [H, W] image_size)")
        pid = check_pano_id(p["id"], f"{f}.id")
        if pid.lower() in lower:
            raise ValueError(f"{f}.id: panorama ids {pid!r} / {lower[pid.lower()]!r} are not unique (ignoring case)")
        lower[pid.lower()] = pid
        T = _check_pose(p["T_world_cam"], f, "T_world_cam")
        out[pid] = (T, _check_image_size(p["image_size"], f))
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
        ValueError: a file that is not valid JSON, a malformed summary (:func:`check_summary`) or record
            (:func:`check_record`), a record whose ``pano_id`` is not its file's, a record of another scene.
    """
    pred = Path(folder)
    if not pred.is_dir():
        raise FileNotFoundError(f"reconstruction folder {str(pred)!r}: no such folder")
    path = pred / SUMMARY
    if not path.is_file():
        raise FileNotFoundError(f"{path}: not found; {str(pred)!r} is not a finished reconstruction")
    summary = read_json_file(path, "reconstruction summary", dict)
    ident = check_summary(summary, str(path))  # every id a panorama id of the scene identity: none leaves views/
    records = []
    for p in summary["panoramas"]:
        rp = record_path(pred, p["id"])
        rec = read_json_file(rp, "reconstruction record (the summary lists it)", dict)
        check_record(rec, str(rp))
        if rec["pano_id"] != p["id"]:
            raise ValueError(f"{rp}: pano_id: holds panorama {rec['pano_id']!r}, not {p['id']!r} (its file name)")
        unknown = [i for i in rec.get("source_ids", []) if i not in ident]
        if unknown:
            raise ValueError(f"{rp}: source_ids: panorama {unknown[0]!r} is not in the summary's scene_identity")
        _compare(ident, rec["pano_id"], rec["T_world_cam"], rec["image_size"], str(rp), "the summary's scene")
        records.append(rec)
    return summary, records


def read_view_range(folder: str | os.PathLike[str], pano_id: str, shape: tuple[int, int]) -> np.ndarray:
    """The layout range ``(H, W)`` float64 metres of one panorama of a reconstruction (0 unknown)."""
    path = range_path(folder, pano_id)
    return read_range_png(path, str(path), shape)
