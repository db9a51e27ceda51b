"""The report's "Room solve" section: each room's walls as every view's 2D layout put them (the prior) and as
the room solve measured them, with the room's shared planes.

Per room (a group of ``summary.json``'s ``room_solve``; docs/design.md, "Reconstruction output", its room
solve) a top view (world xy, in the capture's length unit) draws

* each view's walls at its **prior** distances (dashed, in the view's colour): its elements' camera-frame
  normals (the world normals rotated by ``T_world_cam^T``) with the records' ``prior_distance``, through
  :func:`~layoutmvs.layout.lift.metric_layout_from_distances`, then to the world;
* the same walls at the **measured** distances (solid): the records' world planes;
* the room's planes (the group's ``planes``) as one grey line each (thick: a plane several views share), over
  the stretch of it the views' measured walls cover;
* the cameras.

A table per room lists every plane with its views (and their elements), the views used, each view's prior
and solved distance from its camera, the solved world offset, how far the solve moved it and each view's
curve sharpness. :func:`room_plans` computes what is drawn (segments as arrays, so a test can check them
against the planes); :func:`room_solve_section` writes the section.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, cast

import numpy as np

from layoutmvs.formats.record_types import ViewRecord
from layoutmvs.layout.lift import metric_layout_from_distances, wall_intersections

from . import figures as F
from .collect import RoomSolveData, has_room_solve_fields
from .html import esc, figure, fmt, note, section, table

__all__ = ["ViewWalls", "RoomPlan", "wall_segments", "plane_segment", "room_plans", "room_solve_section"]


@dataclass
class ViewWalls:
    """One view's walls in the world (xy, the capture's unit).

    Attributes:
        pano_id: the view.
        colour: its colour on the figure.
        camera: ``(2,)`` its position.
        elements: the element index (2..) of each wall.
        prior: ``(N, 2, 2)`` each wall's segment at its prior distance (``None`` without priors).
        measured: ``(N, 2, 2)`` each wall's segment on its record's world plane.
        room_plane: each wall's plane in the group's ``planes`` (``None``: none).
    """

    pano_id: str
    colour: str
    camera: np.ndarray
    elements: list[int]
    prior: np.ndarray | None
    measured: np.ndarray
    room_plane: list[int | None]


@dataclass
class RoomPlan:
    """One room of the room solve as the report draws it (:func:`room_plans`)."""

    title: str
    group: Mapping[str, Any]
    views: list[ViewWalls] = field(default_factory=list)
    #: ``(plane index, (2, 2) world xy segment, shared by several views)`` per wall plane a drawn wall lies on
    planes: list[tuple[int, np.ndarray, bool]] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)


def wall_segments(record: ViewRecord, distances: Sequence[float] | np.ndarray) -> np.ndarray:
    """``(N, 2, 2)`` world xy segments of the record's ``N`` walls at camera-frame ``distances`` ``(E,)``.

    The elements' camera-frame normals (``R^T n_w``) and ``distances`` make the view's metric room
    (:func:`~layoutmvs.layout.lift.metric_layout_from_distances`; without a simple room around the camera, the
    same consecutive walls' intersections unchecked); wall ``k`` runs from corner ``k`` to corner ``k + 1``,
    each end put on the wall's line (a corner between near-parallel walls is their foot points' mean), then
    the segments go to the world with the view's pose (a yaw: the poses are gravity-aligned).

    Raises:
        ValueError: distances of the wrong length, or a ceiling / floor distance that is not positive.
    """
    import torch

    T = np.asarray(record.T_world_cam, dtype=np.float64)
    R, t = T[:3, :3], T[:3, 3]
    n_cam = record.normals @ R  # row-wise R^T n
    d = np.asarray(distances, dtype=np.float64)
    if d.shape != (len(record.elements),):
        raise ValueError(f"{record.pano_id}: expected {len(record.elements)} distances, got {d.shape}")
    norm = np.linalg.norm(n_cam[2:, :2], axis=1)
    wn, wd = n_cam[2:, :2] / norm[:, None], d[2:] / norm  # the walls' lines wn . x = wd (camera xy)
    try:
        room = metric_layout_from_distances(n_cam, d)
        corners = np.empty_like(room.polygon_xy)
        corners[room.corner_index] = room.polygon_xy  # layout corner order
    except ValueError:
        if not (d[0] > 0 and d[1] > 0):
            raise
        corners = wall_intersections(torch.from_numpy(wn), torch.from_numpy(wd)).numpy()
    N = len(corners)
    segs = np.stack([corners, np.roll(corners, -1, axis=0)], axis=1)  # (N, 2, 2): corner k -> corner k + 1
    off = np.einsum("kij,kj->ki", segs, wn) - wd[:, None]
    segs = segs - off[..., None] * wn[:, None, :]  # on the wall's line at both ends
    return cast(np.ndarray, (segs.reshape(-1, 2) @ R[:2, :2].T + t[:2]).reshape(N, 2, 2))


def plane_segment(normal: Sequence[float], offset: float, points: np.ndarray) -> np.ndarray | None:
    """``(2, 2)`` the stretch of the vertical plane ``normal . X = offset`` that ``points`` ``(P, 2)`` (world xy)
    cover along it, on the plane's line; ``None`` without points or for a plane that is not a wall."""
    n = np.asarray(normal, dtype=np.float64)[:2]
    norm = float(np.linalg.norm(n))
    if len(points) == 0 or norm < 0.5:
        return None
    n, d = n / norm, float(offset) / norm
    tangent = np.array([-n[1], n[0]])
    s = np.asarray(points, dtype=np.float64).reshape(-1, 2) @ tangent
    return cast(np.ndarray, n * d + np.array([s.min(), s.max()])[:, None] * tangent)


