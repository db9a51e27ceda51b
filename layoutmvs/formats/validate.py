"""The rules every reader applies to what it reads back: ids, numbers, floor polygons, sizes.

One copy of each rule, used by the readers of each format -- ``scene.json`` (:mod:`layoutmvs.formats.folder`),
a reconstruction's ``summary.json``, ``views/<id>.json`` and ``scene_layout.json``
(:mod:`layoutmvs.formats.records`), a 2D layout (:mod:`layoutmvs.formats.layout_io`) -- so that fuse, report,
evaluate, the pseudo-labels and the notebooks only ever see checked values:

* a panorama id matches :data:`PANO_ID_PATTERN` in full, is not ``.`` or ``..`` and has at most
  :data:`MAX_ID_LENGTH` characters (ids name files: ``rgb/<id>.png``, ``views/<id>.layout_depth.png``);
* a number is finite (JSON input is parsed without ``NaN`` / ``Infinity``, :mod:`layoutmvs.io.jsonfile`)
  and a coordinate (m) lies within :data:`MAX_COORD` of the origin;
* a floor polygon has 3 to :data:`MAX_CORNERS` ``[x, y]`` corners, is simple (no two edges cross or touch:
  a bow-tie is refused, never repaired -- a repair would have to guess which room was meant) and has a
  non-zero area;
* a 2D layout has 3 to :data:`MAX_CORNERS` corners;
* a pose is a finite 4 x 4 SE(3) matrix (:func:`check_pose`), an image size a panorama's ``[H, 2H]``
  (:func:`check_image_size`);
* a reconstruction's ``views/<id>.json`` (:func:`check_record`) and ``summary.json`` (:func:`check_summary`)
  follow docs/design.md, "Reconstruction output"; the typed records
  (:mod:`layoutmvs.formats.record_types`) are built only from what these accept.

Each failure is one ``ValueError`` ``"<file>: <field>: <rule>"``.
"""

from __future__ import annotations

import math
import re
from collections.abc import Collection, Mapping
from typing import Any, TypeGuard, cast

import numpy as np

from layoutmvs.io.png16 import MAX_PANORAMA_WIDTH

__all__ = [
    "PANO_ID_PATTERN",
    "PANO_ID_RE",
    "MAX_ID_LENGTH",
    "MAX_CORNERS",
    "MAX_COORD",
    "show",
    "pano_id_problem",
    "check_pano_id",
    "is_number",
    "check_number",
    "check_vector",
    "polygon_problem",
    "check_polygon",
    "check_corner_count",
    "id_list_problem",
    "RECORD_KEYS",
    "check_pose",
    "check_image_size",
    "check_record",
    "check_summary",
    "identity_map",
]

#: What a panorama id may hold (in full): it names files (docs/design.md, "Scene folder").
PANO_ID_PATTERN = r"[A-Za-z0-9_.-]+"
PANO_ID_RE = re.compile(PANO_ID_PATTERN)
#: The longest panorama id: ``views/<id>.layout_depth.png`` stays below the usual 255-byte file name limit.
MAX_ID_LENGTH = 200
#: The most corners of a 2D layout (per layout file, per record's ``layout``) and of a floor polygon.
MAX_CORNERS = 256
#: Coordinates (m) beyond which a value is not a room (keeps the polygon library's arithmetic finite).
MAX_COORD = 1e6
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
#: The SE(3) tolerance of a pose read back (``scene.json``'s).
_SE3_ATOL = 1e-4
#: How far a confidence may stray outside [0, 1] (float rounding of the methods' formulas).
_CONF_TOL = 1e-6


def show(x: Any, limit: int = 60) -> str:
    """``repr(x)``, cut to about ``limit`` characters (a hostile value does not flood the one error line)."""
    text = repr(x)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def pano_id_problem(pid: Any) -> str | None:
    """Why ``pid`` is not a panorama id (``None`` when it is one)."""
    if not isinstance(pid, str):
        return f"expected a panorama id (a string), got {show(pid)}"
    if len(pid) > MAX_ID_LENGTH:
        return f"invalid panorama id {show(pid)}: {len(pid)} characters, more than {MAX_ID_LENGTH}"
    if not PANO_ID_RE.fullmatch(pid) or pid in (".", ".."):
        return (
            f"invalid panorama id {show(pid)}: ids are file names, use only [A-Za-z0-9_.-] "
            "(no path separators, not '.' or '..')"
        )
    return None


