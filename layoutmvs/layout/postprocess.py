"""Post-processing of a HorizonNet-style network output into a :class:`~layoutmvs.layout.layout2d.Layout2D`.

:func:`postprocess`: corner columns by non-maximum suppression, the floor boundary lifted at camera height 1,
a Manhattan or a general fit, and a chain of fallbacks (``info["method"]``) so that any finite input gives a
valid layout around the camera. See docs/design.md, "Post-processing the layout network's output".
"""

from __future__ import annotations

import math
from typing import Any, Literal, cast, overload

import numpy as np
from scipy.optimize import minimize_scalar
from shapely.errors import GEOSException
from shapely.geometry import LinearRing, MultiPoint, Point, Polygon

from layoutmvs.geometry import column_to_longitude, latitude_to_row, longitude_to_column, row_to_latitude

from .layout2d import Layout2D
from .peaks import find_corner_peaks, subcolumn_offsets

__all__ = ["MIN_ELEVATION", "postprocess", "find_corner_peaks", "floor_polygon_xy", "layout_polygon_problem"]

#: Smallest angle (rad) between a clamped boundary and the horizon or a pole.
MIN_ELEVATION = 1e-2
#: Two same-orientation neighbouring walls merge when their offsets differ by less than this fraction.
_MERGE_TOL = 0.1
_TWO_PI = 2.0 * math.pi


class _FitError(ValueError):
    """A post-processing stage cannot produce a valid layout (triggers the next fallback)."""


# --------------------------------------------------------------------------------------------------------------
# input checks


def _as_array(x: Any, name: str) -> np.ndarray:
    if hasattr(x, "detach"):  # torch.Tensor without importing torch
        x = x.detach().cpu().numpy()
    try:
        arr = np.asarray(x, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name}: cannot convert to a float array ({exc})") from exc
    return arr


def _check_inputs(
    boundary: Any,
    corner: Any,
    height: int,
    width: int,
    mode: str,
    min_corners: int,
    max_corners: int,
    nms_radius: int | None,
    peak_threshold: float,
    camera_height: float,
) -> tuple[np.ndarray, np.ndarray]:
    b = _as_array(boundary, "boundary")
    c = _as_array(corner, "corner")
    if b.ndim != 2 or b.shape[0] != 2 or b.shape[1] < 1:
        raise ValueError(f"boundary: expected shape (2, Wc) with Wc >= 1, got {b.shape}")
    if c.shape != (b.shape[1],):
        raise ValueError(f"corner: expected shape ({b.shape[1]},) to match boundary, got {c.shape}")
    if not np.isfinite(b).all():
        raise ValueError("boundary: contains NaN or Inf")
    if not np.isfinite(c).all():
        raise ValueError("corner: contains NaN or Inf")
    if int(height) != height or int(width) != width or height < 1 or width != 2 * height:
        raise ValueError(f"height, width: expected positive integers with width = 2 * height, got {height}, {width}")
    if mode not in ("manhattan", "general"):
        raise ValueError(f"mode: expected 'manhattan' or 'general', got {mode!r}")
    if not 3 <= min_corners <= max_corners:
        raise ValueError(
            f"min_corners, max_corners: expected 3 <= min_corners <= max_corners, got {min_corners}, {max_corners}"
        )
    if nms_radius is not None and (int(nms_radius) != nms_radius or nms_radius < 0):
        raise ValueError(f"nms_radius: expected None or an integer >= 0, got {nms_radius}")
    if not math.isfinite(peak_threshold):
        raise ValueError(f"peak_threshold: expected a finite number, got {peak_threshold}")
    if not (math.isfinite(camera_height) and camera_height > 0):
        raise ValueError(f"camera_height: expected a finite number > 0, got {camera_height}")
    return b, c


# --------------------------------------------------------------------------------------------------------------
# peaks


def _theta(u: np.ndarray, width: int) -> np.ndarray:
    return column_to_longitude(np.asarray(u, dtype=np.float64), width)


def _interp_wrap(values: np.ndarray, u: np.ndarray, width: int) -> np.ndarray:
    """Linear interpolation of per-column ``values`` ``(Wc,)`` at pixel columns ``u`` ``(K,)``, wrapping around."""
    wc = values.shape[0]
    c = np.asarray(u, dtype=np.float64) * wc / width - 0.5
    i0 = np.floor(c)
    f = c - i0
    i0 = i0.astype(np.int64) % wc
    return cast(np.ndarray, (1.0 - f) * values[i0] + f * values[(i0 + 1) % wc])


