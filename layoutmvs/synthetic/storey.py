"""Multi-room storeys for the synthetic generator (``layoutmvs generate --storey``): the plan.

A storey is a pure function of a seeded :class:`numpy.random.Generator` and a :class:`StoreyConfig`:

* a rectilinear footprint (``rectangle``, ``L``, ``T`` or ``U``: a union of rectangles) is split
  recursively into rectangular cells by axis-aligned cuts (cells at least ``min_cell`` m a side);
* some neighbouring cells are merged into one open-plan room (an L-shaped living + kitchen, ...);
* now and then (``non_manhattan``) an outer corner of the footprint is cut by a skewed wall;
* inner walls (one thickness per storey) are centred on the cells' shared edges; every room face lies half
  that thickness inside its cells' edges, so the outer walls' inner face lies ``inner / 2`` inside the
  footprint's boundary and their centre line ``outer / 2`` beyond that face;
* doorways (a gap through the wall's whole thickness, below the door's top: a lintel above) and wide
  passages (full height) join neighbours: a random spanning tree over the adjacency plus a few extra
  pairs, so every room is reachable.

A room's polygon is its inner wall faces (counter-clockwise); the rooms never overlap. Units are metres,
floor at ``z = 0``; one floor, ceiling and camera height per storey.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import shapely
from shapely.geometry import LineString, Point, Polygon, box
from shapely.geometry.polygon import orient

from layoutmvs.formats.scene import Opening, Wall

__all__ = ["StoreyConfig", "StoreyWall", "StoreyOpening", "StoreyRoom", "Storey", "random_storey", "storey_cameras"]

FOOTPRINTS = ("rectangle", "L", "T", "U")


@dataclass
class StoreyConfig:
    """Settings of a storey (stored in ``Scene.metadata["storey"]["settings"]``).

    Attributes:
        rooms_min, rooms_max: true rooms per storey (open-plan spaces count once), inclusive.
        views_min, views_max: panoramas per room, inclusive (a small room may get fewer).
        thickness: range of the inner walls' thickness (m), one draw per storey.
        outer_thickness: range of the outer walls' thickness (m), one draw per storey.
        open_plan: probability, per room, of one more cell merged into an open-plan room.
        passage: probability that an opening is a wide passage (1.5-3 m, full height) rather than a door.
        extra_openings: probability of an opening between neighbours beyond the spanning tree.
        non_manhattan: probability of one skewed outer wall (a cut corner).
        door_height: range of the doors' top (m), one draw per storey.
        ceiling: range of the ceiling height (m).
        camera_height: range of the camera height (m), one draw per storey.
        clearance: cameras keep this far from the walls (m).
        room_area: range of the mean cell area (m^2) that sizes the footprint.
    """

    rooms_min: int = 3
    rooms_max: int = 12
    views_min: int = 1
    views_max: int = 4
    thickness: tuple[float, float] = (0.08, 0.25)
    outer_thickness: tuple[float, float] = (0.15, 0.35)
    open_plan: float = 0.15
    passage: float = 0.25
    extra_openings: float = 0.25
    non_manhattan: float = 0.15
    door_height: tuple[float, float] = (2.0, 2.1)
    ceiling: tuple[float, float] = (2.4, 3.0)
    camera_height: tuple[float, float] = (1.2, 1.7)
    clearance: float = 0.5
    room_area: tuple[float, float] = (9.0, 16.0)
    min_cell: float = 2.2

    def validate(self) -> None:
        if not 1 <= self.rooms_min <= self.rooms_max <= 40:
            raise ValueError(f"rooms: need 1 <= rooms_min <= rooms_max <= 40, got {self.rooms_min}, {self.rooms_max}")
        if not 1 <= self.views_min <= self.views_max <= 8:
            raise ValueError(
                f"views per room: need 1 <= views_min <= views_max <= 8, got {self.views_min}, {self.views_max}"
            )
        for name in ("thickness", "outer_thickness"):
            lo, hi = getattr(self, name)
            if not 0.02 <= lo <= hi <= 0.5:
                raise ValueError(f"{name}: need 0.02 <= min <= max <= 0.5 m, got {lo}, {hi}")
        for name in ("open_plan", "passage", "extra_openings", "non_manhattan"):
            p = getattr(self, name)
            if not 0.0 <= p <= 1.0:
                raise ValueError(f"{name}: a probability in [0, 1], got {p}")
        if not self.door_height[1] < self.ceiling[0]:
            raise ValueError(f"door_height: the doors' top {self.door_height[1]} must be below the ceiling")


@dataclass
class StoreyWall:
    """A straight wall: ``rooms`` (one id: an outer wall), centre ``line`` ``(2, 2)``, ``thickness`` (m)."""

    id: str
    rooms: tuple[str, ...]
    line: np.ndarray
    thickness: float

    def truth(self) -> Wall:
        return Wall(list(self.rooms), self.line.copy(), self.thickness, id=self.id)


@dataclass
class StoreyOpening:
    """A doorway or passage through wall ``wall`` between ``rooms``.

    Attributes:
        center: ``(2,)`` on the wall's centre line; ``direction``: ``(2,)`` unit vector along the wall.
        width: along the wall (m); ``thickness``: the wall's; ``top``: world z of the gap's top (a door's
            head, the ceiling for a passage).
    """

    id: str
    wall: str
    rooms: tuple[str, str]
    center: np.ndarray
    direction: np.ndarray
    width: float
    thickness: float
    kind: str
    top: float

    def gap(self, extra: float = 0.0) -> Polygon:
        """The gap's footprint: ``width`` along the wall, ``thickness + 2 extra`` across it."""
        d = self.direction
        n = np.array([-d[1], d[0]])
        hw, ht = self.width / 2, self.thickness / 2 + extra
        c = self.center
        return Polygon([c - hw * d - ht * n, c + hw * d - ht * n, c + hw * d + ht * n, c - hw * d + ht * n])

    def segment(self) -> np.ndarray:
        """``(2, 2)`` the gap's extent on the centre line."""
        return np.stack([self.center - self.width / 2 * self.direction, self.center + self.width / 2 * self.direction])

    def truth(self) -> Opening:
        return Opening(list(self.rooms), self.center.copy(), self.width, self.kind, id=self.id, wall=self.wall)


