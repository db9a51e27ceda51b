"""Clean up messy 2D layouts from other tools before anything lifts them.

:func:`sanitize_layout` wraps, clamps, reorders and merges corners, drops slivers of wall, checks the result at
every working height and repairs what fails with :func:`star_layout`; it returns the layout (the same object
when nothing changed) and a JSON-able report. See docs/design.md, "Cleaning up 2D layouts from other tools".
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import torch

from layoutmvs.geometry import column_to_longitude, pixel_to_angles, row_to_latitude

from .elements import layout_elements
from .layout2d import Layout2D
from .lift import layout_to_room
from .room_layout import room_to_layout2d

__all__ = [
    "check_layout",
    "sanitize_layout",
    "star_layout",
    "MERGE_FRAC",
    "MIN_WALL_FRAC",
    "ROW_MARGIN",
    "CHECK_HEIGHTS",
    "LIFT_HEIGHTS",
]

#: Consecutive corners closer than this fraction of the width in ``u`` and floor row are merged (1.8 deg).
MERGE_FRAC = 0.005
#: Walls shorter (lifted, floor) than this fraction of the room size are dropped.
MIN_WALL_FRAC = 0.01
#: Rows are kept this fraction of the height away from the poles and the horizon (0.45 deg).
ROW_MARGIN = 0.0025
#: Heights at which the result must give layout elements (element maps above 128 rows cost 0.3 s each;
#: the pipeline adds its working height, tests/layout/test_sanitize.py checks 256 and 512).
CHECK_HEIGHTS = (32, 64, 128)
#: Heights at which the result must lift (cheap).
LIFT_HEIGHTS = (32, 64, 128, 256, 512)


def _wrap(d: np.ndarray | float, width: float) -> np.ndarray:
    """Differences of ``u`` wrapped into ``[-W/2, W/2)``."""
    return (np.asarray(d, dtype=np.float64) + width / 2.0) % width - width / 2.0


def _clamp_rows(c: np.ndarray, H: int) -> tuple[int, int]:
    """Swap / clamp rows in place (step 2); returns ``(swapped, clamped)`` counts."""
    m, half = ROW_MARGIN * H, H / 2.0
    swap = (c[:, 1] > half) & (c[:, 2] < half)
    c[swap, 1:] = c[swap, 2:0:-1]
    bad_c = np.flatnonzero(c[:, 1] > half + m)
    bad_f = np.flatnonzero(c[:, 2] < half - m)
    if bad_f.size or bad_c.size:
        i = int(bad_f[0] if bad_f.size else bad_c[0])
        raise ValueError(
            f"layout: corner {i}: expected ceiling row < H/2 = {half:g} < floor row, got v_ceiling = "
            f"{c[i, 1]:.3f}, v_floor = {c[i, 2]:.3f} px"
        )
    lo = np.array([m, half + m])
    hi = np.array([half - m, H - m])
    new = np.clip(c[:, 1:], lo, hi)
    clamped = int((new != c[:, 1:]).sum())
    c[:, 1:] = new
    return int(swap.sum()), clamped


def _floor_xy(c: np.ndarray, H: int, W: int) -> np.ndarray:
    """Floor corners ``(N, 2)`` at camera height 1 (the lifting of :mod:`layoutmvs.layout.lift`)."""
    theta = column_to_longitude(c[:, 0], W)
    r = 1.0 / np.tan(-row_to_latitude(c[:, 2], H))
    return np.stack([r * np.cos(theta), r * np.sin(theta)], axis=1)


class _Corners:
    """Working corners with the input indices each one stands for."""

    def __init__(self, c: np.ndarray, occ: np.ndarray, W: int) -> None:
        self.c, self.occ, self.W = c, occ, W
        self.groups: list[list[int]] = [[i] for i in range(len(c))]

    def __len__(self) -> int:
        return len(self.c)

    def take(self, idx: np.ndarray) -> None:
        self.c, self.occ = self.c[idx], self.occ[idx]
        self.groups = [self.groups[int(i)] for i in idx]

    def merge(self, i: int) -> None:
        """Merge corner ``i`` with corner ``i + 1`` (cyclic) into one at ``i``'s place in the order."""
        j = (i + 1) % len(self)
        a, b = self.c[i], self.c[j]
        if self.occ[i] != self.occ[j]:
            new = (b if self.occ[i] else a).copy()
        else:
            new = (a + b) / 2.0
            new[0] = (a[0] + _wrap(b[0] - a[0], self.W) / 2.0) % self.W
        self.c[i], self.occ[i] = new, self.occ[i] and self.occ[j]
        self.groups[i] = sorted(self.groups[i] + self.groups[j])
        keep = np.array([k for k in range(len(self)) if k != j])
        self.take(keep)

    def steps(self) -> np.ndarray:
        """Wrapped ``u`` step from each corner to the next ``(N,)``."""
        return _wrap(np.roll(self.c[:, 0], -1) - self.c[:, 0], self.W)


