"""One room, one set of planes: every view's walls measured once from every view that sees them.

After the floor consensus (:mod:`layoutmvs.pipeline.consensus`) the views of a room share a floor, but
each still keeps the walls its own 2D layout put there. The room solve turns the views' elements into
the room's planes and measures every view against them (docs/design.md, "Planes": a world plane
``(n_w, d_w)`` is ``(R^T n_w, d_w - n_w . t)`` in the camera frame of a view ``(R, t)``):

1. **Association** (:func:`~layoutmvs.pipeline.room_walls.associate`). Per group of views (the consensus's
   groups, given by ``reconstruct``; :func:`~layoutmvs.pipeline.consensus.group_views` otherwise): one floor,
   one ceiling, and the walls clustered greedily, heaviest first: two views' walls are one world wall when
   their world normals agree within ``angle_tol``, their offsets within ``offset_tol`` (plus ``offset_rel``
   of the camera's distance) and their stretches along the wall overlap by ``min_overlap`` of the shorter
   one; a view gives a world wall at most one element.
2. **One offset per wall from every view** (:func:`~layoutmvs.pipeline.room_walls.first_estimate`). On a grid
   of world offsets around the members' own estimates, each member's photometric cost curve (camera-frame
   distances, re-indexed by ``d_cam = d_w - n_w . t``), normalised per view (0 at its minimum, 1 at its median)
   and truncated at 1, is summed with its quality (contrast and pixel support); each member's 2D layout at the
   room's scale (the **prior**) adds a quadratic truncated at ``prior_cap``, of weight ``prior_weight`` and of
   a relative width that is how much the room's views' layouts disagree on the walls they share
   (:func:`prior_sigma`: nearly 0 for true layouts, a few per cent for a network's); a method without curves
   (``learned``, ``mvsnet-pf``) adds a truncated quadratic around its measured distance, weighted by its
   confidence. The minimum is the wall's first offset; the members whose own evidence agrees with it are its
   views. The walls are then associated again where this put them (``association_passes``).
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

Steps 1 and 2 live in :mod:`layoutmvs.pipeline.room_walls`, this module's private helper (only this module
imports it; it imports nothing of the pipeline but the config): the views' data, the association and the first
estimate (:func:`~layoutmvs.pipeline.room_walls.first_estimate`, entered once per group). This module runs
steps 3 and 4; the record fields and the layout range of a solved view are the record builder's
(:mod:`layoutmvs.methods.record_builder`).
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, cast

import numpy as np

from .config import RoomSolveConfig
from .room_walls import (
    LAYOUT_SPREAD,
    Member,
    SolveView,
    WorldPlane,
    first_estimate,
    floor_sigma,
    prior_sigma,
    solve_views,
)

__all__ = [
    "SolveView",
    "SolvedView",
    "prior_sigma",
    "floor_sigma",
    "room_solve",
    "room_solve_for_estimates",
    "apply_room_solve",
    "solve_view",
]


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
        self.floor = next(p for p, pl in enumerate(planes) if pl.kind == "floor")
        self.floor0 = float(planes[self.floor].start)
        self.pose_views = self.members[1:] if cfg.refine_poses else []
        self.pose_loc = np.array([loc[i] for i in self.pose_views], dtype=np.int64)
        # with refine_poses, the walls' directions are unknowns too (the views' yaws move them)
        self.wall_idx = np.array([p for p, pl in enumerate(planes) if pl.kind == "wall"] if cfg.refine_poses else [])
        self.wall_idx = self.wall_idx.astype(np.int64)
        angles = np.arctan2(self.N[self.wall_idx, 1], self.N[self.wall_idx, 0])
        self.x0 = np.concatenate([x0, np.zeros(3 * len(self.pose_views)), angles])
        data: list[tuple[int, int, float, float, float]] = []  # plane, view (local), sign, target (m), sqrt weight
        for p in range(len(planes)):
            for m in used[p]:
                if m.curve is not None and m.quality > 0:
                    lm = m.local_min  # the first estimate's, at x0[p]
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
            if m.prior_weight > 0 and pl.kind != "floor"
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
        return float(np.clip(LAYOUT_SPREAD * 1.4826 * float(np.median(np.abs(ang))), lo, hi))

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


def _keeps_rays(v: SolveView, e: int, n_new: np.ndarray) -> bool:
    """Whether the rays of the view's wall ``e`` (its corner columns) still meet a plane of normal ``n_new``
    well: at most 1.5 times farther than they meet the view's own plane of the same distance. Near a
    close wall seen over a wide angle a few degrees of rotation put its outer pixels at grazing angles."""
    N = len(v.lon)
    k = e - 2
    lon = v.lon[[k, (k + 1) % N]]
    b = np.stack([np.cos(lon), np.sin(lon)], axis=1)
    own = b @ v.planes[e, :2]
    new = b @ n_new[:2]
    return bool(np.all(new >= np.maximum(own, 0.0) / 1.5) and np.all(new > 0.02))


@dataclass(frozen=True)
class SolvedView:
    """One view measured against its room's solved planes (:func:`solve_view`).

    Attributes:
        planes: ``(E, 4)`` camera-frame planes ``(n, d)``, the solved ones where they fit.
        measured: ``(E,)`` bool, the element's plane was measured by some view.
        confidence: ``(E,)`` the plane's confidence from the views that measured it.
        info: the record's ``room_solve`` entry: ``elements`` (per element ``prior_distance``,
            ``measured_distance``, ``views_used``, ``sharpness``, ``moved``, ``room_plane``) and ``render_room``.
    """

    planes: np.ndarray
    measured: np.ndarray
    confidence: np.ndarray
    info: dict[str, Any]


def solve_view(
    views: Sequence[SolveView],
    i: int,
    planes: Sequence[WorldPlane],
    x: np.ndarray,
    used: Sequence[Sequence[Member]],
    R: np.ndarray,
    t: np.ndarray,
    cfg: RoomSolveConfig,
) -> SolvedView:
    """View ``i`` measured against the solved planes: new planes, measured, confidence and per-element info."""
    v = views[i]
    E = len(v.planes)
    new = v.planes.copy()
    measured = v.measured.copy()
    conf = v.confidence.copy()
    elements = []
    for e in range(E):
        p = v.plane_of[e]
        pl = planes[p]
        mine = next(m for m in pl.members if m.view == i and m.element == e)
        n_c = mine.sign * (R.T @ pl.normal)
        n_c[2] = pl.normal[2]  # a gravity-aligned pose keeps the floor and the ceiling exact
        n_c /= np.linalg.norm(n_c)
        d_c = float(mine.sign * (x[p] - pl.normal @ t))
        if e >= 2 and not _keeps_rays(v, e, n_c):
            n_c = v.planes[e, :3].copy()  # the shared normal would graze the view's own wall: its distance only
        ok = math.isfinite(d_c) and d_c > 1e-3
        if ok:
            new[e, :3], new[e, 3] = n_c, d_c
            data = used[p]
            measured[e] = bool(data)
            qs = [min(m.quality if m.curve is not None else m.confidence, 1.0) for m in data]
            conf[e] = float(1.0 - np.prod([1.0 - q for q in qs])) if qs else 0.0
        moved = bool(
            abs(float(new[e, 3]) - float(v.planes[e, 3])) > 1e-3 or float(new[e, :3] @ v.planes[e, :3]) < 1 - 1e-6
        )
        elements.append(
            {
                "prior_distance": round(mine.prior_cam, 6) if e != 1 else round(float(v.planes[1, 3]), 6),
                "measured_distance": round(float(new[e, 3]), 6),
                "views_used": sorted({views[m.view].id for m in used[p]}),
                "sharpness": None if mine.sharpness is None else round(float(mine.sharpness), 4),
                "moved": moved,
                "room_plane": p,
            }
        )
    info = {"elements": elements, "render_room": cfg.render_room}
    return SolvedView(new, measured, conf, info)


def room_solve(
    views: Sequence[SolveView], config: RoomSolveConfig | None = None, groups: Sequence[Sequence[str]] | None = None
) -> tuple[list[dict[str, Any]], list[SolvedView | None]]:
    """Solve every group of ``views`` (see the module docstring).

    ``groups``: the views' ids of each group, every view in one (``reconstruct`` gives the floor consensus's
    groups, its entries' ``views``); default: :func:`~layoutmvs.pipeline.consensus.group_views`, as the
    consensus groups them.

    Returns:
        ``(groups, results)``: per group the ``summary.json`` entry (``views``, ``solved``, ``walls``,
        ``shared_walls``, ``views_per_wall``, ``iterations``, ``cost_before``, ``cost_after``,
        ``prior_sigma``, ``floor_sigma``, ``corner_sigma_deg``, ``floor_z``, ``ceiling_z``, ``planes`` (the
        room's planes: ``kind``, world ``normal``, ``offset`` with ``normal . X = offset``, ``views``,
        ``views_used``; a record's element ``room_plane`` indexes them), ``seconds``; with
        ``refine_poses`` ``pose_corrections`` (per view but the first: yaw (rad), x, y (m) added to its
        pose); unsolved: ``reason``); per view (in the order of ``views``) ``None`` when its group was left
        alone, else its :class:`SolvedView`.

    Raises:
        ValueError: ``groups`` that do not hold every view's id exactly once.
    """
    cfg = RoomSolveConfig() if config is None else config
    results: list[SolvedView | None] = [None] * len(views)
    out = []
    for members in _group_indices(views, groups):
        t0 = time.perf_counter()
        entry: dict[str, Any] = {"views": [views[i].id for i in members], "solved": False}
        first = first_estimate(views, members, cfg)
        if first is None:
            entry["reason"] = "no view measured anything"
            out.append(entry)
            continue
        planes, x0, used, sigma, fsigma = first.planes, first.offsets, first.used, first.sigma, first.fsigma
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
        out.append(entry)
    return out, results


def _group_indices(views: Sequence[SolveView], groups: Sequence[Sequence[str]] | None) -> list[list[int]]:
    """The indices into ``views`` of each group of ids (default: the consensus's grouping)."""
    if groups is None:
        from .consensus import group_views  # a caller without the consensus's groups: group as it does

        return group_views(views)
    index = {v.id: i for i, v in enumerate(views)}
    out = [[index.get(pid, -1) for pid in g] for g in groups]
    if sorted(i for g in out for i in g) != list(range(len(views))):
        raise ValueError(
            f"room solve: groups {[list(g) for g in groups]} must hold each view once ({[v.id for v in views]})"
        )
    return out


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
    groups: Sequence[Sequence[str]] | None = None,
) -> list[dict[str, Any]]:
    """Run the room solve over methods' estimates and apply it to them in place; returns the groups.

    The room solve's one entry on ``reconstruct``'s path (it enters :mod:`layoutmvs.pipeline.room_walls`, its
    helper, and nothing of the pipeline else).

    Args:
        meta: per view index ``(id, room, T_world_cam (4, 4), 2D layout)`` (as for the floor consensus).
        estimates: per view index its :class:`~layoutmvs.methods.base.ViewEstimate` (after the consensus),
            replaced by the one measured against the room's planes.
        config: :class:`~layoutmvs.pipeline.config.RoomSolveConfig`.
        groups: the views' ids per group, as :func:`room_solve` (the consensus's ``[g["views"] for g in
            consensus_for_estimates(...)]``; default: grouped as the consensus groups).
    """
    idx = sorted(estimates)
    views = solve_views(meta, estimates)
    out, results = room_solve(views, config, groups)
    for i, res in zip(idx, results, strict=True):
        estimates[i] = apply_room_solve(estimates[i], res)
    return out
