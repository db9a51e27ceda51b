"""One room, one set of planes: every view's walls measured once from every view that sees them.

After the floor consensus (:mod:`layoutmvs.pipeline.consensus`) the views of a room share a floor, but
each still keeps the walls its own 2D layout put there. The room solve turns the views' elements into
the room's planes and measures every view against them (docs/design.md, "Planes": a world plane
``(n_w, d_w)`` is ``(R^T n_w, d_w - n_w . t)`` in the camera frame of a view ``(R, t)``):

1. **Association** (:mod:`layoutmvs.pipeline.room_walls`). Per group of views (the consensus's groups,
   :func:`~layoutmvs.pipeline.consensus.group_views`): one floor, one ceiling, and the walls clustered
   greedily, heaviest first: two views' walls are one world wall when their world normals agree within
   ``angle_tol``, their offsets within ``offset_tol`` (plus ``offset_rel`` of the camera's distance) and
   their stretches along the wall overlap by ``min_overlap`` of the shorter one; a view gives a world wall
   at most one element.
2. **One offset per wall from every view** (:func:`_initial_offsets`). On a grid of world offsets around
   the members' own estimates, each member's photometric cost curve (camera-frame distances, re-indexed by
   ``d_cam = d_w - n_w . t``), normalised per view (0 at its minimum, 1 at its median) and truncated at 1,
   is summed with its quality (contrast and pixel support); each member's 2D layout at the room's scale
   (the **prior**) adds a quadratic truncated at ``prior_cap``, of weight ``prior_weight`` and of a
   relative width that is how much the room's views' layouts disagree on the walls they share
   (:func:`prior_sigma`: nearly 0 for true layouts, a few per cent for a network's); a method without
   curves (``learned``, ``mvsnet-pf``) adds a truncated quadratic around its measured distance, weighted
   by its confidence. The minimum is the wall's first offset; the members whose own evidence agrees with
   it are its views. The walls are then associated again where this put them (``association_passes``).
3. **Joint refinement** (:class:`_Problem`). A robust least squares (``scipy.optimize.least_squares``,
   loss ``loss``) over the offsets of floor, ceiling and walls: each used curve as a quadratic around its
   local minimum (weight: quality x the curve's sharpness, its second derivative in normalised cost per
   m^2), each measured estimate without a curve as a quadratic of relative width ``estimate_sigma``, the
   priors (which tie every wall to the floor through the layout's shape), a soft pull of the floor to the
   consensus (:func:`floor_sigma`: as wide as the views' own camera heights were spread around it), and
   **corners**: the intersection of two adjacent world walls must lie in the direction of the view's
   corner column (within a width that, like the priors', is how much the corner columns disagree with the
   first estimate's walls), so the views that see a corner triangulate it and adjacent walls meet where
   every view agrees. Optionally (``refine_poses``) each view's yaw and horizontal position are refined
   too, with the walls' directions (the first view of the room fixes the frame).
4. **Every view measured against the room's planes.** Each element takes its world plane in the view's
   camera frame (normal and distance), so records, range maps, evaluation and fusion see the shared
   walls. A group without evidence (no curve, nothing measured: ``mono``) is left as it is.

:func:`room_solve_for_estimates` runs it on the methods' estimates (in place) and returns the
``summary.json`` block ``"room_solve"``; each estimate's ``info["room_solve"]`` holds its elements'
``prior_distance``, ``measured_distance``, ``views_used``, ``sharpness`` and ``moved``.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Sequence
from typing import Any, cast

import numpy as np

from .config import RoomSolveConfig
from .consensus import group_views
from .room_output import RECORD_ELEMENT_FIELDS, add_record_fields, solved_layout_range
from .room_walls import Member, SolvedView, SolveView, WorldPlane, associate, curve_local_min, solve_view

__all__ = [
    "SolveView",
    "prior_sigma",
    "floor_sigma",
    "room_solve",
    "room_solve_for_estimates",
    "apply_room_solve",
    "add_record_fields",
    "solved_layout_range",
    "RECORD_ELEMENT_FIELDS",
]

_GRID = 257
_SPREAD = 2.0  # the views' layouts share their errors (one network, one room): their spread understates them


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
    return float(np.clip(_SPREAD * 1.4826 * float(np.median(devs)), cfg.prior_sigma_min, cfg.prior_sigma))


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
                if lm is not None:
                    agree.append(m)
            elif m.estimate_weight > 0 and abs(d_cam - m.own_cam) <= 2 * cfg.estimate_sigma * max(m.own_cam, 1e-3):
                agree.append(m)
        used.append(agree)
    return x0, used


class _Problem:
    """The joint least squares of one group (step 3): offsets, optionally poses (yaw, x, y per view).

    Every term is vectorised over index arrays (one numpy expression per kind), so a 12-view room costs
    milliseconds per evaluation.
    """

    def __init__(
        self,
        views: Sequence[SolveView],
        members: Sequence[int],
        planes: Sequence[WorldPlane],
        x0: np.ndarray,
        used: Sequence[Sequence[Member]],
        cfg: RoomSolveConfig,
        sigma: float,
        fsigma: float,
    ) -> None:
        self.views, self.planes, self.cfg = views, planes, cfg
        self.members = list(members)
        loc = {i: k for k, i in enumerate(self.members)}
        self.loc = loc
        self.P = len(planes)
        self.N = np.stack([pl.normal for pl in planes])
        self.R0 = np.stack([views[i].T[:3, :3] for i in self.members])
        self.t0 = np.stack([views[i].T[:3, 3] for i in self.members])
        self.floor = next(p for p, pl in enumerate(planes) if pl.is_floor)
        self.floor0 = float(planes[self.floor].start)
        self.pose_views = self.members[1:] if cfg.refine_poses else []
        self.pose_loc = np.array([loc[i] for i in self.pose_views], dtype=np.int64)
        # with refine_poses, the walls' directions are unknowns too (the views' yaws move them)
        self.wall_idx = np.array([p for p, pl in enumerate(planes) if pl.kind == "wall"] if cfg.refine_poses else [])
        self.wall_idx = self.wall_idx.astype(np.int64)
        angles = np.arctan2(self.N[self.wall_idx, 1], self.N[self.wall_idx, 0])
        self.x0 = np.concatenate([x0, np.zeros(3 * len(self.pose_views)), angles])
        data: list[tuple[int, int, float, float, float]] = []  # plane, view (local), sign, target (m), sqrt weight
        for p, pl in enumerate(planes):
            for m in used[p]:
                d_cam = m.cam_distance(x0[p], pl.normal, views[m.view])
                if m.curve is not None and m.quality > 0:
                    lm = curve_local_min(m, d_cam, cfg.match_bins)
                    if lm is None:
                        continue
                    target, sharp = lm
                    m.sharpness = sharp
                    if m.measured and m.curve_bin > 0 and abs(m.own_cam - target) <= 1.5 * m.curve_bin:
                        target = m.own_cam  # the method's fine pass is more precise than its coarse curve
                    data.append((p, loc[m.view], m.sign, target, math.sqrt(max(m.quality * sharp / 2.0, 0.0))))
                elif m.estimate_weight > 0:
                    sw = math.sqrt(m.estimate_weight) / (cfg.estimate_sigma * max(m.own_cam, 1e-3))
                    data.append((p, loc[m.view], m.sign, m.own_cam, sw))
        self.data = _columns(data, 5)
        priors = [
            (
                p,
                loc[m.view],
                m.sign,
                m.unit,
                math.sqrt(cfg.prior_weight * m.prior_weight) / (sigma * max(m.prior_cam, 1e-3)),
            )
            for p, pl in enumerate(planes)
            for m in pl.members
            if m.prior_weight > 0 and not pl.is_floor
        ]
        self.priors = _columns(priors, 5)
        h = float(np.median([views[i].planes[1, 3] for i in self.members]))
        self.floor_w = math.sqrt(cfg.floor_weight) / (fsigma * max(h, 1e-3))
        self.corners = _columns(self._corner_list(), 5)
        self.corner_sigma = self._corner_sigma(x0)
        normals = [
            (loc[i], p, *(m.sign * views[i].planes[m.element, :3]))
            for p, pl in enumerate(planes)
            if pl.kind == "wall" and cfg.refine_poses
            for m in pl.members
            for i in [m.view]
        ]
        self.normals = _columns(normals, 5)

    def _corner_list(self) -> list[tuple[int, int, int, float, float]]:
        """``(view (local), plane a, plane b, corner longitude, sqrt weight (per sigma))`` of every corner between
        two world walls."""
        out: list[tuple[int, int, int, float, float]] = []
        if self.cfg.corner_weight <= 0:
            return out
        w0 = math.sqrt(self.cfg.corner_weight)
        for i in self.members:
            v = self.views[i]
            N = len(v.lon)
            for k in range(N):
                a, b = v.plane_of.get(2 + (k - 1) % N), v.plane_of.get(2 + k)
                if a is None or b is None or a == b:
                    continue
                na, nb = self.planes[a].normal[:2], self.planes[b].normal[:2]
                if abs(na[0] * nb[1] - na[1] * nb[0]) < 0.2:  # near-parallel walls: no corner to see
                    continue
                out.append((self.loc[i], a, b, float(v.lon[k]), w0 * (0.5 if v.occluded[k] else 1.0)))
        return out

    def _corner_sigma(self, x0: np.ndarray) -> float:
        """The corners' width (rad): the spread of their bearing residuals at the first estimate (the views'
        corner columns agree with the walls for true layouts, not for a network's), clipped to
        ``[corner_sigma_min_deg, corner_sigma_deg]``."""
        lo, hi = math.radians(self.cfg.corner_sigma_min_deg), math.radians(self.cfg.corner_sigma_deg)
        if not len(self.corners[0]):
            return hi
        ang = self._corner_angles(self.x0, *self.poses(self.x0))
        return float(np.clip(_SPREAD * 1.4826 * float(np.median(np.abs(ang))), lo, hi))

    def _corner_angles(self, x: np.ndarray, R: np.ndarray, t: np.ndarray) -> np.ndarray:
        """Wrapped angle (rad) between each corner's column and the bearing of its two walls' intersection."""
        v, a, b, lon, _ = self.corners
        v, a, b = v.astype(np.int64), a.astype(np.int64), b.astype(np.int64)
        N = self.normals_at(x)
        na, nb = N[a, :2], N[b, :2]
        det = na[:, 0] * nb[:, 1] - na[:, 1] * nb[:, 0]
        X = np.stack([x[a] * nb[:, 1] - x[b] * na[:, 1], na[:, 0] * x[b] - nb[:, 0] * x[a]], 1) / det[:, None]
        q = np.einsum("kji,kj->ki", R[v, :2, :2], X - t[v, :2])  # R^T (X - t): the camera frame
        ang = np.arctan2(q[:, 1], q[:, 0]) - lon
        return cast(np.ndarray, np.arctan2(np.sin(ang), np.cos(ang)))

    def normals_at(self, x: np.ndarray) -> np.ndarray:
        """``(P, 3)`` world normals of the planes at ``x`` (the walls' directions are unknowns with refine_poses)."""
        if not len(self.wall_idx):
            return self.N
        N = self.N.copy()
        theta = x[self.P + 3 * len(self.pose_views) :]
        N[self.wall_idx, 0], N[self.wall_idx, 1] = np.cos(theta), np.sin(theta)
        return N

    def poses(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(R (V, 3, 3), t (V, 3))`` of the group's views at ``x``."""
        if not self.pose_views:
            return self.R0, self.t0
        R, t = self.R0.copy(), self.t0.copy()
        d = x[self.P : self.P + 3 * len(self.pose_views)].reshape(-1, 3)
        c, s = np.cos(d[:, 0]), np.sin(d[:, 0])
        Rz = np.zeros((len(d), 3, 3))
        Rz[:, 0, 0], Rz[:, 0, 1], Rz[:, 1, 0], Rz[:, 1, 1], Rz[:, 2, 2] = c, -s, s, c, 1.0
        R[self.pose_loc] = Rz @ self.R0[self.pose_loc]
        t[self.pose_loc, :2] += d[:, 1:]
        return R, t

    def pose(self, x: np.ndarray, i: int) -> tuple[np.ndarray, np.ndarray]:
        R, t = self.poses(x)
        return R[self.loc[i]], t[self.loc[i]]

    def residuals(self, x: np.ndarray) -> np.ndarray:
        R, t = self.poses(x)
        N = self.normals_at(x)
        dF = x[self.floor]
        parts = []
        p, v, sign, target, sw = self.data
        if len(p):
            p, v = p.astype(np.int64), v.astype(np.int64)
            parts.append(sw * (sign * (x[p] - np.einsum("ij,ij->i", N[p], t[v])) - target))
        p, v, sign, unit, sw = self.priors
        if len(p):
            p, v = p.astype(np.int64), v.astype(np.int64)
            h = t[v, 2] + dF  # the view's camera height at the floor offset dF = -z_floor
            parts.append(sw * (sign * (x[p] - np.einsum("ij,ij->i", N[p], t[v])) - unit * h))
        parts.append(np.array([self.floor_w * (dF - self.floor0)]))
        if len(self.corners[0]):
            parts.append(self.corners[4] / self.corner_sigma * self._corner_angles(x, R, t))
        if self.pose_views:
            d = x[self.P : self.P + 3 * len(self.pose_views)].reshape(-1, 3)
            yaw_s = math.radians(self.cfg.yaw_sigma_deg)
            parts += [d[:, 0] / yaw_s, d[:, 1] / self.cfg.position_sigma, d[:, 2] / self.cfg.position_sigma]
            v, p, nx, ny, nz = self.normals
            if len(v):
                v, p = v.astype(np.int64), p.astype(np.int64)
                n = np.einsum("kij,kj->ki", R[v], np.stack([nx, ny, nz], 1))
                nw = N[p]
                parts.append((n[:, 0] * nw[:, 1] - n[:, 1] * nw[:, 0]) / yaw_s)
        return np.concatenate(parts)

    def solve(self) -> tuple[np.ndarray, dict[str, Any]]:
        from scipy.optimize import least_squares

        f0 = self.residuals(self.x0)
        loss = self.cfg.loss
        res = least_squares(
            self.residuals, self.x0, loss=loss, f_scale=1.0, max_nfev=self.cfg.max_iterations, method="trf"
        )
        rho = _loss_value(f0, loss)
        info = {"iterations": int(res.nfev), "cost_before": rho, "cost_after": float(res.cost), "terms": len(f0)}
        x = res.x if np.isfinite(res.x).all() and res.cost <= rho + 1e-12 else self.x0
        return x, info


def _columns(rows: Sequence[tuple[Any, ...]], width: int) -> tuple[np.ndarray, ...]:
    """Rows of numbers as ``width`` float64 columns (empty columns for no row)."""
    arr = np.asarray(rows, dtype=np.float64).reshape(-1, width)
    return tuple(arr[:, k] for k in range(width))


def _loss_value(f: np.ndarray, loss: str) -> float:
    z = f * f
    if loss == "linear":
        rho = z
    elif loss == "soft_l1":
        rho = 2.0 * (np.sqrt(1.0 + z) - 1.0)
    elif loss == "huber":
        rho = np.where(z <= 1.0, z, 2.0 * np.sqrt(z) - 1.0)
    elif loss == "cauchy":
        rho = np.log1p(z)
    else:  # arctan
        rho = np.arctan(z)
    return 0.5 * float(np.sum(rho))


def room_solve(
    views: Sequence[SolveView], config: RoomSolveConfig | None = None
) -> tuple[list[dict[str, Any]], list[SolvedView | None]]:
    """Solve every group of ``views`` (see the module docstring).

    Returns:
        ``(groups, results)``: per group the ``summary.json`` entry (``views``, ``solved``, ``walls``,
        ``shared_walls``, ``views_per_wall``, ``iterations``, ``cost_before``, ``cost_after``,
        ``prior_sigma``, ``floor_sigma``, ``corner_sigma_deg``, ``floor_z``, ``ceiling_z``, ``planes`` (the
        room's planes: ``kind``, world ``normal``, ``offset`` with ``normal . X = offset``, ``views``,
        ``views_used``; a record's element ``room_plane`` indexes them), ``seconds``; with
        ``refine_poses`` ``pose_corrections`` (per view but the first: yaw (rad), x, y (m) added to its
        pose); unsolved: ``reason``); per view (in the order of ``views``) ``None`` when its group was left
        alone, else its :class:`~layoutmvs.pipeline.room_walls.SolvedView`.
    """
    cfg = RoomSolveConfig() if config is None else config
    results: list[SolvedView | None] = [None] * len(views)
    groups = []
    for members in group_views(views):
        t0 = time.perf_counter()
        entry: dict[str, Any] = {"views": [views[i].id for i in members], "solved": False}
        if not any(views[i].has_evidence for i in members):
            entry["reason"] = "no view measured anything"
            groups.append(entry)
            continue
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
        prob = _Problem(views, members, planes, x0, used, cfg, sigma, fsigma)
        x, info = prob.solve()
        for p, n in enumerate(prob.normals_at(x)):
            planes[p].normal = n
        for i in members:
            R, t = prob.pose(x, i)
            results[i] = solve_view(views, i, planes, x, used, R, t, cfg)
        walls = [pl for pl in planes if pl.kind == "wall"]
        entry.update(
            solved=True,
            walls=len(walls),
            shared_walls=sum(1 for pl in walls if len({m.view for m in pl.members}) > 1),
            views_per_wall=[len({m.view for m in pl.members}) for pl in walls],
            iterations=info["iterations"],
            cost_before=round(info["cost_before"], 6),
            cost_after=round(info["cost_after"], 6),
            prior_sigma=round(sigma, 5),
            floor_sigma=round(fsigma, 5),
            corner_sigma_deg=round(math.degrees(prob.corner_sigma), 4),
            floor_z=-float(x[prob.floor]),
            ceiling_z=next((float(x[p]) for p, pl in enumerate(planes) if pl.kind == "ceiling"), None),
            planes=[
                {
                    "kind": pl.kind,
                    "normal": [round(float(c), 6) for c in pl.normal],
                    "offset": round(float(x[p]), 6),
                    "views": sorted({views[m.view].id for m in pl.members}),
                    "views_used": sorted({views[m.view].id for m in used[p]}),
                }
                for p, pl in enumerate(planes)
            ],
        )
        if cfg.refine_poses:
            entry["pose_corrections"] = {
                views[i].id: [round(float(v), 6) for v in x[prob.P + 3 * k : prob.P + 3 * k + 3]]
                for k, i in enumerate(prob.pose_views)
            }
        entry["seconds"] = round(time.perf_counter() - t0, 4)
        groups.append(entry)
    return groups, results


def apply_room_solve(estimate: Any, result: SolvedView | None) -> Any:
    """``estimate`` (a :class:`~layoutmvs.methods.base.ViewEstimate`) measured against the room's planes."""
    if result is None:
        return estimate
    return dataclasses.replace(
        estimate,
        planes=result.planes,
        measured=result.measured,
        confidence=result.confidence,
        info={**estimate.info, "room_solve": result.info},
    )


def room_solve_for_estimates(
    meta: dict[int, tuple[str, str | None, np.ndarray, Any]],
    estimates: dict[int, Any],
    config: RoomSolveConfig | None = None,
) -> list[dict[str, Any]]:
    """Run the room solve over methods' estimates and apply it to them in place; returns the groups.

    Args:
        meta: per view index ``(id, room, T_world_cam (4, 4), 2D layout)`` (as for the floor consensus).
        estimates: per view index its :class:`~layoutmvs.methods.base.ViewEstimate` (after the consensus),
            replaced by the one measured against the room's planes.
        config: :class:`~layoutmvs.pipeline.config.RoomSolveConfig`.
    """
    idx = sorted(estimates)
    views = [SolveView.from_estimate(*meta[i], estimates[i]) for i in idx]
    groups, results = room_solve(views, config)
    for i, res in zip(idx, results, strict=True):
        estimates[i] = apply_room_solve(estimates[i], res)
    return groups
