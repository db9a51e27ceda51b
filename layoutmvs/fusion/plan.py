"""The storey plan: the fused rooms made into rooms that partition the storey, with shared walls and the
openings between rooms. The engine behind ``fused/plan.json`` (:func:`build_plan`, :func:`reconstruction_plan`);
the geometry lives in :mod:`.plan_partition`, the photometric openings in :mod:`.plan_openings`.

See docs/design.md, "Storey plan (``fused/plan.json``)".
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from layoutmvs.formats.plan import (
    ManhattanSnap,
    PlanOpening,
    PlanRoom,
    PlanSettings,
    PlanWall,
    RoomWall,
    StoreyPlan,
)
from layoutmvs.formats.record_types import ViewRecord
from layoutmvs.formats.validate import MAX_CORNERS

from .plan_openings import ViewImage, ViewsEvidence, WallPhoto, door_band_top, photometric_walls
from .plan_partition import (
    MIN_DEPTH,
    SLIVER,
    Room,
    SharedWall,
    angle_deg,
    fit_faces,
    manhattan,
    merge_rooms,
    mod90_diff,
    parse_rooms,
    partition,
    pool_thickness,
    resolve_overlaps,
    shared_walls,
    wall_segment,
)
from .polygons import as_polygon, at_most_corners, largest_part

__all__ = [
    "build_plan",
    "ViewsEvidence",
    "PLAN_OPTIONS",
    "plan_settings",
    "split_plan_options",
    "panorama_rooms",
    "scene_views",
    "reconstruction_plan",
]

#: ``fuse``'s options that set the plan (``layoutmvs fuse --manhattan --wall-thickness --no-merge-open-plan``).
PLAN_OPTIONS = {"manhattan": "manhattan", "wall_thickness": "default_thickness", "merge_open_plan": "merge_open_plan"}


def plan_settings(**options: Any) -> PlanSettings:
    """The :class:`PlanSettings` of ``fuse``'s plan options (:data:`PLAN_OPTIONS`; ``ValueError`` naming one)."""
    unknown = sorted(set(options) - set(PLAN_OPTIONS))
    if unknown:
        raise ValueError(f"plan option(s) {unknown}: unknown; known: {', '.join(PLAN_OPTIONS)}")
    try:
        return PlanSettings(**{PLAN_OPTIONS[k]: v for k, v in options.items()})
    except ValueError as e:  # named as the option that was given, not as plan.json's field
        msg = str(e)
        for option, name in PLAN_OPTIONS.items():
            msg = msg.replace(f"plan.json: settings.{name}", f"plan option {option} (--{option.replace('_', '-')})")
        raise ValueError(msg) from None


def split_plan_options(options: Mapping[str, Any]) -> tuple[dict[str, Any], PlanSettings]:
    """``(fuse_records' options, the plan's settings)`` of ``fuse``'s options (the plan's checked)."""
    rest = {k: v for k, v in options.items() if k not in PLAN_OPTIONS}
    return rest, plan_settings(**{k: v for k, v in options.items() if k in PLAN_OPTIONS})


def _named_scene(summary: Any) -> Any:
    """The scene a reconstruction's summary names (images not decoded); ``None`` when it is gone or no longer
    matches (other panoramas, poses or image sizes)."""
    # lazy: the scene reader (and PIL, for the identity check) only when a plan is named after a scene
    from pathlib import Path

    from layoutmvs.formats.folder import read_scene
    from layoutmvs.formats.reconstruction_io import check_scene_identity

    named = getattr(summary, "scene", None)
    if not isinstance(named, str) or not (Path(named) / "scene.json").is_file():
        return None
    try:
        scene = read_scene(named, load_images=False)
        check_scene_identity(summary, scene, "reconstruction")
    except ValueError:
        return None
    return scene