def check_pano_id(pid: Any, where: str) -> str:
    """``pid`` if it is a panorama id, else ``ValueError("<where>: invalid panorama id ...")``."""
    problem = pano_id_problem(pid)
    if problem is not None:
        raise ValueError(f"{where}: {problem}")
    return cast(str, pid)  # pano_id_problem: a str


def is_number(x: Any) -> TypeGuard[int | float]:
    """An int or float (not a bool)."""
    return isinstance(x, int | float) and not isinstance(x, bool)


def check_number(
    x: Any, where: str, lo: float | None = None, hi: float | None = None, bound: float | None = MAX_COORD
) -> float:
    """``x`` as a float: a finite number, ``|x| <= bound`` (m) and within ``[lo, hi]`` when given."""
    try:
        ok = is_number(x) and math.isfinite(float(x))
    except OverflowError:  # an int beyond the float range
        ok = False
    if not ok:
        raise ValueError(f"{where}: expected a finite number, got {show(x)}")
    v = float(x)
    if bound is not None and abs(v) > bound:
        raise ValueError(f"{where}: {v:g} is beyond {bound:g} m (not a room)")
    if (lo is not None and v < lo) or (hi is not None and v > hi):
        raise ValueError(f"{where}: {v:g} is outside [{lo:g}, {hi:g}]")
    return v


def _number_rows(x: Any, cols: int) -> bool:
    return isinstance(x, list | tuple) and all(
        isinstance(r, list | tuple) and len(r) == cols and all(is_number(c) for c in r) for r in x
    )


def check_vector(x: Any, n: int, where: str, bound: float | None = MAX_COORD) -> np.ndarray:
    """``(n,)`` float64 of a list of ``n`` finite numbers (each within ``bound``)."""
    if not (isinstance(x, list | tuple) and len(x) == n and all(is_number(c) for c in x)):
        raise ValueError(f"{where}: expected a list of {n} numbers")
    try:
        v = np.asarray(x, dtype=np.float64)
    except OverflowError:
        v = np.full(n, np.inf)
    if not np.isfinite(v).all():
        raise ValueError(f"{where}: contains a number that is not finite")
    if bound is not None and np.abs(v).max() > bound:
        raise ValueError(f"{where}: coordinates beyond {bound:g} m (not a room)")
    return v


def polygon_problem(xy: Any, distinct: bool = False) -> tuple[np.ndarray | None, str | None]:
    """``(points (N, 2) float64, None)`` for a good floor polygon, else ``(None, why)`` (the module's rules).

    Args:
        xy: a list of ``[x, y]`` number pairs, or an ``(N, 2)`` array; a closing corner equal to the
            first is dropped.
        distinct: refuse a corner repeated at once (a zero-length wall), as ``scene.json`` does.
    """
    if isinstance(xy, np.ndarray):
        if xy.ndim != 2 or xy.shape[1:] != (2,) or not np.issubdtype(xy.dtype, np.number):
            return None, f"expected an Nx2 list of [x, y], got an array of shape {xy.shape}"
    elif not _number_rows(xy, 2):
        return None, "expected a list of [x, y] number pairs"
    if len(xy) > MAX_CORNERS + 1:  # before any arithmetic: a 10,000-corner polygon costs nothing more
        return None, f"{len(xy)} corners, more than the {MAX_CORNERS} a polygon may have"
    try:
        p = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    except OverflowError:
        return None, "contains a number that is not finite"
    if not np.isfinite(p).all():
        return None, "contains NaN or Inf"
    if len(p) >= 2 and np.array_equal(p[0], p[-1]):
        p = p[:-1]
    if len(p) > MAX_CORNERS:
        return None, f"{len(p)} corners, more than the {MAX_CORNERS} a polygon may have"
    if len(p) < 3:
        return None, f"a floor polygon needs at least 3 corners, got {len(p)}"
    if np.abs(p).max() > MAX_COORD:
        return None, f"coordinates beyond {MAX_COORD:g} m (not a room)"
    if distinct and np.any(np.all(p == np.roll(p, -1, axis=0), axis=1)):
        return None, "the polygon repeats a corner (a zero-length wall)"
    import shapely
    from shapely.geometry import LinearRing, Polygon

    ring = LinearRing(p)
    if not ring.is_simple:
        where = ""
        m = re.search(r"\[([-+0-9.eE]+) ([-+0-9.eE]+)\]", shapely.is_valid_reason(Polygon(p)))
        if m:
            where = f" at ({float(m.group(1)):.6g}, {float(m.group(2)):.6g})"
        return None, f"the polygon self-intersects{where}; it must be simple (no two edges may cross or touch)"
    if not Polygon(p).area > 0.0:
        return None, "the polygon has zero area"
    return np.ascontiguousarray(p), None