def _too_few(n: int, what: str) -> ValueError:
    return ValueError(f"layout: fewer than 3 distinct corners ({n}) after {what}")


def check_layout(layout: Layout2D, heights: tuple[int, ...]) -> None:
    """Raise ``ValueError`` unless ``layout`` lifts to a room at its size and at every working height."""
    where = f"{layout.height} x {layout.width}"
    try:
        layout_to_room(layout, 1.0)
        for h in LIFT_HEIGHTS:
            where = f"{h} x {2 * h}"
            layout_to_room(layout.resized(h), 1.0)
        for h in heights:
            where = f"{h} x {2 * h}"
            layout_elements(layout, int(h))
    except ValueError as e:
        raise ValueError(f"layout: cannot be lifted to a room at {where} ({e})") from None


def star_layout(layout: Layout2D, eps: float = 1e-6) -> Layout2D:
    """The star-shaped room through a layout's corners, as a 2D layout of the same size (step 7).

    Each corner's floor point is lifted at camera height 1; the points are joined in order of longitude
    (counter-clockwise seen from above), so every column's ray meets exactly one wall: the polygon is
    simple and holds the camera whatever the input's corner order, occlusion flags or self-intersections.
    Corners at the same longitude (the depth step of a non-convex room) keep the nearer one (what the
    camera sees). A gap of half a turn or more between neighbours (no wall can span it) is closed by
    extra corners every quarter turn at geometrically interpolated distances. The ceiling is the
    median over corners of ``r tan(phi_ceiling)`` as in :func:`~layoutmvs.layout.lift.layout_to_room`.

    Args:
        layout: a layout with at least 3 corners whose floor rows are below the horizon and ceiling rows
            above it.
        eps: angles (rad) closer than this are the same longitude.

    Returns:
        A :class:`~layoutmvs.layout.layout2d.Layout2D` of ``layout``'s size, no corner occluded.

    Raises:
        ValueError: fewer than 3 distinct longitudes, a floor corner not below the horizon or a ceiling
            not above the camera.
    """
    H, W = layout.height, layout.width
    c = torch.as_tensor(layout.corners, dtype=torch.float64)
    theta, phi_f = pixel_to_angles(c[:, [0, 2]], H, W)
    _, phi_c = pixel_to_angles(c[:, [0, 1]], H, W)
    if bool((phi_f >= -eps).any()):
        raise ValueError("layout: a floor corner is not below the horizon; it cannot be repaired")
    r = (1.0 / torch.tan(-phi_f)).numpy()
    ceiling = float(np.median(r * np.tan(phi_c.numpy())))
    if not ceiling > 0:
        raise ValueError(f"layout: the ceiling corners put the ceiling at z = {ceiling:.4g}, not above the camera")
    a = np.mod(theta.numpy(), 2.0 * math.pi)
    order = np.lexsort((r, a))  # by longitude, the nearer first at one longitude
    a, r = a[order], r[order]
    keep = np.concatenate([[True], np.diff(a) > eps])
    if a[-1] - a[0] > 2.0 * math.pi - eps:  # the last one is the first one's longitude across 0
        keep[-1] = False
    a, r = a[keep], r[keep]
    if len(a) < 3:
        raise _too_few(len(a), "joining the corners by longitude")
    angles: list[float] = []
    dists: list[float] = []
    for k in range(len(a)):
        a0, r0 = float(a[k]), float(r[k])
        a1, r1 = (float(a[k + 1]), float(r[k + 1])) if k + 1 < len(a) else (float(a[0]) + 2.0 * math.pi, float(r[0]))
        angles.append(a0)
        dists.append(r0)
        gap = a1 - a0
        if gap >= math.pi - 1e-3:
            m = math.ceil(gap / (0.5 * math.pi))
            for i in range(1, m):
                t = i / m
                angles.append(a0 + t * gap)
                dists.append(r0 ** (1.0 - t) * r1**t)
    ang, dist = np.asarray(angles), np.asarray(dists)
    poly = np.stack([dist * np.cos(ang), dist * np.sin(ang)], axis=1)
    lay = room_to_layout2d(poly, -1.0, ceiling, np.eye(4), H, W)
    return Layout2D(np.ascontiguousarray(lay.corners), H, W, np.zeros(lay.num_corners, dtype=bool))