@dataclass
class StoreyRoom:
    """A true room: ``id``, ``polygon`` ``(N, 2)`` counter-clockwise inner wall faces, the ``cells`` merged."""

    id: str
    polygon: np.ndarray
    cells: list[int]


@dataclass
class Storey:
    """A storey's plan (see the module docstring)."""

    rooms: list[StoreyRoom]
    walls: list[StoreyWall]
    openings: list[StoreyOpening]
    floor_z: float
    ceiling_z: float
    footprint: str
    skewed: bool
    thickness: float
    outer_thickness: float
    door_height: float
    metadata: dict[str, Any] = field(default_factory=dict)

    def room_index(self, room_id: str) -> int:
        for i, r in enumerate(self.rooms):
            if r.id == room_id:
                return i
        raise KeyError(f"room {room_id!r} is not in the storey")

    def free_space(self) -> Polygon:
        """Where a horizontal ray can travel below the doors' top: the rooms and every opening's gap."""
        parts = [Polygon(r.polygon) for r in self.rooms] + [o.gap(extra=0.01) for o in self.openings]
        free = shapely.unary_union(parts)
        if not isinstance(free, Polygon):
            raise RuntimeError("storey: the rooms and openings are not one connected space")
        return orient(free, 1.0)


def _round(p: Polygon) -> Polygon:
    return shapely.set_precision(p, 1e-6)


def _footprint_pieces(rng: np.random.Generator, shape: str, area: float) -> list[Polygon]:
    """Rectangles whose union is the footprint (touching along whole edges), scaled to about ``area``."""
    a = rng.uniform(1.0, 1.7)
    W, D = float(a), 1.0
    pieces: list[tuple[float, float, float, float]]
    if shape == "rectangle":
        pieces = [(0.0, 0.0, W, D)]
    elif shape == "L":
        d1, w1 = D * rng.uniform(0.45, 0.7), W * rng.uniform(0.4, 0.65)
        pieces = [(0.0, 0.0, W, d1), (0.0, d1, w1, D)]
    elif shape == "T":
        d1, w1 = D * rng.uniform(0.5, 0.7), W * rng.uniform(0.35, 0.55)
        x0 = (W - w1) * rng.uniform(0.3, 0.7)
        pieces = [(0.0, 0.0, W, d1), (x0, d1, x0 + w1, D)]
    else:  # U
        d1, w1, w2 = D * rng.uniform(0.45, 0.65), W * rng.uniform(0.28, 0.38), W * rng.uniform(0.28, 0.38)
        pieces = [(0.0, 0.0, W, d1), (0.0, d1, w1, D), (W - w2, d1, W, D)]
    total = sum((x1 - x0) * (y1 - y0) for x0, y0, x1, y1 in pieces)
    k = math.sqrt(area / total)
    return [box(*(round(float(v) * k, 2) for v in p)) for p in pieces]