def check_polygon(xy: Any, where: str, distinct: bool = False) -> np.ndarray:
    """``(N, 2)`` float64 of a good floor polygon (:func:`polygon_problem`), else ``ValueError("<where>: ...")``."""
    p, problem = polygon_problem(xy, distinct)
    if p is None:
        raise ValueError(f"{where}: {problem}")
    return p


def check_corner_count(n: int, where: str, what: str = "a layout") -> None:
    """Refuse more than :data:`MAX_CORNERS` corners (``ValueError("<where>: ...")``)."""
    if n > MAX_CORNERS:
        raise ValueError(f"{where}: {n} corners, more than the {MAX_CORNERS} {what} may have")


def id_list_problem(ids: Any, known: Collection[str] | None = None) -> str | None:
    """Why ``ids`` is not a list of panorama ids (of ``known`` when given); ``None`` when it is."""
    if not isinstance(ids, list):
        return f"expected a list of panorama ids, got {show(ids)}"
    for pid in ids:
        problem = pano_id_problem(pid)
        if problem is not None:
            return problem
        if known is not None and pid not in known:
            return f"panorama {pid!r} is not in the scene"
    return None


# ---------------------------------------------------------------------------------------------- poses, sizes


def _field_error(name: str, key: str, rule: str) -> ValueError:
    return ValueError(f"{name}: {key!r} {rule}")


def _finite(v: Any) -> bool:
    try:
        return math.isfinite(float(v))
    except OverflowError:
        return False


def check_pose(T: Any, name: str, key: str = "T_world_cam") -> np.ndarray:
    """``(4, 4)`` float64 of a finite SE(3) pose (to 1e-4, as ``scene.json``'s) with its position within
    ``MAX_COORD``, given as a JSON list of 4 rows of 4 numbers; else ``ValueError("<name>: <key> ...")``."""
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


def check_image_size(size: Any, name: str, key: str = "image_size") -> tuple[int, int]:
    """``(H, W)`` of a JSON ``[H, W]`` of positive integers with ``W = 2 H <= MAX_PANORAMA_WIDTH``."""
    if not (isinstance(size, list) and len(size) == 2 and all(type(s) is int and s > 0 for s in size)):
        raise _field_error(name, key, "must be [H, W] positive integers")
    h, w = size
    if w != 2 * h or w > MAX_PANORAMA_WIDTH:
        raise ValueError(f"{name}: {key!r} must be [H, 2H] with W <= {MAX_PANORAMA_WIDTH} (a panorama), got {size}")
    return h, w


# ---------------------------------------------------------------------------------------------- records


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
    from layoutmvs.formats.layout_io import read_horizonnet_json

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
    if not is_number(d) or not _finite(d) or abs(d) > MAX_COORD:
        raise ValueError(f"{name}: element {k}: 'distance' must be a finite number (m)")
    c = el.get("confidence", 0.0)
    if not is_number(c) or not _finite(c):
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
