"""Multi-view layout fusion (paper Sec. 3.5) and scene export: the engine behind ``layoutmvs fuse``.

A reconstruction folder (:func:`~layoutmvs.pipeline.reconstruct.reconstruct_scene`) holds one metric
layout per panorama, each in the world frame. The views of one room see the same floor, ceiling and
walls, but each view measured them on its own, so their planes disagree by the per-view errors.
Fusion turns the per-view layouts into one scene:

1. **Rooms.** Two views belong to the same room when their floor polygons overlap by at least
   ``room_overlap`` of the smaller one (connected components of the overlap graph, scipy).
2. **Element clusters.** Within a room, elements of the same kind are fused when they are close
   (the paper: "fused if they are close and visible to both views given a depth threshold (0.1 m)"):
   floors (ceilings) whose heights differ by at most ``tol``; walls whose normals differ by at most
   ``angle_tol`` degrees, whose segment midpoint lies within ``tol`` of the cluster's plane, and whose
   segments overlap along the wall (both views see the same stretch of it) by at least
   ``min_overlap`` of the shorter one. Clusters grow greedily, heaviest element first (weight: the
   method's confidence, times ``inferred_weight`` for elements the method did not measure), so a
   chain of small steps cannot drift further than ``tol`` from the cluster's plane.
   A fused plane is the weighted mean of its members (normal; offset through the segment midpoints).
3. **Per-view layouts.** Every element of a cluster seen by two or more views takes the fused plane
   (elements alone in their cluster keep their own); each view is re-written as a record of
   docs/design.md's "Reconstruction output" with its own 2D layout, so ``layoutmvs evaluate`` scores the
   fused layouts like any reconstruction. With ``mode="room"`` each view's layout depth and floor
   polygon are instead those of its fused room (the one scene, seen from the view); :func:`fuse_reconstruction`
   then renders them from the view's room of the storey plan (:mod:`layoutmvs.fusion.plan_render`).
4. **Scene.** Per room: floor and ceiling height (the heaviest cluster), the walls (fused planes with
   the stretch the views saw), and the floor polygon, the union of the room's fused per-view
   polygons. Written as ``scene_layout.json``, a mesh ``scene_layout.obj`` (floor, ceiling, one quad
   per polygon edge) and a floor plan ``floor_plan.svg``.

The output folder has the reconstruction's files (:mod:`layoutmvs.formats.reconstruction_io`) plus the scene files
(:mod:`layoutmvs.fusion.export`) and the storey plan ``plan.json`` (:mod:`layoutmvs.fusion.plan`), staged and
swapped into place (:mod:`layoutmvs.io.outdir`): it is either absent or complete.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any, cast

import numpy as np

from layoutmvs.formats.record_types import ElementRecord, ReconstructionSummary, ViewRecord, as_view_record
from layoutmvs.formats.validate import MAX_CORNERS

from .config import FUSION_MODES, FuseConfig
from .polygons import as_polygon, at_most_corners, components, largest_part, layout_wall_segment, voted_polygon
from .room_render import LayoutRanges, elements_range, render_in_room

__all__ = [
    "FusionResult",
    "check_fusion_options",
    "fuse_records",
    "fuse_reconstruction",
    "render_in_room",
    "LayoutRanges",
    "FUSION_MODES",
    "FuseConfig",
]


@dataclass
class _Element:
    view: int
    index: int
    kind: str
    normal: np.ndarray  # (3,) world
    distance: float  # world: n . X = d
    weight: float
    segment: np.ndarray | None = None  # (2, 2) world xy, walls only

    @property
    def midpoint(self) -> np.ndarray:
        assert self.segment is not None
        return cast(np.ndarray, self.segment.mean(axis=0))


@dataclass
class _Cluster:
    kind: str
    room: int
    members: list[_Element] = field(default_factory=list)
    normal: np.ndarray = field(default_factory=lambda: np.zeros(3))
    distance: float = 0.0
    extent: tuple[float, float] = (0.0, 0.0)  # walls: interval along the wall direction

    @property
    def views(self) -> list[int]:
        return sorted({m.view for m in self.members})

    @property
    def weight(self) -> float:
        return float(sum(m.weight for m in self.members))

    @property
    def direction(self) -> np.ndarray:
        """Unit xy direction along a wall (normal rotated by +90 degrees)."""
        return np.array([-self.normal[1], self.normal[0]])

    def update(self) -> None:
        w = np.array([m.weight for m in self.members])
        if self.kind == "wall":
            n = np.sum([m.weight * m.normal for m in self.members], axis=0)
            n[2] = 0.0
            n = n / max(np.linalg.norm(n), 1e-12)
            self.normal = n
            mids = np.stack([m.midpoint for m in self.members])
            self.distance = float(np.sum(w * (mids @ n[:2])) / w.sum())
            t = np.concatenate([m.segment @ self.direction for m in self.members])
            self.extent = (float(t.min()), float(t.max()))
        else:
            self.normal = self.members[0].normal.copy()
            self.distance = float(np.sum(w * np.array([m.distance for m in self.members])) / w.sum())


@dataclass
class FusionResult:
    """What :func:`fuse_records` returns.

    Attributes:
        records: the fused per-view records (docs/design.md's "Reconstruction output", with ``fusion``).
        layout_ranges: per view, ``(H, W)`` float64 layout range (m) of the fused layout, rendered when read
            (:class:`LayoutRanges`).
        scene: the ``scene_layout.json`` content (``rooms``, ``settings``, ``stats``).
    """

    records: list[ViewRecord]
    layout_ranges: LayoutRanges
    scene: dict[str, Any]


def _weight(el: ElementRecord, inferred_weight: float) -> float:
    conf = el.confidence
    w = conf if conf > 0 else 1.0
    return w * (1.0 if el.measured else inferred_weight) + 1e-6


def _match_flat(el: _Element, cl: _Cluster, tol: float) -> float | None:
    gap = abs(el.distance - cl.distance)
    return gap if gap <= tol else None


def _match_wall(el: _Element, cl: _Cluster, tol: float, cos_tol: float, min_overlap: float) -> float | None:
    if float(el.normal[:2] @ cl.normal[:2]) < cos_tol:
        return None
    gap = abs(float(el.midpoint @ cl.normal[:2]) - cl.distance)
    if gap > tol:
        return None
    t = el.segment @ cl.direction
    lo, hi = float(t.min()), float(t.max())
    overlap = min(hi, cl.extent[1]) - max(lo, cl.extent[0])
    shorter = min(hi - lo, cl.extent[1] - cl.extent[0])
    if shorter <= 1e-6 or overlap < min_overlap * shorter:
        return None
    return gap


def fuse_records(
    records: Sequence[ViewRecord | Mapping[str, Any]], config: FuseConfig | None = None, **options: Any
) -> FusionResult:
    """Fuse the per-view layouts of one scene (see the module docstring).

    Args:
        records: the per-view records of one reconstruction (:class:`~layoutmvs.formats.record_types.ViewRecord`, or
            ``views/<id>.json`` dicts, checked), world frame.
        config: the settings (:class:`~layoutmvs.fusion.config.FuseConfig`; default ``FuseConfig()``).
        options: settings of :class:`~layoutmvs.fusion.config.FuseConfig` by name (``tol=0.2``), over ``config``'s.

    Returns:
        :class:`FusionResult`.

    Raises:
        ValueError: no record, duplicate ids, a malformed record, or an unknown or bad setting (named).
    """
    base = asdict(config if config is not None else FuseConfig())
    cfg = FuseConfig.from_options(**{**base, **options})  # checked
    if not records:
        raise ValueError("records: need at least one per-view record to fuse")
    ids = [r.pano_id if isinstance(r, ViewRecord) else str(r.get("pano_id")) for r in records]
    records = [as_view_record(rec, f"record {ids[i]!r}") for i, rec in enumerate(records)]
    dup = sorted({i for i in ids if ids.count(i) > 1})
    if dup:
        raise ValueError(f"records: duplicate panorama ids {dup}")
    views, elements = _parse_views(records, ids, cfg.inferred_weight)
    room_of = _rooms_of(views, cfg.room_overlap)
    clusters, cluster_of = _cluster(elements, room_of, cfg.tol, cfg.angle_tol, cfg.min_overlap)
    out_records, estimates, fused_count = [], [], 0
    for v, rec in enumerate(records):
        new, est, n = _fused_view(v, rec, views[v], records, clusters, cluster_of, cfg.mode)
        out_records.append(new)
        estimates.append(est)
        fused_count += n
    rooms = _scene_rooms(views, elements, clusters, room_of, out_records, ids, cfg.room_vote)
    out_records, ranges = _render_ranges(views, rooms, room_of, out_records, estimates, cfg.mode)
    scene = {
        "version": 1,
        "units": "m",
        "frame": "world",
        "rooms": rooms,
        "settings": asdict(cfg),
        "stats": {
            "views": len(views),
            "rooms": len(rooms),
            "elements": len(elements),
            "clusters": len(clusters),
            "fused_elements": fused_count,
        },
    }
    return FusionResult(out_records, ranges, scene)


def check_fusion_options(**options: Any) -> None:
    """Raise ``ValueError`` (one line naming it) for an unknown or bad :func:`fuse_records` option (a
    :class:`~layoutmvs.fusion.config.FuseConfig` setting) or plan option (``fusion.plan``)."""
    # lazy: keeps this module free of shapely until it is needed
    from .plan import PLAN_OPTIONS, split_plan_options

    FuseConfig.from_options(tuple(PLAN_OPTIONS), **split_plan_options(options)[0])  # the plan's checked there


def _parse_views(
    records: Sequence[ViewRecord], ids: Sequence[str], inferred_weight: float
) -> tuple[list[dict[str, Any]], list[_Element]]:
    """Stage 1: each view's layout, world planes and floor polygon, and every element with its wall segment."""
    import torch

    from layoutmvs.layout.lift import wall_intersections

    views = []
    elements: list[_Element] = []
    for v, rec in enumerate(records):
        H, W = rec.image_size
        layout = rec.layout_2d(f"record {ids[v]!r}: layout")
        if 2 + layout.num_corners != len(rec.elements):
            raise ValueError(
                f"record {ids[v]!r}: {len(rec.elements)} elements for a 2D layout of {layout.num_corners} corners"
            )
        T = np.array(rec.T_world_cam)
        n_w, d_w = rec.normals, rec.distances
        corners = wall_intersections(torch.from_numpy(n_w[2:]), torch.from_numpy(d_w[2:])).numpy()
        poly = as_polygon(rec.floor_polygon)
        views.append({"T": T, "layout": layout, "n": n_w, "d": d_w, "poly": poly, "H": H, "W": W})
        for k, el in enumerate(rec.elements):
            seg = layout_wall_segment(layout, k - 2, T, n_w[k], d_w[k], corners) if k >= 2 else None
            elements.append(_Element(v, k, el.kind, n_w[k], float(d_w[k]), _weight(el, inferred_weight), seg))
    return views, elements


def _rooms_of(views: Sequence[Mapping[str, Any]], room_overlap: float) -> list[int]:
    """Stage 2: the room of each view (floor polygons overlapping by ``room_overlap`` of the smaller).

    The candidate pairs are those whose bounding boxes meet (shapely's ``STRtree``), not every pair of the
    tour's views: two polygons whose boxes are apart overlap by nothing. ``room_overlap == 0`` accepts
    every pair of polygons with an area, overlapping or not, so it joins them all without a query."""
    import shapely

    polys = [v["poly"] for v in views]
    areas = np.array([p.area for p in polys], dtype=np.float64)
    if room_overlap <= 0:
        pos = [i for i in range(len(polys)) if areas[i] > 0]
        return components(len(views), [(pos[0], b) for b in pos[1:]] if pos else [])
    tree = shapely.STRtree(polys)
    left, right = tree.query(polys, predicate="intersects")  # (input, tree) index pairs, each both ways
    pairs = []
    for a, b in zip(left.tolist(), right.tolist(), strict=True):
        if a >= b:
            continue
        small = min(areas[a], areas[b])
        if small > 0 and polys[a].intersection(polys[b]).area >= room_overlap * small:
            pairs.append((a, b))
    return components(len(views), pairs)


def _cluster(
    elements: Sequence[_Element], room_of: Sequence[int], tol: float, angle_tol: float, min_overlap: float
) -> tuple[list[_Cluster], dict[tuple[int, int], int]]:
    """Stage 3: greedy clustering, heaviest element first, within each room and kind (an element is compared
    with the clusters of its own room and kind only, in the order they were made)."""
    cos_tol = math.cos(math.radians(angle_tol))
    order = sorted(elements, key=lambda e: (-e.weight, e.view, e.index))
    clusters: list[_Cluster] = []
    cluster_of: dict[tuple[int, int], int] = {}
    by_room: dict[tuple[str, int], list[int]] = {}
    for el in order:
        best, best_gap = None, math.inf
        same = by_room.setdefault((el.kind, room_of[el.view]), [])
        for c in same:
            cl = clusters[c]
            if el.kind == "wall":
                gap = _match_wall(el, cl, tol, cos_tol, min_overlap)
            else:
                gap = _match_flat(el, cl, tol)
            if gap is not None and gap < best_gap:
                best, best_gap = c, gap
        if best is None:
            clusters.append(_Cluster(el.kind, room_of[el.view]))
            best = len(clusters) - 1
            same.append(best)
        clusters[best].members.append(el)
        clusters[best].update()
        cluster_of[(el.view, el.index)] = best
    return clusters, cluster_of


def _fused_view(
    v: int,
    rec: ViewRecord,
    view: Mapping[str, Any],
    records: Sequence[ViewRecord],
    clusters: Sequence[_Cluster],
    cluster_of: Mapping[tuple[int, int], int],
    mode: str,
) -> tuple[ViewRecord, Any, int]:
    """Stage 4: view ``v`` rewritten with the fused planes of its clusters: ``(record, estimate, fused count)``."""
    # lazy: keeps this module free of shapely until it is needed
    from layoutmvs.methods.base import ViewEstimate
    from layoutmvs.methods.record_builder import record_from_estimate

    T = view["T"]
    R, t = T[:3, :3], T[:3, 3]
    planes = np.empty((len(rec.elements), 4))
    cl_ids, n_views, fused_flags = [], [], []
    fused_count = 0
    for k in range(planes.shape[0]):
        cl = clusters[cluster_of[(v, k)]]
        n_w, d_w = view["n"][k], view["d"][k]
        fused = len(cl.views) >= 2
        if fused:
            n_w, d_w = cl.normal, cl.distance
        n_c = R.T @ n_w
        d_c = d_w - float(n_w @ t)
        if fused and d_c <= 0.05:  # the fused plane is not in front of this camera: keep the view's own
            n_w, d_w, fused = view["n"][k], view["d"][k], False
            n_c, d_c = R.T @ n_w, d_w - float(n_w @ t)
        n_c = n_c / np.linalg.norm(n_c)
        if k < 2:
            n_c = np.array([0.0, 0.0, 1.0 if k == 0 else -1.0])
        else:
            n_c[2] = 0.0
            n_c = n_c / np.linalg.norm(n_c)
        planes[k] = [*n_c, d_c]
        cl_ids.append(cluster_of[(v, k)])
        n_views.append(len(cl.views))
        fused_flags.append(bool(fused))
        fused_count += int(fused)
    els = rec.elements
    measured = [
        els[k].measured
        or (fused_flags[k] and any(records[m.view].elements[m.index].measured for m in clusters[c].members))
        for k, c in enumerate(cl_ids)
    ]
    est = ViewEstimate(
        planes=planes,
        measured=np.array(measured),
        confidence=rec.confidences,
        method=f"{rec.method}+fusion",
        info=dict(rec.method_info),
    )
    built = record_from_estimate(
        rec.pano_id,
        T,
        (view["H"], view["W"]),
        est,
        view["layout"],
        source_ids=list(rec.source_ids),
        layout_source=rec.layout_source,
    )
    new = ViewRecord.from_json(built, f"fused record {rec.pano_id!r}", check=False)  # checked when written
    new = replace(new, fusion={"mode": mode, "cluster": cl_ids, "views": n_views, "fused": fused_flags})
    return new, est, fused_count


def _scene_rooms(
    views: Sequence[Mapping[str, Any]],
    elements: Sequence[_Element],
    clusters: Sequence[_Cluster],
    room_of: Sequence[int],
    out_records: Sequence[ViewRecord],
    ids: Sequence[str],
    room_vote: float,
) -> list[dict[str, Any]]:
    """Stage 5: per room its floor / ceiling height, floor polygon (union or vote) and walls."""
    from shapely.geometry.polygon import orient

    rooms = []
    members_of: dict[int, list[int]] = {}
    for v in range(len(views)):
        members_of.setdefault(room_of[v], []).append(v)
    view_weight = [0.0] * len(views)
    for e in elements:  # in the order of ``elements``, as the sum per view was taken
        view_weight[e.view] += e.weight
    clusters_of: dict[int, list[int]] = {}
    for c, cl in enumerate(clusters):
        clusters_of.setdefault(cl.room, []).append(c)
    for r in range(max(room_of) + 1):
        members = members_of.get(r, [])
        polys = [as_polygon(out_records[v].floor_polygon) for v in members]
        weights = [view_weight[v] for v in members]
        union = largest_part(voted_polygon(polys, weights, room_vote))
        if union.is_empty:
            raise ValueError("fusion: the room's union of floor polygons is empty")
        union = orient(at_most_corners(union, MAX_CORNERS), sign=1.0)  # simplified at 1 cm at least
        mine = [clusters[c] for c in clusters_of.get(r, [])]
        flat = {kind: [c for c in mine if c.kind == kind] for kind in ("floor", "ceiling")}
        floor = max(flat["floor"], key=lambda c: (len(c.views), c.weight))
        ceiling = max(flat["ceiling"], key=lambda c: (len(c.views), c.weight))
        walls = []
        for c in clusters_of.get(r, []):
            cl = clusters[c]
            if cl.kind != "wall":
                continue
            p0 = cl.normal[:2] * cl.distance + cl.direction * cl.extent[0]
            p1 = cl.normal[:2] * cl.distance + cl.direction * cl.extent[1]
            walls.append(
                {
                    "cluster": c,
                    "normal": [float(x) for x in cl.normal],
                    "distance": cl.distance,
                    "segment": [[float(x) for x in p0], [float(x) for x in p1]],
                    "views": [ids[v] for v in cl.views],
                    "weight": cl.weight,
                }
            )
        rooms.append(
            {
                "id": f"room{r}",
                "views": [ids[v] for v in members],
                "floor_z": -floor.distance,
                "ceiling_z": ceiling.distance,
                "floor_polygon": [[float(x), float(y)] for x, y in list(union.exterior.coords)[:-1]],
                "walls": walls,
            }
        )
    return rooms


def _render_ranges(
    views: Sequence[Mapping[str, Any]],
    rooms: Sequence[Mapping[str, Any]],
    room_of: Sequence[int],
    out_records: Sequence[ViewRecord],
    estimates: Sequence[Any],
    mode: str,
) -> tuple[list[ViewRecord], LayoutRanges]:
    """Stage 6: each view's layout range, from its fused elements or (room mode) its fused room; in room
    mode the records say which (``fusion.room_render``) and take their room's floor polygon and heights."""
    # lazy: keeps this module free of shapely until it is needed
    from layoutmvs.methods.record_builder import estimate_layout_range

    ranges: list[Callable[[], np.ndarray]] = []
    records: list[ViewRecord] = []
    for v, new in enumerate(out_records):
        view = views[v]
        if mode == "room":
            room = rooms[room_of[v]]
            poly = np.asarray(room["floor_polygon"])
            fusion = {**(new.fusion or {}), "room_render": True}
            done = render_in_room(
                new, poly, room["floor_z"], room["ceiling_z"], view["T"], (view["H"], view["W"]), fusion
            )
            if done is not None:
                records.append(done[0])
                ranges.append(done[1])
                continue
            # the camera is outside its voted room: keep the view's fused elements
            new = replace(new, fusion={**(new.fusion or {}), "room_render": False})
        records.append(new)
        ranges.append(elements_range(estimate_layout_range, estimates[v], view["layout"]))
    return records, LayoutRanges(ranges)


def fuse_reconstruction(
    pred_dir: str | os.PathLike[str],
    out_dir: str | os.PathLike[str],
    overwrite: bool = False,
    **options: Any,
) -> ReconstructionSummary:
    """Fuse a reconstruction folder into ``out_dir`` (see the module docstring).

    Args:
        pred_dir: a finished reconstruction (:func:`~layoutmvs.pipeline.reconstruct.reconstruct_scene`).
        out_dir: the output folder (created; replaced only with ``overwrite``); must differ from ``pred_dir``.
        overwrite: replace an existing reconstruction in ``out_dir``.
        options: :func:`fuse_records` parameters (``tol``, ``angle_tol``, ``min_overlap``, ``room_overlap``,
            ``inferred_weight``, ``mode``) and the plan's (:data:`~layoutmvs.fusion.plan.PLAN_OPTIONS`).

    Returns:
        ``out_dir/summary.json``: the reconstruction's, ``method`` ``"<method>+fusion"``, + ``fusion`` and its source.
    """
    # lazy: keeps this module free of shapely until it is needed
    from layoutmvs.formats.plan import write_plan
    from layoutmvs.formats.reconstruction_io import read_reconstruction, write_json, write_summary, write_view
    from layoutmvs.io.outdir import staged_output

    from .export import scene_mesh_obj
    from .formats import scene_units
    from .plan import reconstruction_plan, split_plan_options
    from .plan_draw import plan_svg
    from .plan_render import render_from_plan

    pred, out = Path(pred_dir), Path(out_dir)
    options, settings = split_plan_options(options)
    recon = read_reconstruction(pred)
    result = fuse_records(recon.views, **options)
    result.scene["units"] = scene_units(recon.summary)[0]  # the scene's units, never 'm' for another
    plan = reconstruction_plan(result.scene, recon.summary, recon.views, settings, result.scene["units"])
    result = render_from_plan(result, plan)  # room mode: each view seen in its room of the plan
    with staged_output(out, "fusion", overwrite, inputs=[pred]) as tmp:
        per_pano = []
        for rec, rng in zip(result.records, result.layout_ranges, strict=True):
            write_view(tmp, rec, rng)
            per_pano.append(
                {
                    **recon.summary.panorama(rec.pano_id),
                    "camera_height": rec.camera_height,
                    "floor_z": rec.floor_z,
                    "ceiling_z": rec.ceiling_z,
                }
            )
        write_json(tmp / "scene_layout.json", result.scene)
        write_plan(tmp / "plan.json", plan)
        (tmp / "scene_layout.obj").write_text(scene_mesh_obj(result.scene), encoding="utf-8")
        cams = {rec.pano_id: [float(rec.position[0]), float(rec.position[1])] for rec in result.records}
        summary = replace(
            recon.summary,
            method=f"{recon.summary.method}+fusion",
            panoramas=tuple(per_pano),
            fusion={**result.scene["settings"], **result.scene["stats"]},
            source_reconstruction=str(pred),
        )
        write_summary(tmp, summary)
        (tmp / "floor_plan.svg").write_text(plan_svg(plan, cams, title="Storey plan"), encoding="utf-8")
    return summary