def _corners_from_floor_xy(xy: np.ndarray, z_ceil: float | np.ndarray, height: int, width: int) -> np.ndarray:
    """``(N, 3)`` corners ``(u, v_ceiling, v_floor)`` of floor points ``(N, 2)`` (camera height 1)."""
    r = np.hypot(xy[:, 0], xy[:, 1])
    theta = np.arctan2(xy[:, 1], xy[:, 0])
    u = np.mod(longitude_to_column(theta, width), width)
    u = np.where(u >= width, 0.0, u)
    v_floor = latitude_to_row(-np.arctan2(1.0, r), height)
    v_ceil = latitude_to_row(np.arctan2(z_ceil, r), height)
    return np.stack([u, v_ceil, v_floor], axis=1)


def _roll_to_smallest_u(corners: np.ndarray) -> np.ndarray:
    return np.roll(corners, -int(np.argmin(corners[:, 0])), axis=0)


def floor_polygon_xy(
    layout: Layout2D | np.ndarray, height: int | None = None, width: int | None = None, camera_height: float = 1.0
) -> np.ndarray:
    """The floor corners of a 2D layout lifted to the floor plane, camera frame xy (m).

    Args:
        layout: a :class:`Layout2D`, or corners ``(N, 3)`` with ``height`` and ``width`` given.
        camera_height: the camera's height above the floor (m).

    Returns:
        ``(N, 2)`` points ``r (cos theta, sin theta)`` with ``r = h / tan(-phi(v_floor))``
        (``inf`` / negative for corners on or above the horizon).
    """
    if isinstance(layout, Layout2D):
        corners, height, width = layout.corners, layout.height, layout.width
    else:
        corners = np.asarray(layout, dtype=np.float64)
        if height is None or width is None:
            raise ValueError("height, width: required when layout is an array of corners")
    theta = _theta(corners[:, 0], width)
    phi = row_to_latitude(corners[:, 2], height)
    with np.errstate(all="ignore"):
        r = camera_height / np.tan(-phi)
    return np.stack([r * np.cos(theta), r * np.sin(theta)], axis=1)


def layout_polygon_problem(corners: np.ndarray, height: int, width: int) -> str | None:
    """Why corners ``(N, 3)`` do not make an acceptable layout, or ``None`` when they do.

    Acceptable: ``N >= 3``, finite, ``0 <= u < W``, ``0 <= v_ceiling < H/2 < v_floor <= H``, and the lifted
    floor polygon (:func:`floor_polygon_xy`, camera height 1) is valid, simple and strictly contains the camera.
    """
    corners = np.asarray(corners, dtype=np.float64)
    if corners.ndim != 2 or corners.shape[1] != 3 or corners.shape[0] < 3:
        return f"fewer than 3 corners ({corners.shape})"
    if not np.isfinite(corners).all():
        return "non-finite corners"
    u, vc, vf = corners.T
    if (u < 0).any() or (u >= width).any():
        return "u outside [0, W)"
    if (vc < 0).any() or (vc >= height / 2).any() or (vf <= height / 2).any() or (vf > height).any():
        return "corner rows on the wrong side of the horizon"
    xy = floor_polygon_xy(corners, height, width)
    if not np.isfinite(xy).all():
        return "non-finite lifted floor polygon"
    with np.errstate(all="ignore"):
        try:
            ring = LinearRing(xy)
            poly = Polygon(xy)
            if not (ring.is_simple and poly.is_valid and poly.is_simple):
                return "floor polygon is not simple"
            if not poly.contains(Point(0.0, 0.0)):
                return "floor polygon does not contain the camera"
        except (GEOSException, ValueError) as exc:
            return f"shapely: {exc}"
    return None


# --------------------------------------------------------------------------------------------------------------
# Manhattan fit