def sanitize_layout(
    layout: Layout2D,
    merge_frac: float = MERGE_FRAC,
    min_wall_frac: float = MIN_WALL_FRAC,
    check_heights: tuple[int, ...] = CHECK_HEIGHTS,
    repair: bool = True,
) -> tuple[Layout2D, dict[str, Any]]:
    """A clean copy of ``layout`` and a report of what changed (see the module docstring).

    Args:
        layout: the 2D layout (any image size).
        merge_frac: consecutive corners closer than ``merge_frac * width`` pixels in ``u`` and in the floor
            row are merged.
        min_wall_frac: walls shorter than this fraction of the lifted room size are dropped.
        check_heights: the heights at which the result must give layout elements.
        repair: replace a layout that still fails the check by :func:`star_layout` (step 7).

    Returns:
        ``(layout, report)``: ``layout`` itself when nothing changed; ``report`` a JSON-able dict with
        ``merged_corners`` (groups of input corner indices), ``dropped_walls`` (input corner index
        pairs), ``reordered`` (bool), ``wrapped_u``, ``swapped_rows``, ``clamped_v`` (counts),
        ``changed`` (bool) and, only when step 7 ran, ``repaired``.

    Raises:
        ValueError: one line naming the problem (too few corners left, rows on the wrong side of the
            horizon, a result that still cannot be lifted).
    """
    H, W = layout.height, layout.width
    c = layout.corners.copy()
    u = np.mod(c[:, 0], W)
    u[u >= W] = 0.0
    wrapped = int((u != c[:, 0]).sum())
    c[:, 0] = u
    swapped, clamped = _clamp_rows(c, H)
    assert layout.occluded is not None  # Layout2D.__post_init__ sets it
    cs = _Corners(c, layout.occluded.copy(), W)
    # step 3: wall order
    n = len(cs)
    if cs.steps().sum() < 0:
        cs.take(np.arange(n)[::-1])
    if not cs.occ.any():
        cs.take(np.argsort(cs.c[:, 0], kind="stable"))
    cs.take(np.roll(np.arange(n), -int(np.argmin(cs.c[:, 0]))))
    reordered = cs.groups != [[i] for i in range(n)]
    # step 4: merge corners close in u, the closest pair first
    tol = float(merge_frac) * W
    while len(cs) >= 3:
        gap = np.maximum(np.abs(cs.steps()), np.abs(np.roll(cs.c[:, 2], -1) - cs.c[:, 2]))
        i = int(np.argmin(gap))
        if gap[i] >= tol:
            break
        cs.merge(i)
    merged = [g for g in cs.groups if len(g) > 1]
    if len(cs) < 3:
        raise _too_few(len(cs), f"merging corners closer than {merge_frac:.2%} of the width ({tol:.3g} px)")
    # step 5: walls too short in 3D
    dropped: list[list[int]] = []
    while len(cs) > 3:
        xy = _floor_xy(cs.c, H, W)
        x, y = xy[:, 0], xy[:, 1]
        size = math.sqrt(abs(0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))))
        length = np.linalg.norm(np.roll(xy, -1, axis=0) - xy, axis=1)
        i = int(np.argmin(length))
        if not length[i] < float(min_wall_frac) * size:
            break
        dropped.append([cs.groups[i][-1], cs.groups[(i + 1) % len(cs)][0]])
        cs.merge(i)
    if dropped:
        merged = [g for g in cs.groups if len(g) > 1]
    start = int(np.argmin(cs.c[:, 0]))
    if start:
        cs.take(np.roll(np.arange(len(cs)), -start))
        reordered = True
    changed = bool(wrapped or swapped or clamped or reordered or merged or dropped)
    report = {
        "merged_corners": merged,
        "dropped_walls": dropped,
        "reordered": bool(reordered),
        "wrapped_u": wrapped,
        "swapped_rows": swapped,
        "clamped_v": clamped,
        "changed": changed,
    }
    out = Layout2D(np.ascontiguousarray(cs.c), H, W, np.ascontiguousarray(cs.occ)) if changed else layout
    try:
        check_layout(out, tuple(check_heights))
    except ValueError as err:
        if not repair:
            raise
        return _repaired(out, report, str(err), merge_frac, min_wall_frac, tuple(check_heights))
    return out, report


def _repaired(
    layout: Layout2D,
    report: dict[str, Any],
    reason: str,
    merge_frac: float,
    min_wall_frac: float,
    check_heights: tuple[int, ...],
) -> tuple[Layout2D, dict[str, Any]]:
    """Step 7: the star layout of ``layout``, cleaned by steps 4-6; the report says so."""
    try:
        star = star_layout(layout)
        out, again = sanitize_layout(star, merge_frac, min_wall_frac, check_heights, repair=False)
    except ValueError as err:
        raise ValueError(f"{reason}; repairing it as the star-shaped room failed too ({err})") from None
    full = dict(report)
    full["changed"] = True
    full["repaired"] = {
        "method": "star",
        "reason": reason,
        "corners_before": int(layout.num_corners),
        "corners_after": int(out.num_corners),
        "merged_after": again["merged_corners"],
    }
    return out, full