def _split_cells(rng: np.random.Generator, pieces: list[Polygon], n: int, min_cell: float) -> list[Polygon] | None:
    """Split the largest splittable cells along their longer side until there are ``n`` (``None``: cannot)."""
    cells = list(pieces)
    while len(cells) < n:
        sizes = []
        for c in cells:
            x0, y0, x1, y1 = c.bounds
            sizes.append((x1 - x0, y1 - y0))
        ok = [i for i, (w, h) in enumerate(sizes) if max(w, h) >= 2 * min_cell]
        if not ok:
            return None
        areas = np.array([sizes[i][0] * sizes[i][1] for i in ok])
        i = ok[int(rng.choice(len(ok), p=areas / areas.sum()))]
        x0, y0, x1, y1 = cells[i].bounds
        w, h = sizes[i]
        if w >= 2 * min_cell and h >= 2 * min_cell:
            along_x = w > h if abs(w - h) > 0.5 else bool(rng.random() < 0.5)
        else:
            along_x = w >= 2 * min_cell
        lo, hi = (x0, x1) if along_x else (y0, y1)
        cut = _aligned_cut(rng, lo, hi, [v for c in cells for v in c.bounds[0 if along_x else 1 :: 2]], min_cell)
        if cut is None:
            return None
        if along_x:
            new = [box(x0, y0, cut, y1), box(cut, y0, x1, y1)]
        else:
            new = [box(x0, y0, x1, cut), box(x0, cut, x1, y1)]
        cells[i : i + 1] = new
    return cells


def _aligned_cut(rng: np.random.Generator, lo: float, hi: float, coords: list[float], min_cell: float) -> float | None:
    """A cut in ``(lo, hi)`` leaving ``min_cell`` each side that is either one of ``coords`` (walls line up) or
    at least 0.4 m from all of them (no sliver of wall between two near cuts); ``None`` when none is found."""
    size = hi - lo
    for _ in range(20):
        cut = round(float(lo + rng.uniform(max(min_cell, 0.35 * size), min(size - min_cell, 0.65 * size))), 2)
        near = [c for c in coords if abs(c - cut) < 0.4]
        if near:
            cut = min(near, key=lambda c: abs(c - cut))
        if (
            cut - lo >= min_cell - 1e-9
            and hi - cut >= min_cell - 1e-9
            and all(c == cut or abs(c - cut) >= 0.4 for c in coords)
        ):
            return cut
    return None


def _segments(geom: Any) -> list[np.ndarray]:
    """Maximal straight ``(2, 2)`` segments of a (multi) line geometry of positive length."""
    if geom.is_empty:
        return []
    lines = shapely.line_merge(
        shapely.union_all([g for g in shapely.get_parts(geom) if g.geom_type.endswith("String")])
    )
    out: list[np.ndarray] = []
    for line in shapely.get_parts(lines):
        pts = np.asarray(line.coords)
        start = pts[0]
        for k in range(1, len(pts)):
            last = k == len(pts) - 1
            if not last:
                e1, e2 = pts[k] - start, pts[k + 1] - pts[k]
                cross = e1[0] * e2[1] - e1[1] * e2[0]
                if abs(cross) <= 1e-9 * (np.linalg.norm(e1) * np.linalg.norm(e2) + 1e-12) and e1 @ e2 > 0:
                    continue
            if np.linalg.norm(pts[k] - start) > 1e-3:
                out.append(np.stack([start, pts[k]]))
            start = pts[k]
    return out


def _clean_polygon(p: Any) -> np.ndarray | None:
    """``(N, 2)`` counter-clockwise corners of a polygon without holes, collinear corners removed."""
    if not isinstance(p, Polygon) or p.interiors or p.is_empty:
        return None
    pts = np.asarray(orient(p, 1.0).exterior.coords)[:-1]
    keep = []
    n = len(pts)
    for i in range(n):
        a, b, c = pts[i - 1], pts[i], pts[(i + 1) % n]
        e1, e2 = b - a, c - b
        if abs(e1[0] * e2[1] - e1[1] * e2[0]) > 1e-9 and np.linalg.norm(e1) > 1e-6:
            keep.append(b)
    if len(keep) < 3:
        return None
    out = np.round(np.array(keep), 9)
    # start at the lowest-leftmost corner so the order does not depend on shapely's
    k = int(np.lexsort((out[:, 0], out[:, 1]))[0])
    return np.roll(out, -k, axis=0)