def panorama_rooms(summary: Any, scene: Any = None) -> dict[str, str | None]:
    """The pose file's ``room`` of each panorama of the scene a summary names: the panorama's ``room``, else the
    imported label (``metadata.pano_rooms``, where ``import poses`` keeps them); ``{}`` when the scene is gone or no
    longer matches. ``scene``: that scene when already read (:func:`scene_views`)."""
    scene = scene if scene is not None else _named_scene(summary)
    if scene is None:
        return {}
    labels = scene.metadata.get("pano_rooms")
    labels = labels if isinstance(labels, dict) else {}
    out: dict[str, str | None] = {}
    for p in scene.panoramas:
        name = p.room if p.room is not None else labels.get(p.id)
        out[p.id] = name if isinstance(name, str) and 0 < len(name) <= 200 else None
    return out


#: The working height of the panoramas the plan looks at (``scene_views``).
EVIDENCE_HEIGHT = 256


def scene_views(summary: Any, records: Sequence[ViewRecord]) -> tuple[Any, ViewsEvidence | None, str]:
    """``(scene, evidence, why)``: the scene a summary names, the :class:`ViewsEvidence` of its panoramas (grey, at
    :data:`EVIDENCE_HEIGHT` or less, posed by the records) and, when there is none, why (one line)."""
    # lazy: torch and the image decoder only for a plan that looks at the panoramas
    import torch

    from layoutmvs.formats.folder import load_panorama
    from layoutmvs.geometry.sampling import resize_equirect

    scene = _named_scene(summary)
    if scene is None:
        return None, None, "the scene the reconstruction names is gone or no longer matches"
    poses = {r.pano_id: np.asarray(r.T_world_cam, dtype=np.float64) for r in records}
    images = {}
    for p in scene.panoramas:
        if p.id not in poses:
            continue
        p.files = {}  # the image only: no depth, semantic or layout maps are decoded
        try:
            rgb = load_panorama(p, scene_root(summary)).image
        except (OSError, ValueError) as e:
            return scene, None, f"panorama {p.id!r} could not be read: {str(e).splitlines()[0]}"
        assert rgb is not None
        full = torch.as_tensor(np.asarray(rgb, dtype=np.float32).mean(axis=2) / 255.0)[None, None]
        h = min(EVIDENCE_HEIGHT, int(full.shape[-2]))
        p.image = None  # the full-size image is not kept
        images[p.id] = ViewImage(resize_equirect(full, h)[0, 0].clamp(0.0, 1.0).numpy(), poses[p.id])
    return scene, ViewsEvidence(images, str(getattr(summary, "scene", ""))), ""


def reconstruction_plan(
    fused: Mapping[str, Any], summary: Any, records: Sequence[ViewRecord], settings: PlanSettings, units: str
) -> StoreyPlan:
    """:func:`build_plan` of a reconstruction as ``fuse`` makes it: the rooms named and the panoramas looked at
    from the scene the ``summary`` names (:func:`scene_views`; without it, openings from the floors only)."""
    scene, evidence, _ = scene_views(summary, records)
    names = panorama_rooms(summary, scene) if scene is not None else {}
    return build_plan(fused, records, settings, names, units, evidence)


def scene_root(summary: Any) -> str | None:
    named = getattr(summary, "scene", None)
    return named if isinstance(named, str) else None


# ------------------------------------------------------------------------------------------ room walls, openings


def _intervals(geom: Any, sh: SharedWall) -> list[tuple[float, float]]:
    parts = getattr(geom, "geoms", [geom])
    out = []
    for g in parts:
        if g.geom_type != "LineString" or g.length <= 0:
            continue
        t = np.asarray(g.coords) @ sh.d
        out.append((float(t.min()), float(t.max())))
    return sorted(out)