def _wall_columns(peaks: np.ndarray, wc: int) -> list[np.ndarray]:
    """Per wall ``k`` (peak ``k`` to peak ``k + 1``, wrapping): its column indices, ends trimmed."""
    walls = []
    k_n = len(peaks)
    for k in range(k_n):
        a = int(peaks[k])
        gap = (int(peaks[(k + 1) % k_n]) - a) % wc
        idx = np.arange(a, a + (gap if gap > 0 else wc) + 1) % wc
        n = len(idx)
        t = max(1, n // 10)
        if n - 2 * t >= 2:
            idx = idx[t : n - t]
        walls.append(idx)
    return walls


def _rotate(xy: np.ndarray, psi: float | np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Coordinates of ``xy`` ``(..., M, 2)`` in a frame rotated by ``psi``: ``(x', y')``."""
    c, s = np.cos(psi), np.sin(psi)
    x, y = xy[..., 0], xy[..., 1]
    return c * x + s * y, -s * x + c * y


def _l1_dev(a: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Weighted L1 deviation from the median along the last axis."""
    med = np.median(a, axis=-1, keepdims=True)
    return cast(np.ndarray, (np.abs(a - med) * w).sum(axis=-1))


def _yaw_cost(psi: float | np.ndarray, pts: list[np.ndarray], wts: list[np.ndarray]) -> np.ndarray:
    psi = np.atleast_1d(np.asarray(psi, dtype=np.float64))[:, None]
    total = np.zeros(psi.shape[0])
    for p, w in zip(pts, wts, strict=True):
        xr, yr = _rotate(p[None], psi)
        total += np.minimum(_l1_dev(xr, w), _l1_dev(yr, w))
    return total


def _fit_manhattan(xy: np.ndarray, peaks: np.ndarray) -> tuple[np.ndarray, float]:
    """Axis-aligned walls through the floor points between consecutive peaks.

    Args:
        xy: ``(Wc, 2)`` lifted floor-boundary points (camera height 1).
        peaks: ``(K,)`` ascending corner columns.

    Returns:
        ``(corners_xy (M, 2), psi)``: the floor corners in wall order (ascending ``u``)
        and the dominant wall direction (rad, in ``[0, pi/2)``).
    """
    wc = xy.shape[0]
    if len(peaks) < 2:
        raise _FitError("manhattan: fewer than 2 corner columns")
    cols = _wall_columns(peaks, wc)
    r = np.hypot(xy[:, 0], xy[:, 1])
    w_all = 1.0 / np.maximum(r, 1e-6)
    pts = [xy[c] for c in cols]
    wts = [w_all[c][None] for c in cols]
    grid = np.deg2rad(np.arange(90.0))
    costs = _yaw_cost(grid, pts, wts)
    psi0 = float(grid[int(np.argmin(costs))])
    step = float(np.deg2rad(1.0))
    res = minimize_scalar(
        lambda p: float(_yaw_cost(p, pts, wts)[0]),
        bounds=(psi0 - step, psi0 + step),
        method="bounded",
        options={"xatol": 1e-8},
    )
    psi = float(res.x) if np.isfinite(res.fun) and res.fun <= costs.min() else psi0
    psi = psi % (math.pi / 2)

    xr_all, yr_all = _rotate(xy, psi)
    rot = np.stack([xr_all, yr_all], axis=1)
    # walls: [axis (0: x' = const, 1: y' = const), offset, columns, end column (the corner column after it)]
    walls: list[list[Any]] = []
    for k, c in enumerate(cols):
        dx = _l1_dev(rot[c, 0], w_all[c])
        dy = _l1_dev(rot[c, 1], w_all[c])
        axis = 0 if dx <= dy else 1
        walls.append([axis, float(np.median(rot[c, axis])), c, int(peaks[(k + 1) % len(peaks)])])

    # resolve neighbouring walls of the same orientation: merge when collinear, else insert a perpendicular wall
    for _ in range(4 * len(walls) + 4):
        n = len(walls)
        if n < 2:
            break
        same = [k for k in range(n) if walls[k][0] == walls[(k + 1) % n][0]]
        if not same:
            break
        k = same[0]
        k2 = (k + 1) % n
        a, b = walls[k], walls[k2]
        scale = max(abs(a[1]), abs(b[1]), 1e-9)
        if abs(a[1] - b[1]) <= _MERGE_TOL * scale:
            c = np.concatenate([a[2], b[2]])
            merged = [a[0], float(np.median(rot[c, a[0]])), c, b[3]]
            walls[k] = merged
            del walls[k2]
        else:
            j = a[3]
            axis = 1 - a[0]
            walls.insert(k + 1, [axis, float(rot[j, axis]), np.array([j]), j])
    n = len(walls)
    if n < 4 or any(walls[k][0] == walls[(k + 1) % n][0] for k in range(n)):
        raise _FitError(f"manhattan: could not alternate wall orientations ({n} walls)")

    corners_rot = np.zeros((n, 2))
    for k in range(n):
        prev, cur = walls[k - 1], walls[k]  # corner k starts wall k
        corners_rot[k, prev[0]] = prev[1]
        corners_rot[k, cur[0]] = cur[1]
    cs, sn = math.cos(psi), math.sin(psi)
    corners_xy = np.stack(
        [cs * corners_rot[:, 0] - sn * corners_rot[:, 1], sn * corners_rot[:, 0] + cs * corners_rot[:, 1]], axis=1
    )
    # drop consecutive duplicates (zero-length walls)
    scale = max(float(np.abs(corners_xy).max()), 1e-9)
    keep = np.linalg.norm(corners_xy - np.roll(corners_xy, 1, axis=0), axis=1) > 1e-9 * scale
    corners_xy = corners_xy[keep]
    if len(corners_xy) < 3:
        raise _FitError("manhattan: fewer than 3 distinct corners")
    return corners_xy, psi


# --------------------------------------------------------------------------------------------------------------
# fallbacks


def _hull_corners(xy: np.ndarray, max_corners: int) -> np.ndarray:
    """Vertices ``(M, 2)`` of the convex hull of ``xy``, simplified to at most ``max_corners`` while it keeps the
    camera inside (else the fewest vertices that do)."""
    if len(xy) < 3:
        raise _FitError("hull: fewer than 3 boundary points")
    origin = Point(0.0, 0.0)
    with np.errstate(all="ignore"):
        hull = MultiPoint([tuple(p) for p in xy]).convex_hull
        if not isinstance(hull, Polygon) or not hull.contains(origin):
            raise _FitError("hull: the boundary points do not surround the camera")
        best = hull
        tol = 0.01 * math.sqrt(hull.area)
        for _ in range(12):
            simp = hull.simplify(tol, preserve_topology=True)
            if not (
                isinstance(simp, Polygon) and simp.is_valid and len(simp.exterior.coords) >= 4 and simp.contains(origin)
            ):
                break
            best = simp
            if len(simp.exterior.coords) - 1 <= max_corners:
                break
            tol *= 2.0
    return np.asarray(best.exterior.coords)[:-1]


def _box_corners(height: int, width: int) -> np.ndarray:
    u = width * (np.arange(4) * 0.25 + 0.125)
    return np.stack([u, np.full(4, 0.25 * height), np.full(4, 0.75 * height)], axis=1)


# --------------------------------------------------------------------------------------------------------------
# entry point


@overload
def postprocess(
    boundary: np.ndarray,
    corner: np.ndarray,
    height: int,
    width: int,
    mode: Literal["manhattan", "general"] = "manhattan",
    min_corners: int = 4,
    max_corners: int = 20,
    nms_radius: int | None = None,
    peak_threshold: float = 0.05,
    camera_height: float = 1.0,
    return_info: Literal[False] = False,
) -> Layout2D: ...


@overload
def postprocess(
    boundary: np.ndarray,
    corner: np.ndarray,
    height: int,
    width: int,
    mode: Literal["manhattan", "general"] = "manhattan",
    min_corners: int = 4,
    max_corners: int = 20,
    nms_radius: int | None = None,
    peak_threshold: float = 0.05,
    camera_height: float = 1.0,
    *,
    return_info: Literal[True],
) -> tuple[Layout2D, dict[str, Any]]: ...


@overload
def postprocess(
    boundary: np.ndarray,
    corner: np.ndarray,
    height: int,
    width: int,
    mode: Literal["manhattan", "general"] = "manhattan",
    min_corners: int = 4,
    max_corners: int = 20,
    nms_radius: int | None = None,
    peak_threshold: float = 0.05,
    camera_height: float = 1.0,
    return_info: bool = False,
) -> Layout2D | tuple[Layout2D, dict[str, Any]]: ...


def postprocess(
    boundary: np.ndarray,
    corner: np.ndarray,
    height: int,
    width: int,
    mode: Literal["manhattan", "general"] = "manhattan",
    min_corners: int = 4,
    max_corners: int = 20,
    nms_radius: int | None = None,
    peak_threshold: float = 0.05,
    camera_height: float = 1.0,
    return_info: bool = False,
) -> Layout2D | tuple[Layout2D, dict[str, Any]]:
    """A 2D layout from a HorizonNet-style network output (see the module docstring for the algorithm).

    Args:
        boundary: ``(2, Wc)`` boundary latitudes (rad) at the column centres ``u_j = (j + 0.5) width / Wc``:
            row 0 the ceiling-wall boundary (``> 0``), row 1 the floor-wall boundary (``< 0``). Values on the
            wrong side of the horizon or beyond the poles are clamped.
        corner: ``(Wc,)`` corner probabilities (after the sigmoid).
        height, width: the size of the image the returned layout refers to (``width = 2 * height``).
        mode: ``"manhattan"`` (axis-aligned walls fitted to the floor boundary) or ``"general"``
            (corners straight from the peaks).
        min_corners, max_corners: bounds on the number of corner columns taken from ``corner``
            (``3 <= min_corners <= max_corners``).
        nms_radius: non-maximum suppression radius in columns of ``corner`` (see :func:`find_corner_peaks`).
        peak_threshold: corner probability a peak must exceed (unless fewer than ``min_corners`` do).
        camera_height: camera height above the floor (m); only scales ``info["ceiling_height"]``.
        return_info: also return a dict with ``method`` (``"manhattan"``, ``"general"``, ``"hull"`` or
            ``"box"``: the stage that produced the layout), ``requested`` (``mode``), ``fallbacks`` (list of
            ``"stage: reason"`` for every stage that was left), ``peaks`` (``(K,)`` corner columns of ``corner``),
            ``peak_u`` (``(K,)`` their sub-column ``u`` in pixels), ``yaw`` (Manhattan wall direction in the camera
            frame, rad in ``[0, pi/2)``, ``None`` otherwise), ``ceiling_height`` (m above the camera) and
            ``n_clamped`` (boundary values clamped).

    Returns:
        :class:`Layout2D` with corners ``(N, 3)`` ``(u, v_ceiling, v_floor)`` (pixels, wall order, starting at the
        smallest ``u``), no per-column boundaries; and ``info`` when ``return_info``.

    Raises:
        ValueError: malformed or non-finite arguments (the message starts with the argument's name).
    """
    b, corner_arr = _check_inputs(
        boundary, corner, height, width, mode, min_corners, max_corners, nms_radius, peak_threshold, camera_height
    )
    height, width = int(height), int(width)
    wc = b.shape[1]
    lo, hi = MIN_ELEVATION, math.pi / 2 - MIN_ELEVATION
    phi_c = np.clip(b[0], lo, hi)
    phi_f = np.clip(b[1], -hi, -lo)
    n_clamped = int((phi_c != b[0]).sum() + (phi_f != b[1]).sum())

    u_cols = (np.arange(wc) + 0.5) * width / wc
    theta = _theta(u_cols, width)
    r = 1.0 / np.tan(-phi_f)
    xy = np.stack([r * np.cos(theta), r * np.sin(theta)], axis=1)
    z_ceil = float(np.median(r * np.tan(phi_c)))

    peaks = find_corner_peaks(corner_arr, nms_radius, peak_threshold, min_corners, max_corners)
    peak_u = np.mod((peaks + 0.5 + subcolumn_offsets(corner_arr, peaks)) * width / wc, width)
    peak_u = np.where(peak_u >= width, 0.0, peak_u)
    order = np.argsort(peak_u, kind="stable")
    peaks, peak_u = peaks[order], peak_u[order]

    info: dict[str, Any] = {
        "method": None,
        "requested": mode,
        "fallbacks": [],
        "peaks": peaks,
        "peak_u": peak_u,
        "yaw": None,
        "ceiling_height": z_ceil * camera_height,
        "n_clamped": n_clamped,
    }

    def manhattan() -> np.ndarray:
        corners_xy, psi = _fit_manhattan(xy, peaks)
        info["yaw"] = psi
        return _corners_from_floor_xy(corners_xy, z_ceil, height, width)

    def general() -> np.ndarray:
        if len(peak_u) < 3:
            raise _FitError(f"general: {len(peak_u)} corner columns")
        v_c = latitude_to_row(_interp_wrap(phi_c, peak_u, width), height)
        v_f = latitude_to_row(_interp_wrap(phi_f, peak_u, width), height)
        return np.stack([peak_u, v_c, v_f], axis=1)

    def hull() -> np.ndarray:
        return _corners_from_floor_xy(_hull_corners(xy, max_corners), z_ceil, height, width)

    stages = [("manhattan", manhattan)] if mode == "manhattan" else []
    stages += [("general", general), ("hull", hull)]
    result = None
    for name, stage in stages:
        try:
            with np.errstate(all="ignore"):
                cand = stage()
            if name != "general":
                cand = _roll_to_smallest_u(cand)
            problem = layout_polygon_problem(cand, height, width)
            if problem is None:
                result = Layout2D(cand, height, width)
                info["method"] = name
                break
            info["fallbacks"].append(f"{name}: {problem}")
        except (_FitError, ValueError, GEOSException, np.linalg.LinAlgError) as exc:
            info["fallbacks"].append(f"{name}: {exc}")
    if result is None:
        result = Layout2D(_box_corners(height, width), height, width)
        info["method"] = "box"
    return (result, info) if return_info else result
