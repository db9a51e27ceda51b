"""The room solve's data and first estimate: views, their elements as members of world planes, the association.

The private helper of :mod:`layoutmvs.pipeline.room_solve` (steps 1 and 2 of its docstring; only it imports this
module): :class:`SolveView` is what the room solve needs of one view (:func:`solve_views` builds them from the
methods' estimates); :func:`associate` turns a group of views into world planes (one floor, one ceiling, the
walls clustered across views); :func:`first_estimate` gives each plane its first offset from the summed curves
and priors (:func:`prior_sigma`, :func:`floor_sigma`), associating the walls again where that put them.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .config import RoomSolveConfig

__all__ = [
    "LAYOUT_SPREAD",
    "SolveView",
    "Member",
    "WorldPlane",
    "FirstEstimate",
    "associate",
    "curve_local_min",
    "prior_sigma",
    "floor_sigma",
    "first_estimate",
    "solve_views",
]

#: The photometric method's own thresholds (``PhotometricConfig.min_contrast`` / ``min_pixels``), which
#: turn a curve's contrast and pixel support into its quality in ``[0, 1)``.
_CONTRAST, _PIXELS = 0.15, 20.0


@dataclass
class SolveView:
    """What the room solve needs of one view (camera-frame planes after the floor consensus).

    Attributes:
        id, room: the panorama's id and room (``None``: grouped by storey, as the consensus).
        T: ``(4, 4)`` gravity-aligned ``T_world_cam``.
        planes: ``(E, 4)`` camera-frame planes; ``measured``, ``confidence``: ``(E,)``.
        unit: ``(E,)`` element distances at camera height 1 (the 2D layout's shape).
        corners: ``(N, 2)`` camera-frame xy of the layout's corners at camera height 1, layout order.
        lon: ``(N,)`` longitudes (rad) of the corner columns; ``occluded``: ``(N,)`` bool.
        curves: ``{element: (distances (D,), cost (D,))}`` camera frame, lower is better.
        weight: ``(E,)`` pixel support of the curves (``None``: unknown, counted as ample).
        height_before: the view's own camera height before the floor consensus (``None``: unknown).
    """

    id: str
    room: str | None
    T: np.ndarray
    planes: np.ndarray
    measured: np.ndarray
    confidence: np.ndarray
    unit: np.ndarray
    corners: np.ndarray
    lon: np.ndarray
    occluded: np.ndarray
    curves: dict[int, tuple[np.ndarray, np.ndarray]] = field(default_factory=dict)
    weight: np.ndarray | None = None
    height_before: float | None = None  # the view's own camera height before the floor consensus
    plane_of: dict[int, int] = field(default_factory=dict)  # element -> world plane (set by associate)

    @property
    def cam_z(self) -> float:
        return float(self.T[2, 3])

    @property
    def has_evidence(self) -> bool:
        """Anything measured, or a curve with contrast."""
        if bool(np.any(self.measured)):
            return True
        return any(np.isfinite(c).all() and float(np.median(c) - np.min(c)) > 0 for _, c in self.curves.values())

    @classmethod
    def from_estimate(cls, pano_id: str, room: str | None, T: Any, layout: Any, estimate: Any) -> SolveView:
        """From a :class:`~layoutmvs.methods.base.ViewEstimate` and its 2D layout."""
        # lazy: keeps this module free of kornia, shapely, torch, tqdm until it is needed
        from layoutmvs.geometry import column_to_longitude
        from layoutmvs.layout.lift import layout_element_planes, layout_to_room

        unit = layout_element_planes(layout, 1.0)[:, 3]
        corners = layout_to_room(layout, 1.0).corners_xy
        lon = np.asarray(column_to_longitude(np.asarray(layout.corners[:, 0], dtype=np.float64), layout.width))
        curves = {
            int(k): (np.asarray(d, np.float64), np.asarray(c, np.float64))
            for k, (d, c) in estimate.evidence.get("curves", {}).items()
        }
        weight = estimate.evidence.get("weight")
        before = estimate.info.get("floor_consensus", {}).get("camera_height_before")
        return cls(
            str(pano_id),
            room,
            np.asarray(T, dtype=np.float64),
            np.array(estimate.planes, dtype=np.float64),
            np.array(estimate.measured, dtype=bool),
            np.array(estimate.confidence, dtype=np.float64),
            np.asarray(unit, dtype=np.float64),
            np.asarray(corners, dtype=np.float64),
            lon,
            np.asarray(layout.occluded, dtype=bool),
            curves,
            None if weight is None else np.asarray(weight, dtype=np.float64),
            None if before is None else float(before),
        )


@dataclass
class Member:
    """One view's element as a member of a world plane."""

    view: int
    element: int
    normal: np.ndarray  # (3,) world normal of the view's own element
    own_cam: float  # the view's distance after the consensus (m)
    prior_cam: float  # the 2D layout at the room's scale (m)
    unit: float  # the 2D layout's distance at camera height 1
    measured: bool
    confidence: float
    curve: tuple[np.ndarray, np.ndarray] | None = None  # (distances ascending, normalised cost: 0 min, 1 median)
    quality: float = 0.0  # the curve's weight (contrast x support)
    estimate_weight: float = 0.0  # a measured distance without a curve
    prior_weight: float = 1.0
    segment: np.ndarray | None = None  # (2, 2) world xy, walls
    sharpness: float | None = None  # set by the solve: normalised cost per m^2 at the curve's minimum
    curve_bin: float = 0.0  # the curve's spacing near its minimum (m)
    local_min: tuple[float, float] | None = None  # (distance, sharpness) near the plane's first offset

    sign: float = 1.0  # -1: the view sees the world plane from its back (an occluded wall of a non-convex room)

    def plane_shift(self, normal: np.ndarray, view: SolveView) -> float:
        """``n_w . t``: a world plane of offset ``d_w`` is at ``d_w - n_w . t`` in the view's camera frame."""
        return float(np.asarray(normal) @ view.T[:3, 3])

    def cam_distance(self, offset: Any, normal: np.ndarray, view: SolveView) -> Any:
        """The view's distance to the world plane ``normal . X = offset`` along its own element's normal."""
        return self.sign * (offset - self.plane_shift(normal, view))

    def world_offset(self, d_cam: float, normal: np.ndarray, view: SolveView) -> float:
        """The offset along ``normal`` of the world plane the view's element puts at distance ``d_cam``."""
        return self.sign * d_cam + self.plane_shift(normal, view)


@dataclass
class WorldPlane:
    """A plane of the room in the world frame (``normal . X = offset``) and the views' elements on it."""

    kind: str  # "floor", "ceiling" or "wall"
    normal: np.ndarray
    members: list[Member] = field(default_factory=list)
    start: float = 0.0  # the floor: its offset after the consensus (-z_floor)

    @property
    def is_floor(self) -> bool:
        return self.kind == "floor"


def _curve(view: SolveView, e: int) -> tuple[tuple[np.ndarray, np.ndarray] | None, float]:
    """The element's normalised curve and its quality, ``(None, 0)`` without a usable one."""
    if e not in view.curves:
        return None, 0.0
    d, c = view.curves[e]
    if d.shape != c.shape or d.size < 5 or not (np.isfinite(d).all() and np.isfinite(c).all()):
        return None, 0.0
    order = np.argsort(d)
    d, c = d[order], c[order]
    lo, med = float(np.min(c)), float(np.median(c))
    contrast = med - lo
    if not contrast > 1e-9 or not d[0] > 0:
        return None, 0.0
    mass = float(view.weight[e]) if view.weight is not None and e < len(view.weight) else 1e6
    if not (math.isfinite(mass) and mass > 0):
        return None, 0.0
    q = contrast / (contrast + _CONTRAST) * mass / (mass + _PIXELS)
    return (d, (c - lo) / contrast), q


def _members_of(
    views: Sequence[SolveView], i: int, cfg: RoomSolveConfig, where: dict[tuple[int, int], float] | None
) -> list[Member]:
    v = views[i]
    R, t = v.T[:3, :3], v.T[:3, 3]
    h = float(v.planes[1, 3])
    N = len(v.corners)
    out = []
    for e in range(len(v.planes)):
        n_w = R @ v.planes[e, :3]
        curve, q = _curve(v, e)
        own = float(v.planes[e, 3])
        m = Member(i, e, n_w, own, float(v.unit[e]) * h, float(v.unit[e]), bool(v.measured[e]), float(v.confidence[e]))
        if curve is not None:
            m.curve, m.quality = curve, q
        elif m.measured:
            m.estimate_weight = cfg.estimate_weight * max(m.confidence, 0.05)
        if e == 1:
            m.prior_weight = 0.0  # the floor's prior is the consensus
        elif e >= 2:
            k = e - 2
            if v.occluded[k] or v.occluded[(k + 1) % N]:
                m.prior_weight = 0.5
            at = own if where is None else where.get((i, e), own)
            seg = v.corners[[k, (k + 1) % N]] * h + v.planes[e, :2] * (at - m.prior_cam)  # where it is now
            m.segment = seg @ R[:2, :2].T + t[:2]
        out.append(m)
    return out


def _weight(m: Member) -> float:
    return m.quality + m.estimate_weight + 0.1 * m.prior_weight + 1e-6


class _Cluster:
    """A set of walls of different views on one world plane (normal, offset, stretch along it)."""

    def __init__(self, m: Member) -> None:
        self.members = [m]
        self.update()

    def update(self) -> None:
        w = np.array([_weight(m) for m in self.members])
        n = np.sum([wi * m.sign * m.normal for wi, m in zip(w, self.members, strict=True)], axis=0)
        n[2] = 0.0
        self.normal = n / max(float(np.linalg.norm(n)), 1e-12)
        mids = np.array([m.segment.mean(axis=0) @ self.normal[:2] for m in self.members])  # type: ignore[union-attr]
        order = np.argsort(mids)
        cum = np.cumsum(w[order])
        self.offset = float(mids[order][int(np.searchsorted(cum, 0.5 * cum[-1]))])
        t = np.concatenate([m.segment @ self.direction for m in self.members])
        self.extent = (float(t.min()), float(t.max()))
        self.views = {m.view for m in self.members}
        self.distance = float(np.median([m.own_cam for m in self.members]))

    @property
    def direction(self) -> np.ndarray:
        return np.array([-self.normal[1], self.normal[0]])

    def gap(self, other: _Cluster, cfg: RoomSolveConfig) -> float | None:
        """The offset gap (m) to ``other`` when the two may be one plane (else ``None``): no view in both,
        normals within ``angle_tol`` (or anti-parallel: a plane seen from its back), offsets within the
        tolerance, overlapping stretches."""
        if self.views & other.views:
            return None
        if abs(float(other.normal @ self.normal)) < math.cos(math.radians(cfg.angle_tol)):
            return None
        mids = np.array([m.segment.mean(axis=0) @ self.normal[:2] for m in other.members])  # type: ignore[union-attr]
        gap = abs(float(np.median(mids)) - self.offset)
        if gap > cfg.offset_tol + cfg.offset_rel * min(self.distance, other.distance):
            return None
        t = np.concatenate([m.segment @ self.direction for m in other.members])
        lo, hi = float(t.min()), float(t.max())
        overlap = min(hi, self.extent[1]) - max(lo, self.extent[0])
        shorter = min(hi - lo, self.extent[1] - self.extent[0])
        if shorter <= 1e-6 or overlap < cfg.min_overlap * shorter:
            return None
        return gap

    def absorb(self, other: _Cluster) -> None:
        flip = -1.0 if float(other.normal @ self.normal) < 0 else 1.0
        for m in other.members:
            m.sign *= flip
        self.members += other.members
        self.update()


def _agglomerate(walls: Sequence[Member], cfg: RoomSolveConfig) -> list[_Cluster]:
    """Merge the closest pair of clusters (smallest offset gap) while one may merge: the walls that agree
    best join first, so a wall cannot be taken by a parallel neighbour before its own plane has formed."""
    clusters: list[_Cluster | None] = [_Cluster(m) for m in sorted(walls, key=_key)]
    n = len(clusters)
    gaps = np.full((n, n), np.inf)

    def row(i: int) -> None:
        ci = clusters[i]
        for j in range(n):
            cj = clusters[j]
            g = None if j == i or ci is None or cj is None else ci.gap(cj, cfg)
            gaps[i, j] = gaps[j, i] = np.inf if g is None else g

    for i in range(n):
        row(i)
    while n and np.isfinite(gaps).any():
        i, j = divmod(int(np.argmin(gaps)), n)
        a, b = clusters[i], clusters[j]
        assert a is not None and b is not None
        if _weight_sum(b) > _weight_sum(a):  # the heavier cluster keeps its orientation
            i, j, a, b = j, i, b, a
        a.absorb(b)
        clusters[j] = None
        gaps[j, :] = gaps[:, j] = np.inf
        row(i)
    return [c for c in clusters if c is not None]


def _weight_sum(c: _Cluster) -> float:
    return float(sum(_weight(m) for m in c.members))


def associate(
    views: Sequence[SolveView],
    members: Sequence[int],
    cfg: RoomSolveConfig,
    where: dict[tuple[int, int], float] | None = None,
) -> list[WorldPlane]:
    """The world planes of one group: ``[floor, ceiling, walls...]``; sets each view's ``plane_of``.

    ``where``: camera-frame distances of ``(view, element)`` to associate the walls at (default: the
    views' own planes), e.g. a first solve's, so that a wall its 2D layout misplaced joins the others."""
    floor = WorldPlane("floor", np.array([0.0, 0.0, -1.0]))
    ceiling = WorldPlane("ceiling", np.array([0.0, 0.0, 1.0]))
    walls: list[Member] = []
    for i in members:
        ms = _members_of(views, i, cfg, where)
        views[i].plane_of = {0: 1, 1: 0}
        ceiling.members.append(ms[0])
        floor.members.append(ms[1])
        walls += ms[2:]
    floor.start = float(np.median([-(views[i].cam_z - views[i].planes[1, 3]) for i in members]))
    clusters = _agglomerate(walls, cfg)
    planes = [floor, ceiling]
    # deterministic order: by the first (view, element) of each cluster
    for cl in sorted(clusters, key=lambda cl: min((m.view, m.element) for m in cl.members)):
        pl = WorldPlane("wall", np.array([cl.normal[0], cl.normal[1], 0.0]), sorted(cl.members, key=_key))
        for m in pl.members:
            views[m.view].plane_of[m.element] = len(planes)
        planes.append(pl)
    return planes


def _key(m: Member) -> tuple[int, int]:
    return (m.view, m.element)


def curve_local_min(m: Member, d_cam: float, bins: int) -> tuple[float, float] | None:
    """``(distance, sharpness)`` of the member's curve's deepest local minimum within ``bins`` bins of
    ``d_cam`` (sub-bin parabola; sharpness: its second derivative, normalised cost per m^2, at most that
    of a minimum one bin wide), ``None`` when there is none below half the curve's median."""
    assert m.curve is not None
    d, c = m.curve
    D = len(d)
    j0 = int(np.clip(np.searchsorted(d, d_cam), 0, D - 1))
    if d_cam < d[0] or d_cam > d[-1]:
        return None
    best = None
    for j in range(max(1, j0 - bins), min(D - 1, j0 + bins + 1)):
        if c[j] <= c[j - 1] and c[j] <= c[j + 1] and c[j] < 0.5 and (best is None or c[j] < c[best]):
            best = j
    if best is None:
        return None
    j = best
    a, b, cc = c[j - 1], c[j], c[j + 1]
    step = 0.5 * float(d[j + 1] - d[j - 1])
    den = a - 2 * b + cc
    off = float(np.clip(0.5 * (a - cc) / den, -0.5, 0.5)) if den > 1e-12 else 0.0
    m.curve_bin = step
    sharp = min(max(float(den), 0.0), 2.0) / step**2
    return float(d[j] + off * step), sharp


_GRID = 257
LAYOUT_SPREAD = 2.0  # the views' layouts share their errors (one network, one room): their spread understates them


def _member_terms(m: Member, d_grid_cam: np.ndarray, cfg: RoomSolveConfig) -> np.ndarray:
    """The member's robust data cost (curve or estimate) on camera-frame distances ``d_grid_cam``."""
    out = np.zeros_like(d_grid_cam)
    if m.curve is not None and m.quality > 0:
        d, c = m.curve
        out += m.quality * np.interp(d_grid_cam, d, np.minimum(c, 1.0), left=1.0, right=1.0)
    elif m.estimate_weight > 0:
        z = (d_grid_cam - m.own_cam) / (cfg.estimate_sigma * max(m.own_cam, 1e-3))
        out += m.estimate_weight * np.minimum(z * z, 1.0)
    return out


def prior_sigma(views: Sequence[SolveView], planes: Sequence[WorldPlane], cfg: RoomSolveConfig) -> float:
    """The relative width of the 2D layouts' priors in this room, from how much they disagree.

    Every view puts a shared wall (and the ceiling) where its own 2D layout says at the room's scale; the
    spread of those positions across views (1.4826 x the median absolute deviation from each plane's
    median, relative to the camera's distance) is what a layout is worth here: nearly 0 for true
    layouts, a few per cent for a network's. Clipped to ``[prior_sigma_min, prior_sigma]``; a room
    without a plane that two views share gets ``prior_sigma``.
    """
    devs = []
    for pl in planes:
        ms = [m for m in pl.members if m.prior_weight > 0]
        if pl.is_floor or len({m.view for m in ms}) < 2:
            continue
        vals = np.array([m.world_offset(m.prior_cam, pl.normal, views[m.view]) for m in ms])
        dist = np.array([max(m.prior_cam, 0.1) for m in ms])
        med = float(np.median(vals))
        devs += list(np.abs(vals - med) / dist * (len(ms) / max(len(ms) - 1, 1)))
    if not devs:
        return cfg.prior_sigma
    return float(np.clip(LAYOUT_SPREAD * 1.4826 * float(np.median(devs)), cfg.prior_sigma_min, cfg.prior_sigma))


def floor_sigma(views: Sequence[SolveView], members: Sequence[int], cfg: RoomSolveConfig) -> float:
    """The relative width of the floor's pull to the consensus: how far the views' own camera heights were from
    it (1.4826 x their median absolute deviation, relative), clipped to ``[floor_sigma_min, floor_sigma]``;
    ``floor_sigma`` when no view says what it measured on its own."""
    devs = [
        abs(v.height_before - float(v.planes[1, 3])) / max(float(v.planes[1, 3]), 1e-3)
        for v in (views[i] for i in members)
        if v.height_before is not None
    ]
    if not devs:
        return cfg.floor_sigma
    return float(np.clip(1.4826 * float(np.median(devs)), cfg.floor_sigma_min, cfg.floor_sigma))


def _initial_offsets(
    views: Sequence[SolveView], planes: Sequence[WorldPlane], cfg: RoomSolveConfig, sigma: float, fsigma: float
) -> tuple[np.ndarray, list[list[Member]]]:
    """Step 2: each plane's offset from the summed curves and priors; the members that agree with it."""
    x0 = np.zeros(len(planes))
    used: list[list[Member]] = []
    for p, pl in enumerate(planes):
        offs = np.array([m.world_offset(m.own_cam, pl.normal, views[m.view]) for m in pl.members])
        dist = np.array([max(m.own_cam, 0.1) for m in pl.members])
        centre = float(np.median(offs))
        span = max(cfg.search_abs, cfg.search_rel * float(np.median(dist)))
        grid = np.linspace(centre - span, centre + span, _GRID)
        total = np.zeros_like(grid)
        for m in pl.members:
            d_cam = m.cam_distance(grid, pl.normal, views[m.view])
            total += _member_terms(m, d_cam, cfg)
            if m.prior_weight > 0 and not pl.is_floor:
                z = (d_cam - m.prior_cam) / (sigma * max(m.prior_cam, 1e-3))
                total += cfg.prior_weight * m.prior_weight * np.minimum(z * z, cfg.prior_cap)
        if pl.is_floor:
            z = (grid - pl.start) / (fsigma * float(np.median(dist)))
            total += cfg.floor_weight * z * z
        j = int(np.argmin(total))
        best = float(grid[j])
        if 0 < j < len(grid) - 1:
            a, b, c = total[j - 1], total[j], total[j + 1]
            den = a - 2 * b + c
            if den > 1e-12:
                best += float(np.clip(0.5 * (a - c) / den, -0.5, 0.5)) * float(grid[1] - grid[0])
        x0[p] = best
        agree = []
        for m in pl.members:
            d_cam = m.cam_distance(best, pl.normal, views[m.view])
            if m.curve is not None and m.quality > 0:
                lm = curve_local_min(m, d_cam, cfg.match_bins)
                m.local_min = lm  # the joint refinement's data term (at this offset: the plane's first one)
                if lm is not None:
                    agree.append(m)
            elif m.estimate_weight > 0 and abs(d_cam - m.own_cam) <= 2 * cfg.estimate_sigma * max(m.own_cam, 1e-3):
                agree.append(m)
        used.append(agree)
    return x0, used


@dataclass
class FirstEstimate:
    """A group's world planes and their first offsets (:func:`first_estimate`).

    Attributes:
        planes: ``[floor, ceiling, walls...]`` (:func:`associate`).
        offsets: ``(P,)`` each plane's first world offset (``normal . X = offset``).
        used: per plane, the members whose own evidence agrees with its offset (their curves' local minima
            near it are the members' ``local_min``).
        sigma: the relative width of the 2D layouts' priors (:func:`prior_sigma`).
        fsigma: the relative width of the floor's pull to the consensus (:func:`floor_sigma`).
    """

    planes: list[WorldPlane]
    offsets: np.ndarray
    used: list[list[Member]]
    sigma: float
    fsigma: float


def first_estimate(views: Sequence[SolveView], members: Sequence[int], cfg: RoomSolveConfig) -> FirstEstimate | None:
    """Steps 1 and 2 of the room solve for the group ``members``: the world planes (:func:`associate`) and each
    one's offset from the summed curves and priors, associated again where that put the walls
    (``association_passes``). ``None`` when no view of the group has evidence (nothing measured, no curve)."""
    if not any(views[i].has_evidence for i in members):
        return None
    planes = associate(views, members, cfg)
    sigma = prior_sigma(views, planes, cfg)
    fsigma = floor_sigma(views, members, cfg)
    x0, used = _initial_offsets(views, planes, cfg, sigma, fsigma)
    for _ in range(cfg.association_passes - 1):  # associate again where the first estimate put the walls
        where = {
            (m.view, m.element): float(m.cam_distance(x0[p], pl.normal, views[m.view]))
            for p, pl in enumerate(planes)
            for m in pl.members
        }
        planes = associate(views, members, cfg, where)
        x0, used = _initial_offsets(views, planes, cfg, sigma, fsigma)
    return FirstEstimate(planes, x0, used, sigma, fsigma)


def solve_views(meta: dict[int, tuple[str, str | None, np.ndarray, Any]], estimates: dict[int, Any]) -> list[SolveView]:
    """The :class:`SolveView` of every estimate (:meth:`SolveView.from_estimate`), in the order of
    ``sorted(estimates)``; ``meta``: per view index ``(id, room, T_world_cam, 2D layout)``."""
    return [SolveView.from_estimate(*meta[i], estimates[i]) for i in sorted(estimates)]
