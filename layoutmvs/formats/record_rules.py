"""The rules of a reconstruction's records (docs/design.md, "Reconstruction output"): ``views/<id>.json``
(:func:`check_record`) and ``summary.json`` (:func:`check_summary`), built on the readers' shared rules of
:mod:`layoutmvs.formats.validate`; the typed records (:mod:`layoutmvs.formats.record_types`) are built only from
what these accept. Each failure is one ``ValueError`` ``"<file>: <field>: <rule>"``.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from layoutmvs.formats.layout_io import read_horizonnet_json
from layoutmvs.formats.validate import (
    MAX_COORD,
    check_image_size,
    check_pano_id,
    check_pose,
    field_error,
    id_list_problem,
    is_finite,
    is_number,
    polygon_problem,
    show,
)

__all__ = ["RECORD_KEYS", "check_record", "check_summary", "identity_map"]

#: Keys every reconstruction record (``views/<id>.json``) has.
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
#: How far a confidence may stray outside [0, 1] (float rounding of the methods' formulas).
_CONF_TOL = 1e-6


def check_record(rec: Any, name: str) -> None:
    """Raise ``ValueError`` naming ``name`` (the file) and the field unless ``rec`` is a well-formed record.

    The rules (docs/design.md, "Reconstruction output"; the bounds above): every key of :data:`RECORD_KEYS`;
    ``pano_id`` a panorama id; ``method`` a string; finite ``camera_height`` > 0, ``floor_z`` < ``ceiling_z``
    (m, within ``MAX_COORD``); ``T_world_cam`` a finite SE(3) pose; ``image_size`` ``[H, 2H]``;
    ``floor_polygon`` a simple polygon of 3 to ``MAX_CORNERS`` corners; ``layout`` a HorizonNet JSON of at
    most ``MAX_CORNERS`` corners at ``image_size`` with one wall element per corner; ``elements`` the
    ceiling, the floor and the walls, each a world plane with a unit normal, a finite distance, ``measured``
    true / false and ``confidence`` in [0, 1]; ``source_ids`` panorama ids; ``method_info`` (and
    ``fusion``, ``layout_sanitized``, ``layout_repaired``, when present and not null) JSON objects;
    ``polygon_source`` and ``layout_source`` strings (or null).
    """
    if not isinstance(rec, Mapping):
        raise ValueError(f"{name}: expected a JSON object, got {type(rec).__name__}")
    for key in RECORD_KEYS:
        if key not in rec:
            raise ValueError(f"{name}: missing key {key!r} (not a layoutmvs reconstruction record)")
    check_pano_id(rec["pano_id"], f"{name}: pano_id")
    if not isinstance(rec["method"], str):
        raise field_error(name, "method", f"must be a string, got {show(rec['method'])}")
    for key in ("camera_height", "floor_z", "ceiling_z"):
        v = rec[key]
        if not is_number(v) or not is_finite(v):
            raise ValueError(f"{name}: {key} must be a finite number, got {show(v)}")
        if abs(float(v)) > MAX_COORD:
            raise ValueError(f"{name}: {key}: coordinates beyond {MAX_COORD:g} m (not a room)")
    if not float(rec["camera_height"]) > 0:
        raise ValueError(f"{name}: camera_height must be above 0 m, got {rec['camera_height']!r}")
    if not float(rec["ceiling_z"]) > float(rec["floor_z"]):
        raise ValueError(f"{name}: ceiling_z = {rec['ceiling_z']!r} must be above floor_z = {rec['floor_z']!r}")
    check_pose(rec["T_world_cam"], name)
    H, W = check_image_size(rec["image_size"], name)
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
    for key in ("fusion", "layout_sanitized", "layout_repaired"):
        if rec.get(key) is not None and not isinstance(rec[key], Mapping):
            raise ValueError(f"{name}: {key!r} must be a JSON object")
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
    if not is_number(d) or not is_finite(d) or abs(d) > MAX_COORD:
        raise ValueError(f"{name}: element {k}: 'distance' must be a finite number (m)")
    c = el.get("confidence", 0.0)
    if not is_number(c) or not is_finite(c):
        raise ValueError(f"{name}: element {k}: 'confidence' must be a finite number")
    if not -_CONF_TOL <= c <= 1 + _CONF_TOL:
        raise ValueError(f"{name}: element {k}: 'confidence' must be in [0, 1], got {c!r}")
    if not isinstance(el.get("measured", False), bool):
        raise ValueError(f"{name}: element {k}: 'measured' must be true or false")


# ---------------------------------------------------------------------------------------------- summaries


def check_summary(summary: Any, where: str) -> dict[str, tuple[np.ndarray, tuple[int, int]]]:
    """Raise ``ValueError`` naming ``where`` (the file) and the field unless ``summary`` is a well-formed
    ``summary.json``.

    The rules: ``scene_identity`` names the scene's panoramas (ids unique even ignoring case, SE(3) poses,
    ``[H, 2H]`` sizes); ``panoramas`` (the reconstructed ones) and ``failed`` list ids of it, each at most
    once, none in both; ``method``, ``scene``, ``scene_name`` are strings, ``warnings`` a list of strings,
    ``floor_consensus`` null or a list of objects whose ``views`` / ``used`` / ``outliers`` are ids of the scene.

    Returns:
        Per panorama id of the scene identity its ``(pose (4, 4), (H, W))``.
    """
    if not isinstance(summary, Mapping):
        raise ValueError(f"{where}: expected a JSON object, got {type(summary).__name__}")
    ident = identity_map(summary.get("scene_identity"), where)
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
    groups = summary.get("floor_consensus")
    groups = [] if groups is None else groups
    if not isinstance(groups, list) or not all(isinstance(g, Mapping) for g in groups):
        raise ValueError(f"{where}: 'floor_consensus' must be a list of JSON objects")
    for i, g in enumerate(groups):
        for key in ("views", "used", "outliers"):
            problem = id_list_problem(g.get(key, []), ident)
            if problem is not None:
                raise ValueError(f"{where}: floor_consensus[{i}].{key}: {problem}")
    return ident


def identity_map(identity: Any, where: str) -> dict[str, tuple[np.ndarray, tuple[int, int]]]:
    """Per panorama id ``(pose, (H, W))`` of a summary's ``scene_identity``, checked (ids, poses, sizes)."""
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
        T = check_pose(p["T_world_cam"], f, "T_world_cam")
        out[pid] = (T, check_image_size(p["image_size"], f))
    return out