def _openings(
    rooms: Sequence[Room], walls: Sequence[SharedWall], records: Mapping[str, ViewRecord], s: PlanSettings
) -> list[tuple[int, float, float, list[str]]]:
    """``(wall index, s0, s1, views)`` of each opening (module docstring, stage 7)."""
    from shapely.geometry import LineString, Point

    cache: dict[str, Any] = {}

    def visible(pid: str) -> Any:
        if pid not in cache:
            cache[pid] = as_polygon(records[pid].floor_polygon)
        return cache[pid]

    out = []
    for w, sh in enumerate(walls):
        crossings = []
        for side, r in enumerate(sh.rooms):
            far = sh.mid + (1 if side == 0 else -1) * (sh.thickness / 2 + MIN_DEPTH)
            for pid in rooms[r].views:
                if pid not in records:
                    continue
                floor = visible(pid)
                fars = _intervals(floor.intersection(wall_segment(sh, far)), sh)
                for s0, s1 in _intervals(floor.intersection(wall_segment(sh, sh.mid)), sh):
                    if any(min(s1, f1) > max(s0, f0) for f0, f1 in fars):
                        crossings.append((s0, s1, pid))
        merged: list[list[Any]] = []
        for s0, s1, pid in sorted(crossings):
            if merged and s0 <= merged[-1][1]:
                merged[-1][1] = max(merged[-1][1], s1)
                merged[-1][2].add(pid)
            else:
                merged.append([s0, s1, {pid}])
        centre = wall_segment(sh, sh.mid)
        for s0, s1, views in merged:
            if s1 - s0 < s.min_opening:
                continue
            for side, r in enumerate(sh.rooms):  # sight lines to the other room's cameras through the opening
                other = rooms[sh.rooms[1 - side]].views
                for pid in rooms[r].views:
                    if pid not in records:
                        continue
                    floor, c = visible(pid), records[pid].position[:2]
                    for q in other:
                        if q not in records or not floor.covers(Point(records[q].position[:2])):
                            continue
                        hit = LineString([c, records[q].position[:2]]).intersection(centre)
                        if hit.geom_type == "Point" and s0 <= float(np.asarray(hit.coords[0]) @ sh.d) <= s1:
                            views |= {pid, q}
            order = [v for r in sh.rooms for v in rooms[r].views if v in views]
            out.append((w, s0, s1, order))
    return out


def _joined(
    floor: Sequence[tuple[int, float, float, list[str]]],
    photo: Sequence[WallPhoto],
    rooms: Sequence[Room],
    walls: Sequence[SharedWall],
    s: PlanSettings,
) -> list[tuple[int, float, float, list[str], tuple[str, ...], float | None]]:
    """The openings of the two kinds of evidence per wall: each photometric interval at least ``min_opening`` long
    is one, with the views and the evidence of the floor crossings that overlap it (its extent is the pixels':
    a visible floor is a layout's coarse polygon, which often runs on along a wide passage to the wall's end); a
    floor crossing that overlaps none stands on its own, unless the images saw at least half of it closed."""
    out: list[list[Any]] = [
        [w, p.s0, p.s1, set(p.views), {"photometric"}, p.score]
        for w, wp in enumerate(photo)
        for p in wp.intervals
        if p.s1 - p.s0 >= s.min_opening
    ]
    for w, s0, s1, views in floor:
        hits = [o for o in out if o[0] == w and min(o[2], s1) > max(o[1], s0) and "photometric" in o[4]]
        for o in hits:
            o[3] |= set(views)
            o[4].add("floor")
        closed = sum(max(0.0, min(b, s1) - max(a, s0)) for a, b in photo[w].closed)
        if not hits and closed < 0.5 * (s1 - s0):
            out.append([w, s0, s1, set(views), {"floor"}, None])
    return [
        (w, s0, s1, [v for r in walls[w].rooms for v in rooms[r].views if v in views],
         tuple(e for e in ("floor", "photometric") if e in ev), None if sc is None else round(sc, 6))
        for w, s0, s1, views, ev, sc in sorted(out, key=lambda o: (o[0], o[1], o[2]))
    ]  # fmt: skip


