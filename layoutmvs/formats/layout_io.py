"""2D layouts from other tools, read and written as :class:`~layoutmvs.layout.layout2d.Layout2D`.

HorizonNet's inference JSON (:func:`read_horizonnet_json`, :func:`write_horizonnet_json`) and its
``label_cor`` txt (:func:`read_label_cor`, :func:`write_label_cor`). The formats, the pixel convention
(``pixel_offset``), how corners are reordered on read, the optional ``occluded`` flags and the bounds
(:data:`~layoutmvs.formats.validate.MAX_CORNERS`, :data:`MAX_LABEL_COR_BYTES`, JSON through
:func:`~layoutmvs.io.jsonfile.read_json_file`) are docs/design.md's, section "2D layout (image space)".
Each failure is a ``ValueError`` naming the file; writes are atomic.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, Literal, cast

import numpy as np

from layoutmvs.formats.validate import MAX_CORNERS, check_corner_count
from layoutmvs.io.atomic import atomic_write
from layoutmvs.io.jsonfile import read_json_file
from layoutmvs.layout.layout2d import Layout2D

__all__ = [
    "read_horizonnet_json",
    "write_horizonnet_json",
    "read_label_cor",
    "write_label_cor",
    "layout_from_corner_pairs",
]

Trust = Literal["both", "floor"]

#: Tolerance (pixels) for a ceiling/floor pair sharing ``u`` and for mirrored-ceiling detection.
PAIR_TOL_PX = 1.0
#: The largest ``label_cor`` text file read (bytes; 256 corners take about 15 kB).
MAX_LABEL_COR_BYTES = 1 << 20


def _wrap_diff(d: np.ndarray, width: float) -> np.ndarray:
    """Wrap column differences into ``[-W/2, W/2)``."""
    return cast(np.ndarray, (d + width / 2.0) % width - width / 2.0)


def layout_from_corner_pairs(
    points: np.ndarray,
    height: int,
    width: int,
    *,
    trust: Trust = "both",
    source: str = "layout",
    occluded: np.ndarray | Sequence[bool] | None = None,
) -> tuple[Layout2D, dict[str, Any]]:
    """Build a :class:`Layout2D` from alternating ceiling/floor corner pixels.

    Args:
        points: ``(2N, 2)`` pixel ``(u, v)`` in the project's convention,
            ``points[2i]`` the ceiling corner and ``points[2i + 1]`` the floor
            corner of wall corner ``i``, in wall order (either direction).
        height, width: image size (``width == 2 * height``).
        trust: ``"both"`` (the corner's ``u`` is the mean of the pair's) or
            ``"floor"`` (the floor corner's ``u`` is used, and the returned
            info says the floor is the reliable part; nothing is re-derived).
        source: the name used in error messages (a file name).
        occluded: optional ``(N,)`` bool per corner, in the order of ``points``;
            reordered with the corners.

    Returns:
        The layout (corners reordered as described in the module docstring)
        and an info dict with ``"trust"`` and ``"mirrored_ceiling"`` (true when
        ``v_ceil = H - v_floor`` within 1 px for every corner).

    Raises:
        ValueError: naming ``source`` and the problem (odd count, < 3 or more than
            :data:`~layoutmvs.formats.validate.MAX_CORNERS` corners, NaN, ``v`` outside ``[0, H]``,
            a pair not sharing ``u``, ceiling not above floor, or a corner on the wrong side of
            the horizon).
    """
    if trust not in ("both", "floor"):
        raise ValueError(f"{source}: trust must be 'both' or 'floor', got {trust!r}")
    height, width = int(height), int(width)
    if height <= 0 or width != 2 * height:
        raise ValueError(f"{source}: image size must be 2:1, got height={height}, width={width}")
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 2:
        raise ValueError(f"{source}: expected a list of (u, v) pairs, got an array of shape {pts.shape}")
    if len(pts) % 2:
        raise ValueError(f"{source}: odd number of points ({len(pts)}); corners must come as ceiling/floor pairs")
    n = len(pts) // 2
    if n < 3:
        raise ValueError(f"{source}: {n} corner(s); a layout needs at least 3 (6 points)")
    check_corner_count(n, source)
    if not np.isfinite(pts).all():
        bad = int(np.flatnonzero(~np.isfinite(pts).all(axis=1))[0])
        raise ValueError(f"{source}: point {bad} is NaN or infinite")
    v = pts[:, 1]
    out = np.flatnonzero((v < 0.0) | (v > height))
    if len(out):
        i = int(out[0])
        raise ValueError(f"{source}: point {i} has v = {v[i]:.3f} px, outside [0, {height}]")
    ceil, floor = pts[0::2], pts[1::2]
    du = _wrap_diff(ceil[:, 0] - floor[:, 0], width)
    bad_pair = np.flatnonzero(np.abs(du) > PAIR_TOL_PX)
    if len(bad_pair):
        i = int(bad_pair[0])
        raise ValueError(
            f"{source}: corner {i}: ceiling u = {ceil[i, 0]:.3f} and floor u = {floor[i, 0]:.3f} px "
            f"differ by more than {PAIR_TOL_PX} px (points must be ceiling/floor pairs that share u)"
        )
    not_above = np.flatnonzero(ceil[:, 1] >= floor[:, 1])
    if len(not_above):
        i = int(not_above[0])
        raise ValueError(
            f"{source}: corner {i}: ceiling v = {ceil[i, 1]:.3f} px is not above floor v = "
            f"{floor[i, 1]:.3f} px (expected ceiling first, then floor, in each pair)"
        )
    half = height / 2.0
    wrong = np.flatnonzero((ceil[:, 1] >= half) | (floor[:, 1] <= half))
    if len(wrong):
        i = int(wrong[0])
        raise ValueError(
            f"{source}: corner {i}: expected ceiling v < H/2 = {half} (the horizon) < floor v, got "
            f"v_ceil = {ceil[i, 1]:.3f}, v_floor = {floor[i, 1]:.3f} px"
        )
    u = floor[:, 0] if trust == "floor" else floor[:, 0] + du / 2.0
    u = np.mod(u, width)
    u[u >= width] = 0.0  # np.mod can round up to exactly ``width``
    corners = np.stack([u, ceil[:, 1], floor[:, 1]], axis=1)
    occ = np.zeros(n, dtype=bool) if occluded is None else np.asarray(occluded, dtype=bool).reshape(-1)
    if occ.shape != (n,):
        raise ValueError(f"{source}: 'occluded' must have one flag per corner ({n}), got {occ.size}")
    # Direction: the wrapped steps around the loop add up to +W when u increases, -W otherwise.
    steps = _wrap_diff(np.roll(u, -1) - u, width)
    if steps.sum() < 0:
        corners, occ = corners[::-1], occ[::-1]
    start = int(np.argmin(corners[:, 0]))
    corners, occ = np.roll(corners, -start, axis=0), np.roll(occ, -start)
    mirrored = bool(np.all(np.abs(ceil[:, 1] - (height - floor[:, 1])) <= PAIR_TOL_PX))
    layout = Layout2D(np.ascontiguousarray(corners), height, width, occluded=np.ascontiguousarray(occ))
    return layout, {"trust": trust, "mirrored_ceiling": mirrored}


def _finite_number(x: object, source: str, key: str) -> float:
    if isinstance(x, bool) or not isinstance(x, int | float) or not math.isfinite(float(x)):
        raise ValueError(f"{source}: {key} must be a finite number, got {x!r}")
    return float(x)


def read_horizonnet_json(
    path_or_dict: str | os.PathLike[str] | Mapping[str, Any],
    height: int,
    width: int,
    *,
    trust: Trust = "both",
    pixel_offset: float = 0.0,
    source: str | None = None,
) -> tuple[Layout2D, dict[str, Any]]:
    """Read a HorizonNet inference JSON (see the module docstring).

    Args:
        path_or_dict: a file path, or the already-parsed JSON object.
        height, width: size (pixels) of the panorama the layout refers to;
            ``u_px = u * width + pixel_offset``, ``v_px = v * height + pixel_offset``.
        trust: ``"both"`` or ``"floor"`` (floor corners are the reliable part;
            nothing is re-derived, the returned dict records it).
        pixel_offset: added to file pixel coordinates (0.5 for HorizonNet's
            integer-centred pixels; 0 is docs/design.md's convention).
        source: name used in error messages (default: the path, or ``"layout JSON"``).

    Returns:
        ``(layout, info)``: the :class:`Layout2D` (corners ``(N, 3)`` in pixels,
        wall order starting at the smallest ``u``) and a dict with ``"trust"``,
        ``"mirrored_ceiling"`` (bool) and ``"z0"`` / ``"z1"`` (HorizonNet's
        ceiling and floor z, arbitrary units) when the file has them.

    Raises:
        ValueError: naming the file and what is wrong.
    """
    if isinstance(path_or_dict, Mapping):
        data: Any = path_or_dict
        name = source or "layout JSON"
    else:
        name = source or str(path_or_dict)
        try:  # bounded size and depth, finite numbers only (no RecursionError, no NaN)
            data = read_json_file(path_or_dict, "layout JSON")
        except FileNotFoundError:
            raise ValueError(f"{name}: file not found") from None
        except ValueError as e:
            raise ValueError(str(e).replace(str(path_or_dict), name, 1)) from None
    if not isinstance(data, Mapping):
        raise ValueError(f"{name}: expected a JSON object with a 'uv' list, got {type(data).__name__}")
    if "uv" not in data:
        raise ValueError(f"{name}: missing key 'uv'")
    uv = data["uv"]
    if isinstance(uv, list) and len(uv) > 2 * MAX_CORNERS + 1:  # before looking at each point
        raise ValueError(
            f"{name}: uv: {len(uv)} points ({len(uv) // 2} corners), more than the {MAX_CORNERS} corners "
            f"a layout may have"
        )
    if not isinstance(uv, list) or not all(
        isinstance(p, list | tuple)
        and len(p) == 2
        and all(isinstance(c, int | float) and not isinstance(c, bool) for c in p)
        for p in uv
    ):
        raise ValueError(f"{name}: 'uv' must be a list of [u, v] number pairs")
    arr = np.asarray(uv, dtype=np.float64).reshape(-1, 2)
    bad = np.flatnonzero(~np.isfinite(arr).all(axis=1) | (arr < 0).any(axis=1) | (arr > 1).any(axis=1))
    if bad.size:  # the file's own units: normalised coordinates in [0, 1]
        i = int(bad[0])
        raise ValueError(
            f"{name}: uv[{i}] = [{arr[i, 0]:.6g}, {arr[i, 1]:.6g}] is outside [0, 1] "
            "(HorizonNet's u and v are normalised by the image width and height)"
        )
    pts = np.empty_like(arr)
    pts[:, 0] = arr[:, 0] * width + pixel_offset
    pts[:, 1] = arr[:, 1] * height + pixel_offset
    occluded = data.get("occluded")
    if occluded is not None and not (
        isinstance(occluded, list) and len(occluded) <= MAX_CORNERS and all(isinstance(o, bool) for o in occluded)
    ):
        raise ValueError(f"{name}: 'occluded' must be a list of true/false, one per corner")
    layout, info = layout_from_corner_pairs(pts, height, width, trust=trust, source=name, occluded=occluded)
    for key in ("z0", "z1"):
        if key in data and data[key] is not None:
            info[key] = _finite_number(data[key], name, key)
    return layout, info


def _layout_pairs(layout: Layout2D, pixel_offset: float) -> np.ndarray:
    """``(2N, 2)`` file-pixel ``(u, v)``, ceiling then floor per corner, in the layout's order."""
    c = layout.corners
    u = np.mod(c[:, 0] - pixel_offset, layout.width)
    pts = np.empty((2 * len(c), 2), dtype=np.float64)
    pts[0::2, 0] = u
    pts[1::2, 0] = u
    pts[0::2, 1] = c[:, 1] - pixel_offset
    pts[1::2, 1] = c[:, 2] - pixel_offset
    return pts


def write_horizonnet_json(
    layout: Layout2D,
    path: str | os.PathLike[str],
    z0: float | None = None,
    z1: float | None = None,
    *,
    pixel_offset: float = 0.0,
) -> Path:
    """Write ``layout`` as a HorizonNet inference JSON (atomically).

    Args:
        layout: the layout; its corners ``(N, 3)`` pixels are written in their
            order as ``2N`` normalised ``[u, v]`` (ceiling, then floor).
        path: the output file.
        z0, z1: optional ceiling / floor z (HorizonNet's arbitrary units),
            written when given.
        pixel_offset: subtracted from the pixels before normalising (see
            :func:`read_horizonnet_json`).

    Returns:
        The path written. Keys are written in HorizonNet's order (``z0``,
        ``z1``, ``uv``, then ``occluded`` when some corner is occluded) with
        full float precision, so a round trip reproduces the corners to ~1e-12 px.
    """
    pts = _layout_pairs(layout, pixel_offset)
    out: dict[str, Any] = {}
    if z0 is not None:
        out["z0"] = _finite_number(z0, str(path), "z0")
    if z1 is not None:
        out["z1"] = _finite_number(z1, str(path), "z1")
    out["uv"] = [[float(u) / layout.width, float(v) / layout.height] for u, v in pts]
    assert layout.occluded is not None  # Layout2D.__post_init__ sets it
    if layout.occluded.any():  # this project's extension; HorizonNet ignores it
        out["occluded"] = [bool(o) for o in layout.occluded]
    path = Path(path)
    atomic_write(path, json.dumps(out, allow_nan=False) + "\n")
    return path


def read_label_cor(
    path: str | os.PathLike[str],
    height: int,
    width: int,
    *,
    trust: Trust = "both",
    pixel_offset: float = 0.0,
) -> Layout2D:
    """Read a HorizonNet/LayoutNet ``label_cor`` txt file (see the module docstring).

    Args:
        path: the file: one ``x y`` pixel pair per line (integers or floats;
            extra columns are ignored, blank lines skipped), ceiling first.
        height, width: the panorama size in pixels.
        trust: as in :func:`read_horizonnet_json`.
        pixel_offset: added to the file's pixels (0.5 for HorizonNet's
            integer-centred pixels).

    Returns:
        The :class:`Layout2D` (corners ``(N, 3)`` pixels, wall order starting at the smallest ``u``).

    Raises:
        ValueError: naming the file (and line) and what is wrong.
    """
    name = str(path)
    try:
        size = os.path.getsize(path)
        if size > MAX_LABEL_COR_BYTES:
            raise ValueError(f"{name}: {size} bytes, more than the {MAX_LABEL_COR_BYTES} a label_cor file may have")
        with open(path, encoding="utf-8") as f:
            lines = f.read().splitlines()
    except FileNotFoundError:
        raise ValueError(f"{name}: file not found") from None
    except UnicodeDecodeError as e:
        raise ValueError(f"{name}: not a text file ({e})") from None
    rows: list[tuple[float, float]] = []
    for lineno, line in enumerate(lines, start=1):
        fields = line.split()
        if not fields:
            continue
        if len(fields) < 2:
            raise ValueError(f"{name}: line {lineno}: expected 'x y', got {line.strip()!r}")
        try:
            x, y = float(fields[0]), float(fields[1])
        except ValueError:
            raise ValueError(f"{name}: line {lineno}: expected two numbers, got {line.strip()!r}") from None
        rows.append((x + pixel_offset, y + pixel_offset))
    pts = np.asarray(rows, dtype=np.float64).reshape(-1, 2)
    layout, _ = layout_from_corner_pairs(pts, height, width, trust=trust, source=name)
    return layout


def write_label_cor(
    layout: Layout2D,
    path: str | os.PathLike[str],
    *,
    pixel_offset: float = 0.0,
    decimals: int = 6,
) -> Path:
    """Write ``layout`` as a ``label_cor`` txt file (atomically).

    Args:
        layout: the layout; each corner gives two lines, ceiling then floor.
        path: the output file.
        pixel_offset: subtracted from the pixels (see :func:`read_label_cor`).
        decimals: decimals per number (6: round trip to 1e-6 px; 0: integers
            as in the original LayoutNet labels, round trip to 0.5 px).

    Returns:
        The path written.
    """
    if int(decimals) < 0:
        raise ValueError(f"decimals must be >= 0, got {decimals}")
    pts = _layout_pairs(layout, pixel_offset)
    if decimals == 0:
        pts = np.rint(pts)
        pts[:, 0] = np.mod(pts[:, 0], layout.width)
    text = "".join(f"{u:.{int(decimals)}f} {v:.{int(decimals)}f}\n" for u, v in pts)
    path = Path(path)
    atomic_write(path, text)
    return path
