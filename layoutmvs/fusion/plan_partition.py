"""The geometry of the storey plan (:mod:`layoutmvs.fusion.plan` says what each stage does): fused walls and rooms,
the Manhattan snap, facing walls, the open-plan merge, the partition, shared walls and fitting the rooms to them.
Polygons are shapely's, on a 1 micrometre grid (:func:`~layoutmvs.fusion.polygons.as_polygon`)."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from layoutmvs.formats.plan import PlanSettings
from layoutmvs.formats.record_types import ViewRecord

from .polygons import as_polygon, components, largest_part

GAP_TOL = 0.05  # the margin of a room filled out to its face
CROSS_TOL = 0.25  # two facing walls' faces may cross by this much (per-view errors) and still be a wall between
MIN_WALL_OVERLAP = 0.25
SLIVER = 0.01
THIN = 0.005
MIN_DEPTH = 0.1
MIN_MEASURED = 0.02
EXTENT_TOL = 0.1
REFINE_DEG = 1.0  # the dominant direction: the mean of the angles within this of the histogram's peak
POOL_MIN = 3  # measured shared walls needed for the storey's pooled thickness
POOL_DEV = 0.04  # a measured gap farther than this (and 3 robust sigmas) from the pooled one keeps its own


@dataclass
class Wall:
    n: np.ndarray  # (2,) unit normal, out of the room
    seg: np.ndarray  # (2, 2) the stretch seen
    measured: bool
    angle0: float  # the direction's angle before any snap (degrees, mod 180)
    snapped: bool = False
    views: int = 1  # how many views saw it

    @property
    def d(self) -> np.ndarray:
        return np.array([-self.n[1], self.n[0]])

    @property
    def offset(self) -> float:
        return float(self.seg.mean(axis=0) @ self.n)


@dataclass
class Room:
    poly: Any
    views: list[str]
    source: list[str]
    floor_z: float
    ceiling_z: float
    walls: list[Wall] = field(default_factory=list)


@dataclass
class SharedWall:
    rooms: tuple[int, int]
    n: np.ndarray  # from rooms[0] towards rooms[1]
    mid: float
    lo: float
    hi: float
    thickness: float
    source: str
    faces: tuple[float, float]  # the two rooms' fused faces (offsets along n)
    measured: tuple[bool, bool]
    angle0: float
    snapped: bool

    @property
    def d(self) -> np.ndarray:
        return np.array([-self.n[1], self.n[0]])

    def point(self, off: float, s: float) -> np.ndarray:
        return np.asarray(self.n * off + self.d * s)


def angle_deg(d: np.ndarray) -> float:
    return math.degrees(math.atan2(float(d[1]), float(d[0]))) % 180.0


def rotate(v: np.ndarray, deg: float) -> np.ndarray:
    c, s = math.cos(math.radians(deg)), math.sin(math.radians(deg))
    return np.array([c * v[0] - s * v[1], s * v[0] + c * v[1]])


def mod90_diff(a: float, b: float) -> float:
    """Signed ``b - a`` mod 90, in [-45, 45)."""
    return (b - a + 45.0) % 90.0 - 45.0


def parse_rooms(fused: Mapping[str, Any], records: Mapping[str, ViewRecord], match_tol: float) -> list[Room]:
    rooms = []
    cos10 = math.cos(math.radians(10.0))
    for r in fused["rooms"]:
        walls = []
        for w in r.get("walls", []):
            n = np.asarray(w["normal"], dtype=np.float64)[:2]
            n = n / max(float(np.linalg.norm(n)), 1e-12)
            measured = False
            for pid in w.get("views", []):
                rec = records.get(pid)
                for el in rec.elements[2:] if rec is not None else ():
                    ne = np.asarray(el.normal[:2], dtype=np.float64)
                    if (
                        float(ne @ n) >= cos10 * max(float(np.linalg.norm(ne)), 1e-12)
                        and abs(el.distance - w["distance"]) <= match_tol
                    ):
                        measured = measured or bool(el.measured)
            seg = np.asarray(w["segment"], dtype=np.float64)
            angle = angle_deg(np.array([-n[1], n[0]]))
            walls.append(Wall(n, seg, measured, angle, views=max(len(w.get("views", [])), 1)))
        poly = as_polygon(r["floor_polygon"])
        rooms.append(Room(poly, list(r["views"]), [str(r["id"])], float(r["floor_z"]), float(r["ceiling_z"]), walls))
    return rooms


# --------------------------------------------------------------------------------------------------- manhattan


def dominant_direction(rooms: Sequence[Room], tol: float) -> float | None:
    ang = np.array([w.angle0 % 90.0 for r in rooms for w in r.walls])
    wt = np.array([float(np.linalg.norm(w.seg[1] - w.seg[0])) for r in rooms for w in r.walls])
    if not len(ang) or wt.sum() <= 0:
        return None
    cand = np.arange(0.0, 90.0, 0.25)
    dist = np.abs((ang[None, :] - cand[:, None] + 45.0) % 90.0 - 45.0)
    score = (wt[None, :] * np.clip(1.0 - dist / max(tol, 1e-6), 0.0, None)).sum(axis=1)
    a = float(cand[int(np.argmax(score))])
    near = np.abs((ang - a + 45.0) % 90.0 - 45.0) <= min(tol, REFINE_DEG)
    z = (wt[near] * np.exp(1j * np.radians(4.0 * ang[near]))).sum()
    return round(float(math.degrees(np.angle(z)) / 4.0), 6) % 90.0


def reline(pts: np.ndarray, lines: Sequence[tuple[np.ndarray, np.ndarray]]) -> np.ndarray:
    """Corners of the polygon whose edge ``k`` lies on line ``lines[k]`` = (point, unit direction): consecutive
    lines intersected; nearly parallel ones give the old corner projected on each (a jog, or one corner)."""
    out = []
    n = len(pts)
    for k in range(n):
        (p0, d0), (p1, d1) = lines[k - 1], lines[k]
        cross = d0[0] * d1[1] - d0[1] * d1[0]
        if abs(cross) > 1e-3:
            t = ((p1 - p0)[0] * d1[1] - (p1 - p0)[1] * d1[0]) / cross
            out.append(p0 + t * d0)
            continue
        q0 = p0 + ((pts[k] - p0) @ d0) * d0
        q1 = p1 + ((pts[k] - p1) @ d1) * d1
        out.append(q0)
        if np.linalg.norm(q1 - q0) > 1e-9:
            out.append(q1)
    return np.asarray(out)


def snap_polygon(poly: Any, a: float, tol: float) -> Any:
    """``poly`` with each edge within ``tol`` of the directions ``a``, ``a + 90`` rotated onto it about its
    midpoint (corners re-intersected); ``poly`` itself when that is not a simple polygon of about its area."""
    from shapely.errors import GEOSException
    from shapely.geometry import Polygon

    pts = np.asarray(poly.exterior.coords)[:-1]
    lines = []
    for k in range(len(pts)):
        p, q = pts[k], pts[(k + 1) % len(pts)]
        d = (q - p) / max(float(np.linalg.norm(q - p)), 1e-12)
        delta = mod90_diff(angle_deg(d), a)
        mid = 0.5 * (p + q)
        lines.append((mid, rotate(d, delta) if abs(delta) <= tol else d))
    try:
        corners = reline(pts, lines)
        if not Polygon(corners).is_valid:
            return poly
        out = as_polygon(corners)
    except (ValueError, ArithmeticError, GEOSException):
        return poly
    grown = out.bounds[0] < poly.bounds[0] - 1 or out.bounds[1] < poly.bounds[1] - 1
    grown = grown or out.bounds[2] > poly.bounds[2] + 1 or out.bounds[3] > poly.bounds[3] + 1
    return out if abs(out.area - poly.area) <= 0.2 * poly.area and not grown else poly


def manhattan(rooms: list[Room], tol: float) -> float | None:
    a = dominant_direction(rooms, tol)
    if a is None:
        return None
    for r in rooms:
        for w in r.walls:
            delta = mod90_diff(w.angle0, a)
            if abs(delta) <= tol and abs(delta) > 1e-9:
                mid = w.seg.mean(axis=0)
                w.seg = np.stack([mid + rotate(p - mid, delta) for p in w.seg])
                w.n = rotate(w.n, delta)
                w.snapped = True
        r.poly = snap_polygon(r.poly, a, tol)
    return a


# ------------------------------------------------------------------------------------------------ facing walls


def facing(a: Wall, b: Wall, cos_tol: float, max_t: float) -> tuple[float, float, float, float] | None:
    """``(gap, overlap, lo, hi)`` when ``b`` (another room's) faces ``a`` across at most ``max_t``, else None."""
    if float(a.n @ b.n) > -cos_tol:
        return None
    n = a.n - b.n
    n = n / np.linalg.norm(n)
    gap = float(b.seg.mean(axis=0) @ n - a.seg.mean(axis=0) @ n)
    if not (-CROSS_TOL <= gap <= max_t):
        return None
    d = np.array([-n[1], n[0]])
    ta, tb = a.seg @ d, b.seg @ d
    lo, hi = max(ta.min(), tb.min()), min(ta.max(), tb.max())
    if hi - lo < MIN_WALL_OVERLAP:
        return None
    return gap, float(hi - lo), float(lo), float(hi)


def support(a: Wall, b: Wall, f: tuple[float, float, float, float]) -> float:
    """How well a facing pair is seen: the length of their overlap times the views that saw either."""
    return f[1] * (a.views + b.views)


def facing_pairs(ri: Room, rj: Room, s: PlanSettings) -> list[tuple[Wall, Wall, tuple[float, float, float, float]]]:
    cos_tol = math.cos(math.radians(s.angle_tol_deg))
    out = []
    for a in ri.walls:
        for b in rj.walls:
            f = facing(a, b, cos_tol, s.max_thickness)
            if f is not None:
                out.append((a, b, f))
    return out


def merge_rooms(rooms: list[Room], records: Mapping[str, ViewRecord], s: PlanSettings) -> list[Room]:
    import shapely

    floors, owner = [], []
    for i, r in enumerate(rooms):
        for pid in r.views:
            if pid in records:
                floors.append(as_polygon(records[pid].floor_polygon))
                owner.append(i)
    close: set[tuple[int, int]] = set()
    if floors:
        tree = shapely.STRtree(floors)
        for u, v in zip(*tree.query(floors, predicate="intersects"), strict=True):
            i, j = owner[u], owner[v]
            if i < j and floors[u].intersection(floors[v]).area >= s.merge_overlap * min(
                floors[u].area, floors[v].area
            ):
                close.add((i, j))
    for i in range(len(rooms)):
        for j in range(i + 1, len(rooms)):
            small = min(rooms[i].poly.area, rooms[j].poly.area)
            if (
                not apart(rooms[i].poly, rooms[j].poly, 0.0)
                and small > 0
                and rooms[i].poly.intersection(rooms[j].poly).area >= 0.5 * small
            ):
                close.add((i, j))
    pairs = sorted(
        (i, j) for i, j in close if not facing_pairs(rooms[i], rooms[j], s) and not facing_pairs(rooms[j], rooms[i], s)
    )
    label = components(len(rooms), pairs)
    out = []
    for g in sorted(set(label), key=label.index):
        members = [rooms[i] for i in range(len(rooms)) if label[i] == g]
        if len(members) == 1:
            out.append(members[0])
            continue
        w = np.array([max(len(m.views), 1) for m in members], dtype=np.float64)
        union = clean(shapely.union_all([m.poly for m in members], grid_size=1e-6))
        out.append(
            Room(
                union,
                [v for m in members for v in m.views],
                [x for m in members for x in m.source],
                float(np.average([m.floor_z for m in members], weights=w)),
                float(np.average([m.ceiling_z for m in members], weights=w)),
                [x for m in members for x in m.walls],
            )
        )
    return out


# --------------------------------------------------------------------------------------------------- partition


def apart(a: Any, b: Any, margin: float) -> bool:
    """Whether ``a`` or ``b`` is empty or their bounding boxes are more than ``margin`` apart."""
    if a.is_empty or b.is_empty:
        return True
    (ax0, ay0, ax1, ay1), (bx0, by0, bx1, by1) = a.bounds, b.bounds
    return bool(ax0 > bx1 + margin or bx0 > ax1 + margin or ay0 > by1 + margin or by0 > ay1 + margin)


def areal(geom: Any) -> Any:
    """The polygonal part of ``geom`` (an intersection of polygons can hold lines and points beside its area,
    which GEOS refuses in a further overlay: "mixed-dimension"); an empty polygon when it has none."""
    import shapely
    from shapely.geometry import Polygon

    if geom.geom_type in ("Polygon", "MultiPolygon"):
        return geom
    parts = [g for g in getattr(geom, "geoms", ()) if g.geom_type in ("Polygon", "MultiPolygon") and not g.is_empty]
    return shapely.union_all(parts) if parts else Polygon()


def clean(geom: Any) -> Any:
    from shapely.geometry import Polygon

    part = largest_part(geom)
    if not part.is_empty:  # an opening (erode, dilate) by THIN drops slivers and spikes thinner than 2 THIN
        part = largest_part(part.buffer(-THIN, join_style="mitre").buffer(THIN, join_style="mitre"))
    if part.is_empty or part.area < SLIVER:
        return Polygon()
    return as_polygon(np.asarray(part.exterior.coords))


def half_plane(n: np.ndarray, off: float, keep_below: bool, box: Any) -> Any:
    """The half-plane ``n . p <= off`` (``keep_below``) or ``>= off``, clipped to a box around everything."""
    from shapely.geometry import Polygon

    d = np.array([-n[1], n[0]])
    c = np.array(box.centroid.coords[0])
    big = 2.0 * max(box.bounds[2] - box.bounds[0], box.bounds[3] - box.bounds[1]) + 10.0
    base = c + n * (off - float(c @ n))
    far = -big if keep_below else big
    pts = [base - d * big, base + d * big, base + d * big + n * far, base - d * big + n * far]
    return Polygon(pts)


def cameras(views: Sequence[str], records: Mapping[str, ViewRecord]) -> list[np.ndarray]:
    return [np.asarray(records[v].position[:2], dtype=np.float64) for v in views if v in records]


def partition(rooms: list[Room], records: Mapping[str, ViewRecord], s: PlanSettings) -> None:
    import shapely
    from shapely.geometry import Point

    box = shapely.union_all([r.poly for r in rooms if not r.poly.is_empty]).envelope
    for i in range(len(rooms)):
        for j in range(i + 1, len(rooms)):
            ri, rj = rooms[i], rooms[j]
            if apart(ri.poly, rj.poly, 0.0):
                continue
            ov = areal(ri.poly.intersection(rj.poly))
            if ov.area <= 1e-9:
                continue
            cands = [(a.n, a, b, f) for a, b, f in facing_pairs(ri, rj, s)]
            if cands:
                _, a, b, f = max(cands, key=lambda c: support(c[1], c[2], c[3]))
                n = (a.n - b.n) / np.linalg.norm(a.n - b.n)
                mid = 0.5 * float(a.seg.mean(axis=0) @ n + b.seg.mean(axis=0) @ n)
                ri.poly = clean(
                    ri.poly.difference(areal(ov.intersection(half_plane(n, mid, False, box))), grid_size=1e-6)
                )
                rj.poly = clean(
                    rj.poly.difference(areal(ov.intersection(half_plane(n, mid, True, box))), grid_size=1e-6)
                )
                continue
            ci = sum(ov.covers(Point(c)) for c in cameras(ri.views, records))
            cj = sum(ov.covers(Point(c)) for c in cameras(rj.views, records))
            if ci == cj:
                rp = ov.representative_point()
                di = min((rp.distance(Point(c)) for c in cameras(ri.views, records)), default=math.inf)
                dj = min((rp.distance(Point(c)) for c in cameras(rj.views, records)), default=math.inf)
                ci, cj = int(di <= dj), int(dj < di)
            loser = rj if ci >= cj else ri
            loser.poly = clean(loser.poly.difference(ov, grid_size=1e-6))


def resolve_overlaps(rooms: list[Room]) -> None:
    """Whatever still overlaps is taken from the room later in order."""
    for i in range(len(rooms)):
        for j in range(i + 1, len(rooms)):
            a, b = rooms[i].poly, rooms[j].poly
            if not apart(a, b, 0.0) and a.intersection(b).area > 0:
                rooms[j].poly = clean(b.difference(a, grid_size=1e-6))


# ------------------------------------------------------------------------------------------------ shared walls


def shared_walls(rooms: list[Room], s: PlanSettings) -> list[SharedWall]:
    out = []
    for i in range(len(rooms)):
        for j in range(i + 1, len(rooms)):
            if apart(rooms[i].poly, rooms[j].poly, s.max_thickness + 1.0):
                continue
            cands = facing_pairs(rooms[i], rooms[j], s)
            used = [False] * len(cands)
            for k in sorted(range(len(cands)), key=lambda k: -support(*cands[k])):
                if used[k]:
                    continue
                a, b, (gap, _, lo, hi) = cands[k]
                n = (a.n - b.n) / np.linalg.norm(a.n - b.n)
                fa, fb = float(a.seg.mean(axis=0) @ n), float(b.seg.mean(axis=0) @ n)
                group = []
                for q, (a2, b2, f2) in enumerate(cands):
                    m2 = (a2.n - b2.n) / np.linalg.norm(a2.n - b2.n)
                    if used[q] or float(m2 @ n) < math.cos(math.radians(s.angle_tol_deg)):
                        continue
                    if (
                        abs(float(a2.seg.mean(axis=0) @ n) - fa) <= EXTENT_TOL
                        and abs(float(b2.seg.mean(axis=0) @ n) - fb) <= EXTENT_TOL
                    ):
                        used[q] = True
                        group.append(f2)
                lo, hi = min(f[2] for f in group), max(f[3] for f in group)
                for q, (a2, b2, f2) in enumerate(cands):  # one wall per stretch: the others there are outvoted
                    m2 = (a2.n - b2.n) / np.linalg.norm(a2.n - b2.n)
                    if float(m2 @ n) >= math.cos(math.radians(s.angle_tol_deg)) and min(hi, f2[3]) > max(lo, f2[2]):
                        used[q] = True
                both = a.measured and b.measured and gap >= MIN_MEASURED
                t = gap if both else s.default_thickness
                mid = 0.5 * (fa + fb)
                if a.measured != b.measured:  # one face measured: it stays, the other room is fitted to it
                    mid = fa + t / 2 if a.measured else fb - t / 2
                sh = SharedWall(
                    (i, j), n, mid, lo, hi, t, "measured" if both else "assumed",
                    (fa, fb), (a.measured, b.measured), a.angle0, a.snapped or b.snapped,
                )  # fmt: skip
                if near_wall(rooms[i].poly, sh) and near_wall(rooms[j].poly, sh):
                    out.append(sh)
    return out


def _weighted_median(x: np.ndarray, w: np.ndarray) -> float:
    order = np.argsort(x, kind="stable")
    x, c = x[order], np.cumsum(w[order])
    return float(x[int(np.searchsorted(c, 0.5 * c[-1]))])


def pool_thickness(walls: Sequence[SharedWall]) -> float | None:
    """The storey's thickness from its measured shared walls, given to those that agree with it.

    A measured gap is the difference of two faces, each a few centimetres off (the per-view walls' errors), so one
    wall's gap is noisier than the spread of real partition thicknesses. With at least ``POOL_MIN`` measured walls
    the pooled thickness is the median of their gaps weighted by their extents; every measured wall within
    ``max(POOL_DEV, 3 * 1.4826 * MAD)`` of it takes it (``source`` ``"pooled"``; its centre line stays midway between
    its faces), the others keep their own gap. Walls not measured keep ``default_thickness``. Returns the pooled
    thickness (``None``: too few measured walls)."""
    measured = [sh for sh in walls if sh.source == "measured"]
    if len(measured) < POOL_MIN:
        return None
    gaps = np.array([sh.thickness for sh in measured])
    w = np.array([max(sh.hi - sh.lo, 1e-6) for sh in measured])
    t = _weighted_median(gaps, w)
    dev = max(POOL_DEV, 3.0 * 1.4826 * _weighted_median(np.abs(gaps - t), w))
    for sh in measured:
        if abs(sh.thickness - t) <= dev:
            sh.thickness, sh.source = t, "pooled"
    return t


def wall_segment(sh: SharedWall, off: float) -> Any:
    from shapely.geometry import LineString

    return LineString([sh.point(off, sh.lo), sh.point(off, sh.hi)])


def near_wall(poly: Any, sh: SharedWall) -> bool:
    return bool(poly.distance(wall_segment(sh, sh.mid)) <= sh.thickness / 2 + 0.1)


def wall_band(sh: SharedWall, o0: float, o1: float, margin: float = 0.0) -> Any:
    from shapely.geometry import Polygon

    lo, hi = sh.lo - margin, sh.hi + margin
    return Polygon([sh.point(o0, lo), sh.point(o0, hi), sh.point(o1, hi), sh.point(o1, lo)])


def fit_faces(rooms: list[Room], walls: Sequence[SharedWall], s: PlanSettings) -> None:
    """Each room cut back to its face of each shared wall over the wall's extent (and ``EXTENT_TOL`` beyond its
    ends), or filled out to it where the room lies (the room moved across the gap, clipped to the extent)."""
    from shapely import affinity

    reach = s.max_thickness + GAP_TOL
    for sh in walls:
        for side, r in enumerate(sh.rooms):
            sign = 1.0 if side == 0 else -1.0  # sign * n points out of this room, towards the other
            face = sh.mid - sign * sh.thickness / 2
            own = sh.faces[side]
            poly = rooms[r].poly.difference(wall_band(sh, face, sh.mid + sign * reach, EXTENT_TOL), grid_size=1e-6)
            gap = sign * (face - own)
            if gap > 0:
                moved = affinity.translate(rooms[r].poly, *(sign * sh.n * (gap + GAP_TOL)))
                fill = areal(wall_band(sh, own - sign * GAP_TOL, face).intersection(moved, grid_size=1e-6))
                poly = poly.union(fill, grid_size=1e-6)
            rooms[r].poly = clean(poly)