def _room_walls(
    r: int, poly: Any, rooms: Sequence[Room], walls: Sequence[SharedWall], s: PlanSettings
) -> list[tuple[int | None, float, str, np.ndarray, float | None]]:
    """Per edge of room ``r``'s polygon: ``(shared wall index or None, length, confidence, outer line, from_deg)``."""
    pts = np.asarray(poly.exterior.coords)[:-1]
    cos_tol = math.cos(math.radians(s.angle_tol_deg))
    cos10 = math.cos(math.radians(10.0))
    out: list[tuple[int | None, float, str, np.ndarray, float | None]] = []
    for k in range(len(pts)):
        p, q = pts[k], pts[(k + 1) % len(pts)]
        length = float(np.linalg.norm(q - p))
        if length <= 1e-9:
            continue
        d = (q - p) / length
        n_out = np.array([d[1], -d[0]])
        mid = 0.5 * (p + q)
        hit = None
        for w, sh in enumerate(walls):
            if r not in sh.rooms:
                continue
            side = sh.rooms.index(r)
            n = sh.n if side == 0 else -sh.n
            face = sh.mid + (-1 if side == 0 else 1) * sh.thickness / 2
            t = float(mid @ sh.d)
            if n_out @ n >= cos_tol and abs(float(mid @ sh.n) - face) <= 0.02 and sh.lo - 0.01 <= t <= sh.hi + 0.01:
                hit = (w, "measured" if sh.measured[side] else "inferred")
                break
        if hit is not None:
            out.append((hit[0], length, hit[1], np.stack([p, q]), None))
            continue
        conf, from_deg = "assumed", None
        for wl in rooms[r].walls:
            ts, te = sorted((float(p @ wl.d), float(q @ wl.d)))
            ws = sorted(wl.seg @ wl.d)
            if n_out @ wl.n >= cos10 and abs(float(mid @ wl.n) - wl.offset) <= 0.15 and min(te, ws[1]) > max(ts, ws[0]):
                if conf != "measured":
                    conf = "measured" if wl.measured else "inferred"
                if wl.snapped and from_deg is None:
                    from_deg = wl.angle0
        line = np.stack([p, q]) + n_out * s.default_thickness / 2
        out.append((None, length, conf, line, from_deg))
    return out


def _final_polygon(poly: Any) -> Any:
    from shapely.geometry.polygon import orient

    simple = largest_part(poly.simplify(1e-4, preserve_topology=True))
    return orient(at_most_corners(simple if not simple.is_empty else poly, MAX_CORNERS), sign=1.0)