def _prior_distances(record: ViewRecord) -> np.ndarray | None:
    if not has_room_solve_fields(record):
        return None
    return np.array([float(e.extra["prior_distance"]) for e in record.elements])


def _room_plane(el: Any, count: int) -> int | None:
    p = el.extra.get("room_plane")
    return p if isinstance(p, int) and not isinstance(p, bool) and 0 <= p < count else None


def room_plans(data: RoomSolveData, room_names: Mapping[str, str] | None = None) -> list[RoomPlan]:
    """What the section draws, per group of ``data`` (see the module docstring).

    Args:
        room_names: per panorama id its room's id (the scene's, when known) for the titles.
    """
    plans = []
    for k, group in enumerate(data.groups):
        ids = [str(v) for v in group.get("views", [])]
        rooms = {(room_names or {}).get(pid) for pid in ids}
        name = rooms.pop() if len(rooms) == 1 and None not in rooms else f"{k + 1}"
        plan = RoomPlan(f"Room {name}: views {', '.join(ids)}", group)
        planes = group.get("planes")
        planes = planes if isinstance(planes, list) else []
        for j, pid in enumerate(pid for pid in ids if pid in data.records):
            rec = data.records[pid]
            colour = F.METHOD_COLOURS[j % len(F.METHOD_COLOURS)]
            try:
                measured = wall_segments(rec, rec.camera_distances())
                prior_d = _prior_distances(rec)
                prior = None if prior_d is None else wall_segments(rec, prior_d)
            except ValueError as e:
                plan.notes.append(f"{pid}: its walls cannot be drawn ({e})")
                continue
            if prior is None:
                plan.notes.append(f"{pid}: its record holds no prior distances (only its measured walls are drawn)")
            walls = list(range(2, len(rec.elements)))
            links = [_room_plane(rec.elements[e], len(planes)) for e in walls]
            plan.views.append(ViewWalls(pid, colour, rec.position[:2].copy(), walls, prior, measured, links))
        for p, pl in enumerate(planes):
            if not isinstance(pl, Mapping) or pl.get("kind") != "wall":
                continue
            pts = [v.measured[i] for v in plan.views for i, q in enumerate(v.room_plane) if q == p]
            seg = plane_segment(pl["normal"], pl["offset"], np.concatenate(pts)) if pts else None
            if seg is not None:
                plan.planes.append((p, seg, len({v.pano_id for v in plan.views if p in v.room_plane}) > 1))
        plans.append(plan)
    return plans