def _skew_corner(rng: np.random.Generator, footprint: Polygon, cells: list[Polygon]) -> Polygon | None:
    """A triangle cutting one convex outer corner of the footprint inside a single cell (or ``None``)."""
    pts = np.asarray(orient(footprint, 1.0).exterior.coords)[:-1]
    order = rng.permutation(len(pts))
    for k in order:
        a, b, c = pts[k - 1], pts[k], pts[(k + 1) % len(pts)]
        e1, e2 = b - a, c - b
        if e1[0] * e2[1] - e1[1] * e2[0] <= 0:  # concave
            continue
        owner = [i for i, cell in enumerate(cells) if cell.distance(Point(b)) < 1e-6]
        if len(owner) != 1:
            continue
        x0, y0, x1, y1 = cells[owner[0]].bounds
        lim = min(x1 - x0, y1 - y0) - 1.2
        if lim < 0.6:
            continue
        u1, u2 = -e1 / np.linalg.norm(e1), e2 / np.linalg.norm(e2)
        l1, l2 = rng.uniform(0.6, lim), rng.uniform(0.6, lim)
        return Polygon([b, b + l1 * u1, b + l2 * u2])
    return None


def random_storey(rng: np.random.Generator, config: StoreyConfig | None = None, tries: int = 50) -> Storey:
    """Draw a storey (see the module docstring); ``RuntimeError`` if ``tries`` draws all fail."""
    config = config or StoreyConfig()
    config.validate()
    for _ in range(tries):
        storey = _try_storey(rng, config)
        if storey is not None:
            return storey
    raise RuntimeError(f"storey: could not draw a storey in {tries} tries")


def _try_storey(rng: np.random.Generator, cfg: StoreyConfig) -> Storey | None:
    n_rooms = int(rng.integers(cfg.rooms_min, cfg.rooms_max + 1))
    n_merge = int((rng.random(n_rooms) < cfg.open_plan).sum()) if n_rooms > 1 else 0
    n_cells = n_rooms + n_merge
    shape = str(rng.choice(FOOTPRINTS, p=[0.4, 0.3, 0.15, 0.15])) if n_cells >= 3 else "rectangle"
    area = n_cells * rng.uniform(*cfg.room_area)
    pieces = _footprint_pieces(rng, shape, area)
    if len(pieces) > n_cells:
        return None
    cells = _split_cells(rng, pieces, n_cells, cfg.min_cell)
    if cells is None:
        return None
    footprint = _round(shapely.unary_union(cells))
    if not isinstance(footprint, Polygon) or footprint.interiors:
        return None
    skewed = False
    if rng.random() < cfg.non_manhattan:
        tri = _skew_corner(rng, footprint, cells)
        if tri is not None:
            footprint = footprint.difference(tri)
            cells = [c.difference(tri) if c.intersects(tri) else c for c in cells]
            skewed = True
    # open plan: merge disjoint pairs of neighbouring cells
    group = list(range(len(cells)))
    merged = 0
    pairs = [
        (i, j)
        for i in range(len(cells))
        for j in range(i + 1, len(cells))
        if cells[i].boundary.intersection(cells[j].boundary).length >= 1.5
    ]
    for idx in rng.permutation(len(pairs)):
        if merged == n_merge:
            break
        i, j = pairs[int(idx)]
        if group[i] != i or group[j] != j or any(g == i for k, g in enumerate(group) if k != i):
            continue
        if any(g == j for k, g in enumerate(group) if k != j):
            continue
        group[j] = i
        merged += 1
    if merged != n_merge:
        return None
    heads = sorted(set(group))
    ids = [f"r{k}" for k in range(len(heads))]
    members = [[c for c in range(len(cells)) if group[c] == h] for h in heads]
    unions = [_round(shapely.unary_union([cells[c] for c in m])) for m in members]
    t_in = round(float(rng.uniform(*cfg.thickness)), 3)
    t_out = round(float(rng.uniform(*cfg.outer_thickness)), 3)
    walls: list[StoreyWall] = []
    for a in range(len(unions)):
        for b in range(a + 1, len(unions)):
            for seg in _segments(unions[a].boundary.intersection(unions[b].boundary)):
                walls.append(StoreyWall(f"W{len(walls) + 1}", (ids[a], ids[b]), seg, t_in))
    inner = len(walls)
    # every room face lies t_in / 2 from its cells' edges (outer walls too: no steps where an inner wall meets one)
    slabs = shapely.unary_union(
        [LineString(w.line).buffer(t_in / 2, cap_style="square", join_style="mitre") for w in walls]
        + [footprint.exterior.buffer(t_in / 2, join_style="mitre")]
    )
    rooms = []
    for k, u in enumerate(unions):
        poly = _clean_polygon(_round(u.difference(slabs)))
        if poly is None or Polygon(poly).buffer(-cfg.clearance).area < 0.05:
            return None
        rooms.append(StoreyRoom(ids[k], poly, members[k]))
    for k, u in enumerate(unions):
        for seg in _segments(u.boundary.intersection(footprint.boundary)):
            d = (seg[1] - seg[0]) / np.linalg.norm(seg[1] - seg[0])
            n = np.array([d[1], -d[0]])
            mid = seg.mean(0)
            if footprint.contains(Point(mid + 1e-3 * n)):
                n = -n
            walls.append(StoreyWall(f"W{len(walls) + 1}", (ids[k],), seg + n * (t_out - t_in) / 2, t_out))
    openings = _openings(rng, cfg, ids, walls[:inner], t_in)
    if openings is None:
        return None
    ceiling_z = round(float(rng.uniform(*cfg.ceiling)), 3)
    door_top = round(float(rng.uniform(*cfg.door_height)), 3)
    for o in openings:
        o.top = ceiling_z if o.kind == "passage" else door_top
    return Storey(rooms, walls, openings, 0.0, ceiling_z, shape, skewed, t_in, t_out, door_top)


