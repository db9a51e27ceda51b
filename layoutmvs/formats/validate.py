"""The rules every reader applies to what it reads back: ids, numbers, floor polygons, sizes.

One copy of each rule, used by the readers of each format -- ``scene.json`` (:mod:`layoutmvs.formats.folder`),
a reconstruction's ``summary.json``, ``views/<id>.json`` and ``scene_layout.json``
(:mod:`layoutmvs.formats.reconstruction_io`), a 2D layout (:mod:`layoutmvs.formats.layout_io`) -- so that fuse, report,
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
* the rules of a reconstruction's records build on these: :mod:`layoutmvs.formats.record_rules`.

Each failure is one ``ValueError`` ``"<file>: <field>: <rule>"``.
"""

from __future__ import annotations

import math
import re
from collections.abc import Collection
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
    "check_pose",
    "check_image_size",
    "field_error",
    "is_finite",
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
#: The SE(3) tolerance of a pose read back (``scene.json``'s).
_SE3_ATOL = 1e-4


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


def field_error(name: str, key: str, rule: str) -> ValueError:
    return ValueError(f"{name}: {key!r} {rule}")


def is_finite(v: Any) -> bool:
    try:
        return math.isfinite(float(v))
    except OverflowError:
        return False


def check_pose(T: Any, name: str, key: str = "T_world_cam") -> np.ndarray:
    """``(4, 4)`` float64 of a finite SE(3) pose (to 1e-4, as ``scene.json``'s) with its position within
    ``MAX_COORD``, given as a JSON list of 4 rows of 4 numbers; else ``ValueError("<name>: <key> ...")``."""
    # lazy: keeps this module free of kornia, torch, tqdm until it is needed
    from layoutmvs.geometry.checks import check_se3

    ok = isinstance(T, list) and len(T) == 4
    ok = ok and all(isinstance(r, list) and len(r) == 4 and all(is_number(c) for c in r) for r in T)
    try:
        M = np.asarray(T, dtype=np.float64) if ok else np.zeros(0)
    except (TypeError, ValueError, OverflowError):
        M = np.zeros(0)
    if M.shape != (4, 4) or not np.isfinite(M).all():
        raise field_error(name, key, "must be a finite 4 x 4 matrix")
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
        raise field_error(name, key, "must be [H, W] positive integers")
    h, w = size
    if w != 2 * h or w > MAX_PANORAMA_WIDTH:
        raise ValueError(f"{name}: {key!r} must be [H, 2H] with W <= {MAX_PANORAMA_WIDTH} (a panorama), got {size}")
    return h, w


# ---------------------------------------------------------------------------------------------- records