def _plane_rows(plan: RoomPlan, data: RoomSolveData) -> list[list[str]]:
    """One row per plane of the group: its views and elements, views used, prior -> solved per view (distance
    from the camera), the solved offset, the largest move, each view's sharpness."""
    planes = plan.group.get("planes")
    planes = planes if isinstance(planes, list) else []
    rows = []
    for p, pl in enumerate(planes):
        if not isinstance(pl, Mapping):
            continue
        members, moves, sharp = [], [], []
        for pid in (str(v) for v in plan.group.get("views", [])):
            rec = data.records.get(pid)
            if rec is None:
                continue
            prior = _prior_distances(rec)
            meas = rec.camera_distances()
            for e, el in enumerate(rec.elements):
                if _room_plane(el, len(planes)) != p:
                    continue
                if prior is None:
                    members.append(f"{pid} E{e}: - -> {meas[e]:.3f}")
                else:
                    moves.append(float(meas[e] - prior[e]))
                    members.append(f"{pid} E{e}: {prior[e]:.3f} -> {meas[e]:.3f} ({moves[-1]:+.3f})")
                s = el.extra.get("sharpness")
                sharp.append(f"{pid} {s:.1f}" if isinstance(s, int | float) and math.isfinite(s) else f"{pid} -")
        kind = str(pl.get("kind", "?"))
        rows.append(
            [
                f"{kind} P{p}",
                ", ".join(str(v) for v in pl.get("views", [])) or "-",
                ", ".join(str(v) for v in pl.get("views_used", [])) or "-",
                "; ".join(members) or "-",
                fmt(pl.get("offset")),
                fmt(max(abs(m) for m in moves)) if moves else "-",
                ", ".join(sharp) or "-",
            ]
        )
    return rows


def _summary_line(group: Mapping[str, Any]) -> str:
    parts = [f"{group.get('walls', '?')} walls, {group.get('shared_walls', '?')} of them seen by several views"]
    if isinstance(group.get("cost_before"), int | float) and isinstance(group.get("cost_after"), int | float):
        parts.append(
            f"robust cost {fmt(group['cost_before'])} -> {fmt(group['cost_after'])} in "
            f"{group.get('iterations', '?')} evaluations"
        )
    parts.append(f"floor z {fmt(group.get('floor_z'))}, ceiling z {fmt(group.get('ceiling_z'))} ({F.length_unit()})")
    return "; ".join(parts)


def room_solve_section(
    data: RoomSolveData | None, why: str, img: Path, room_names: Mapping[str, str] | None = None
) -> str:
    """The "Room solve" section (anchor ``room-solve``); one note instead when there is nothing to draw."""
    if data is None:
        return section("room-solve", "Room solve", note(why))
    u = F.length_unit()
    body = note(data.note) if data.note else ""
    for k, plan in enumerate(room_plans(data, room_names)):
        body += f"<h3>{esc(plan.title)}</h3>\n"
        if not plan.group.get("solved"):
            body += note(f"not solved: {plan.group.get('reason', 'no reason given')}")
            continue
        body += f'<p class="meta">{esc(_summary_line(plan.group))}</p>\n'
        for n in plan.notes:
            body += note(n)
        if plan.views:
            name = f"room_solve_{k}.png"
            views = [(v.pano_id, v.colour, v.camera, v.prior, v.measured) for v in plan.views]
            labels = [(f"P{p}", seg, shared) for p, seg, shared in plan.planes]
            F.room_solve_figure(img / name, views, labels, plan.title)
            body += figure(
                f"img/{name}",
                f"{plan.title} (world xy, {u}): each view's walls at its 2D layout's distances (the prior, dashed) "
                "and where the room solve measured them (solid), in the view's colour; grey: the room's "
                "planes over the stretch the views see (thick: shared by several views); dots: the cameras",
            )
        header = [
            "plane",
            "views",
            "views used",
            f"per view: element, prior -> solved distance from the camera (moved) ({u})",
            f"solved offset ({u})",
            f"largest move ({u})",
            "sharpness",
        ]
        body += table(header, _plane_rows(plan, data), left=4)
    return section("room-solve", "Room solve", body)