def build_plan(
    fused: Mapping[str, Any],
    records: Sequence[ViewRecord | Mapping[str, Any]],
    settings: PlanSettings | None = None,
    names: Mapping[str, str | None] | None = None,
    units: str = "m",
    evidence: ViewsEvidence | None = None,
) -> StoreyPlan:
    """The storey plan of a fused scene (module docstring).

    Args:
        fused: ``scene_layout.json``'s content (:func:`~layoutmvs.fusion.fuse.fuse_records`' ``scene``).
        records: the reconstruction's per-view records (before fusion: their own floor polygons and elements).
        settings: :class:`~layoutmvs.formats.plan.PlanSettings` (default: its defaults).
        names: each panorama's ``room`` (the pose file's), for the rooms' names.
        units: the scene's units, written with the plan.
        evidence: the panoramas (grey images and the records' poses) for the openings they show through a wall
            (:mod:`~layoutmvs.fusion.plan_openings`); ``None``: openings from the visible floors only (the plan's
            ``opening_sources`` says which).
    """
    # lazy: keeps this module free of shapely until it is needed
    from layoutmvs.formats.record_types import as_view_record

    s = settings or PlanSettings()
    names = names or {}
    recs = [as_view_record(r, f"record {i}") for i, r in enumerate(records)]
    by_id = {r.pano_id: r for r in recs}
    match_tol = float(fused.get("settings", {}).get("tol", 0.1)) + 0.05
    rooms = parse_rooms(fused, by_id, match_tol)
    a = manhattan(rooms, s.manhattan_tol_deg) if s.manhattan else None
    if s.merge_open_plan:
        rooms = merge_rooms(rooms, by_id, s)
    partition(rooms, by_id, s)
    rooms = [r for r in rooms if not r.poly.is_empty]
    shared = shared_walls(rooms, s)
    pool_thickness(shared)
    fit_faces(rooms, shared, s)
    resolve_overlaps(rooms)
    polys = [_final_polygon(r.poly) if not r.poly.is_empty else r.poly for r in rooms]
    keep = [i for i in range(len(rooms)) if not polys[i].is_empty and polys[i].area >= SLIVER]
    keep.sort(key=lambda i: (-round(polys[i].area, 9), polys[i].centroid.x, polys[i].centroid.y))
    rid = {i: f"R{k + 1}" for k, i in enumerate(keep)}
    shared_kept = [
        (w, sh) for w, sh in enumerate(shared) if sh.rooms[0] in rid and sh.rooms[1] in rid
    ]  # fmt: skip
    shared_kept.sort(key=lambda x: (sorted(int(rid[r][1:]) for r in x[1].rooms), x[1].lo))
    wid = {w: f"W{k + 1}" for k, (w, _) in enumerate(shared_kept)}
    plan_walls = [
        PlanWall(wid[w], tuple(sorted((rid[x] for x in sh.rooms), key=lambda t: int(t[1:]))),
                 (tuple(sh.point(sh.mid, sh.lo)), tuple(sh.point(sh.mid, sh.hi))), float(sh.thickness), sh.source)
        for w, sh in shared_kept
    ]  # fmt: skip
    snaps = [
        ManhattanSnap(wid[w], round(sh.angle0, 6), round(angle_deg(sh.d), 6))
        for w, sh in shared_kept
        if sh.snapped and abs(mod90_diff(sh.angle0, angle_deg(sh.d))) > 1e-9
    ]
    plan_rooms = []
    for i in keep:
        room, poly = rooms[i], polys[i]
        per_wall: dict[str, list[Any]] = {}
        for w, length, conf, line, from_deg in _room_walls(i, poly, rooms, shared, s):
            if w is None or w not in wid:
                key = f"W{len(plan_walls) + 1}"
                plan_walls.append(
                    PlanWall(key, (rid[i],), (tuple(line[0]), tuple(line[1])), s.default_thickness, "assumed")
                )
                if from_deg is not None:
                    snaps.append(ManhattanSnap(key, round(from_deg, 6), round(angle_deg(line[1] - line[0]), 6)))
            else:
                key = wid[w]
            entry = per_wall.setdefault(key, [0.0, "assumed"])
            entry[0] += length
            entry[1] = min(entry[1], conf, key=("measured", "inferred", "assumed").index)
        labels = {names.get(v) for v in room.views}
        name = labels.pop() if len(labels) == 1 else None
        fz, cz = float(room.floor_z), float(room.ceiling_z)
        plan_rooms.append(
            PlanRoom(
                rid[i], name if isinstance(name, str) and name else None, tuple(room.source),
                tuple((float(x), float(y)) for x, y in list(poly.exterior.coords)[:-1]), float(poly.area),
                float(poly.length), fz, cz, cz - fz, tuple(room.views),
                tuple(RoomWall(k, float(v[0]), v[1]) for k, v in per_wall.items()),
            )
        )  # fmt: skip
    openings: list[PlanOpening] = []
    kept_shared = [sh for _, sh in shared_kept]
    photo = [WallPhoto([], []) for _ in kept_shared]
    if evidence is not None:
        tops = []
        for sh in kept_shared:
            low = min(rooms[r].ceiling_z for r in sh.rooms)
            a, b = (door_band_top(rooms[r].floor_z, low, units == "m") for r in sh.rooms)
            tops.append((a, b))
        photo = photometric_walls(kept_shared, rooms, evidence, tops)
    found = _joined(_openings(rooms, kept_shared, by_id, s), photo, rooms, kept_shared, s)
    for w, s0, s1, views, ev, score in found:
        sh = kept_shared[w]
        width = float(s1 - s0)
        c = sh.point(sh.mid, 0.5 * (s0 + s1))
        wall = plan_walls[w]
        openings.append(
            PlanOpening(f"O{len(openings) + 1}", wall.id, (wall.rooms[0], wall.rooms[-1]), (float(c[0]), float(c[1])),
                        width, "passage" if width > s.passage_width else "door", tuple(views), ev, score)
        )  # fmt: skip
    dirs = None if a is None else (round(a, 6), round(a + 90.0, 6))
    sources = ("floor", "photometric") if evidence is not None else ("floor",)
    return StoreyPlan(units, s, dirs, tuple(snaps), tuple(plan_rooms), tuple(plan_walls), tuple(openings), sources)