def _openings(
    rng: np.random.Generator, cfg: StoreyConfig, ids: list[str], inner: list[StoreyWall], t: float
) -> list[StoreyOpening] | None:
    """A spanning tree of openings over the rooms' adjacency plus a few extra (``None``: not connected)."""
    margin = t / 2 + 0.2
    by_pair: dict[tuple[str, str], StoreyWall] = {}
    for w in inner:
        usable = float(np.linalg.norm(w.line[1] - w.line[0])) - 2 * margin
        if usable < 0.8:
            continue
        pair = (w.rooms[0], w.rooms[1])
        best = by_pair.get(pair)
        if best is None or np.linalg.norm(w.line[1] - w.line[0]) > np.linalg.norm(best.line[1] - best.line[0]):
            by_pair[pair] = w
    pairs = sorted(by_pair)
    parent = {r: r for r in ids}

    def find(r: str) -> str:
        while parent[r] != r:
            r = parent[r]
        return r

    chosen: list[tuple[str, str]] = []
    rest = []
    for k in rng.permutation(len(pairs)):
        a, b = pairs[int(k)]
        ra, rb = find(a), find(b)
        if ra != rb:
            parent[ra] = rb
            chosen.append((a, b))
        else:
            rest.append((a, b))
    if len({find(r) for r in ids}) != 1:
        return None
    chosen += [p for p in rest if rng.random() < cfg.extra_openings]
    out: list[StoreyOpening] = []
    for a, b in sorted(chosen):
        w = by_pair[(a, b)]
        length = float(np.linalg.norm(w.line[1] - w.line[0]))
        d = (w.line[1] - w.line[0]) / length
        usable = length - 2 * margin
        if usable >= 1.6 and rng.random() < cfg.passage:
            kind, width = "passage", round(float(rng.uniform(1.5, min(3.0, usable))), 3)
        else:
            kind, width = "door", round(float(rng.uniform(0.8, min(1.0, usable))), 3)
        s = rng.uniform(margin + width / 2, length - margin - width / 2)
        center = np.round(w.line[0] + s * d, 6)
        out.append(StoreyOpening(f"O{len(out) + 1}", w.id, (a, b), center, d, width, t, kind, 0.0))
    return out


def storey_cameras(rng: np.random.Generator, storey: Storey, cfg: StoreyConfig) -> list[tuple[str, np.ndarray]]:
    """``(room id, camera centre (3,))`` per view: ``views_min..views_max`` per room, ``clearance`` from the
    walls, about 1.5 m apart (relaxed in small rooms), one camera height per storey."""
    h = round(float(rng.uniform(*cfg.camera_height)), 3)
    out = []
    for room in storey.rooms:
        free = Polygon(room.polygon).buffer(-cfg.clearance, join_style="mitre")
        want = int(rng.integers(cfg.views_min, cfg.views_max + 1))
        x0, y0, x1, y1 = free.bounds
        got: list[np.ndarray] = []
        sep, tries = 1.5, 0
        while len(got) < want and tries < 1500:
            tries += 1
            if tries % 300 == 0:
                sep *= 0.6
            p = np.array([rng.uniform(x0, x1), rng.uniform(y0, y1)])
            if free.contains(Point(p)) and all(np.linalg.norm(p - q) >= sep for q in got):
                got.append(p)
        if not got:
            raise RuntimeError(f"storey: no camera fits in room {room.id!r}")
        out += [(room.id, np.array([p[0], p[1], storey.floor_z + h])) for p in got]
    return out
