"""Random rooms for the synthetic generator: floor polygons, openings, furniture and cameras.

Everything is drawn from a seeded :class:`numpy.random.Generator`; shapely
checks polygons (simple, counter-clockwise) and clearances. Units are metres,
world frame +z up, floor at ``z = 0``.

Shapes: ``rectangle``, ``L``, ``T``, ``U``, ``rectilinear`` (random union of
rectangles, 4-12 corners) and ``non_manhattan`` (chamfered corners, skewed
walls or a random star-shaped polygon; some walls at arbitrary angles).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import cast

import numpy as np
import shapely
from shapely.geometry import Point, Polygon, box
from shapely.geometry.base import BaseGeometry
from shapely.geometry.polygon import orient

__all__ = [
    "SHAPES",
    "Opening",
    "Box",
    "Cylinder",
    "SyntheticRoom",
    "random_floor_polygon",
    "random_openings",
    "random_furniture",
    "door_segment",
    "free_region",
    "random_cameras",
    "random_room",
]

SHAPES = ("rectangle", "L", "T", "U", "rectilinear", "non_manhattan")

MIN_WALL = 0.5  # shortest wall (m)
CAMERA_CLEARANCE = 0.4  # cameras keep this far from walls and furniture (m)


@dataclass
class Opening:
    """A door or window: a rectangle on wall ``wall`` (polygon edge ``wall -> wall + 1``).

    Attributes:
        kind: ``"door"`` or ``"window"``.
        wall: polygon wall index.
        s0, s1: extent along the wall from its start vertex (m), ``s0 < s1``.
        z0, z1: vertical extent (world z, m).
    """

    kind: str
    wall: int
    s0: float
    s1: float
    z0: float
    z1: float


@dataclass
class Box:
    """A (possibly rotated) box standing on the floor.

    Attributes:
        center: ``(2,)`` footprint centre (m).
        half: ``(2,)`` half extents along the box's own x/y axes (m).
        yaw: rotation of the box's x axis from world x (rad).
        z1: top height (m); the bottom is at ``z0``.
        z0: bottom height (m).
    """

    center: np.ndarray
    half: np.ndarray
    yaw: float
    z1: float
    z0: float = 0.0

    def footprint(self) -> Polygon:
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        hx, hy = self.half
        local = np.array([[hx, hy], [-hx, hy], [-hx, -hy], [hx, -hy]])
        world = local @ np.array([[c, s], [-s, c]]) + self.center
        return Polygon(world)


@dataclass
class Cylinder:
    """A vertical cylinder standing on the floor: ``center`` ``(2,)``, ``radius``, ``z0 .. z1`` (m)."""

    center: np.ndarray
    radius: float
    z1: float
    z0: float = 0.0

    def footprint(self) -> Polygon:
        return Point(self.center).buffer(self.radius, quad_segs=16)


@dataclass
class SyntheticRoom:
    """A generated room.

    Attributes:
        polygon: ``(N, 2)`` float64 counter-clockwise simple floor polygon (m).
        floor_z, ceiling_z: world heights (m).
        shape: the shape family (one of :data:`SHAPES`).
        openings: doors and windows on the walls.
        objects: furniture (:class:`Box` / :class:`Cylinder`).
    """

    polygon: np.ndarray
    floor_z: float
    ceiling_z: float
    shape: str
    openings: list[Opening] = field(default_factory=list)
    objects: list[Box | Cylinder] = field(default_factory=list)

    @property
    def shapely(self) -> Polygon:
        return Polygon(self.polygon)

    def wall_lengths(self) -> np.ndarray:
        """``(N,)`` wall lengths (m)."""
        return cast(np.ndarray, np.linalg.norm(np.roll(self.polygon, -1, 0) - self.polygon, axis=1))


def _clean(poly: Polygon) -> np.ndarray | None:
    """CCW vertex array without repeats or collinear vertices, or ``None`` if not a usable simple polygon."""
    if not isinstance(poly, Polygon) or poly.is_empty or len(poly.interiors) > 0:
        return None
    poly = orient(poly.simplify(1e-9), 1.0)
    if not poly.is_valid or not isinstance(poly, Polygon):
        return None
    pts = np.asarray(poly.exterior.coords)[:-1]
    # drop collinear vertices
    keep = []
    n = len(pts)
    for i in range(n):
        a, b, c = pts[i - 1], pts[i], pts[(i + 1) % n]
        cross = (b[0] - a[0]) * (c[1] - b[1]) - (b[1] - a[1]) * (c[0] - b[0])
        if abs(cross) > 1e-9:
            keep.append(i)
    pts = pts[keep]
    if len(pts) < 3:
        return None
    return pts


def _rect_union(rng: np.random.Generator, k: int) -> Polygon:
    """A union of ``k`` overlapping random rectangles in the unit square region."""
    poly = box(0, 0, rng.uniform(0.5, 1.0), rng.uniform(0.5, 1.0))
    for _ in range(k - 1):
        x0, y0, x1, y1 = poly.bounds
        w, h = rng.uniform(0.25, 0.7), rng.uniform(0.25, 0.7)
        # anchor the new rectangle on a random point of the current polygon so they overlap
        px, py = rng.uniform(x0, x1), rng.uniform(y0, y1)
        if not poly.contains(Point(px, py)):
            continue
        cx, cy = px + rng.uniform(-w / 2, w / 2), py + rng.uniform(-h / 2, h / 2)
        poly = poly.union(box(cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2))
    return poly


def _shape_polygon(rng: np.random.Generator, shape: str) -> Polygon:
    """An unscaled polygon of the given family (roughly unit size)."""
    a, b = rng.uniform(0.6, 1.0), rng.uniform(0.6, 1.0)
    if shape == "rectangle":
        return box(0, 0, 1.0, rng.uniform(0.4, 1.0))
    if shape == "L":
        cx, cy = rng.uniform(0.35, 0.65) * a, rng.uniform(0.35, 0.65) * b
        return box(0, 0, a, b).difference(box(cx, cy, a + 1, b + 1))
    if shape == "T":
        stem = rng.uniform(0.3, 0.5) * a
        bar = rng.uniform(0.3, 0.5) * b
        x0 = rng.uniform(0.15, 0.85 - stem / a) * a
        return box(0, b - bar, a, b).union(box(x0, 0, x0 + stem, b))
    if shape == "U":
        notch_w = rng.uniform(0.25, 0.45) * a
        notch_d = rng.uniform(0.3, 0.6) * b
        x0 = rng.uniform(0.25, 0.75 - notch_w / a) * a
        return box(0, 0, a, b).difference(box(x0, b - notch_d, x0 + notch_w, b + 1))
    if shape == "rectilinear":
        return _rect_union(rng, int(rng.integers(2, 5)))
    if shape == "non_manhattan":
        kind = rng.integers(3)
        if kind == 0:  # chamfered corners of a rectangle or L
            poly = box(0, 0, a, b) if rng.random() < 0.6 else _shape_polygon(rng, "L")
            pts = np.asarray(orient(poly, 1.0).exterior.coords)[:-1]
            for i in rng.choice(len(pts), size=min(len(pts), int(rng.integers(1, 3))), replace=False):
                cut = rng.uniform(0.1, 0.3) * min(a, b)
                tri = Point(pts[i]).buffer(cut, quad_segs=1)  # a diamond: chamfers at 45 deg
                if rng.random() < 0.5:  # or at an arbitrary angle
                    tilt = rng.uniform(0, np.pi)
                    tri = shapely.affinity.rotate(tri, tilt, origin=tuple(pts[i]), use_radians=True)
                poly = poly.difference(tri)
            return poly
        if kind == 1:  # skewed walls: a random quadrilateral / pentagon close to a rectangle
            pts = np.array([[0, 0], [a, 0], [a, b], [0, b]], dtype=float)
            pts += rng.uniform(-0.2, 0.2, size=pts.shape) * np.array([a, b])
            if rng.random() < 0.5:
                mid = (pts[2] + pts[3]) / 2 + np.array([0, rng.uniform(0.1, 0.3) * b])
                pts = np.insert(pts, 3, mid, axis=0)
            return Polygon(pts)
        # star-shaped random polygon
        n = int(rng.integers(5, 9))
        ang = np.sort(rng.uniform(0, 2 * np.pi, n))
        rad = rng.uniform(0.6, 1.0, n)
        return Polygon(np.stack([rad * np.cos(ang), rad * np.sin(ang)], 1))
    raise ValueError(f"shape: expected one of {SHAPES}, got {shape!r}")


def _min_angle_ok(pts: np.ndarray, min_deg: float = 35.0) -> bool:
    n = len(pts)
    for i in range(n):
        u, w = pts[i - 1] - pts[i], pts[(i + 1) % n] - pts[i]
        cosang = float(u @ w / (np.linalg.norm(u) * np.linalg.norm(w)))
        if math.degrees(math.acos(np.clip(cosang, -1, 1))) < min_deg:
            return False
    return True


def random_floor_polygon(
    rng: np.random.Generator, shape: str, extent: tuple[float, float] = (2.5, 10.0), max_tries: int = 200
) -> np.ndarray:
    """A random simple counter-clockwise floor polygon ``(N, 2)`` (m) of the given shape family.

    The larger side of its bounding box is drawn from ``extent``; every wall
    is at least 0.5 m long; ``rectilinear`` rooms have 4-12 corners; the room
    leaves a region at least ``2 * CAMERA_CLEARANCE`` wide for cameras.
    """
    if shape not in SHAPES:
        raise ValueError(f"shape: expected one of {SHAPES}, got {shape!r}")
    for _ in range(max_tries):
        raw = _shape_polygon(rng, shape)
        pts = _clean(raw)
        if pts is None:
            continue
        if shape == "rectilinear" and not 4 <= len(pts) <= 12:
            continue
        if len(pts) > 12:
            continue
        size = rng.uniform(*extent)
        span = (pts.max(0) - pts.min(0)).max()
        pts = (pts - pts.min(0)) * (size / span)
        poly = Polygon(pts)
        if not (poly.is_valid and poly.exterior.is_simple):
            continue
        if np.linalg.norm(np.roll(pts, -1, 0) - pts, axis=1).min() < MIN_WALL:
            continue
        if shape == "non_manhattan" and not _min_angle_ok(pts):
            continue
        inner = poly.buffer(-CAMERA_CLEARANCE - 0.1)
        if inner.is_empty or inner.area < 0.25 * poly.area:
            continue
        return np.ascontiguousarray(pts, dtype=np.float64)
    raise RuntimeError(f"could not draw a valid {shape!r} room in {max_tries} tries")


def random_openings(
    rng: np.random.Generator, polygon: np.ndarray, ceiling_z: float, doors: int, windows: int
) -> list[Opening]:
    """Up to ``doors`` doors and ``windows`` windows on distinct free stretches of the walls."""
    lengths = np.linalg.norm(np.roll(polygon, -1, 0) - polygon, axis=1)
    used: dict[int, list[tuple[float, float]]] = {}
    out: list[Opening] = []
    for kind, count in (("door", doors), ("window", windows)):
        for _ in range(count):
            for _try in range(20):
                w = rng.uniform(0.8, 1.0) if kind == "door" else rng.uniform(0.6, 1.8)
                cand = np.flatnonzero(lengths >= w + 0.4)
                if len(cand) == 0:
                    break
                wall = int(rng.choice(cand))
                s0 = rng.uniform(0.2, lengths[wall] - w - 0.2)
                s1 = s0 + w
                if any(s0 < b + 0.1 and a < s1 + 0.1 for a, b in used.get(wall, [])):
                    continue
                if kind == "door":
                    z0, z1 = 0.0, min(rng.uniform(2.0, 2.15), ceiling_z - 0.15)
                else:
                    z0 = rng.uniform(0.7, 1.0)
                    z1 = min(rng.uniform(1.8, 2.2), ceiling_z - 0.15)
                used.setdefault(wall, []).append((s0, s1))
                out.append(Opening(kind, wall, float(s0), float(s1), float(z0), float(z1)))
                break
    return out


def random_furniture(
    rng: np.random.Generator,
    polygon: np.ndarray,
    ceiling_z: float,
    count: int,
    openings: Sequence[Opening] = (),
    avoid: Sequence[Polygon] = (),
) -> list[Box | Cylinder]:
    """``count`` (or fewer) pieces of furniture: boxes against walls, free boxes (rotated) and cylinders.

    Pieces stay inside the room, do not overlap each other or the footprints ``avoid`` (pieces placed
    before), and do not stand in front of doors.
    """
    room = Polygon(polygon)
    inside = room.buffer(-0.005)
    lengths = np.linalg.norm(np.roll(polygon, -1, 0) - polygon, axis=1)
    doors = [o for o in openings if o.kind == "door"]
    objects: list[Box | Cylinder] = []
    shapes: list[Polygon] = list(avoid)
    for _ in range(count):
        for _try in range(30):
            kind = rng.choice(["wall", "free", "cylinder"], p=[0.55, 0.3, 0.15])
            top = float(min(rng.uniform(0.4, 2.0), ceiling_z - 0.25))
            if kind == "wall":
                wall = int(rng.integers(len(polygon)))
                L = lengths[wall]
                w = rng.uniform(0.4, min(2.2, L - 0.1)) if L > 0.6 else 0.0
                if w <= 0:
                    continue
                depth = rng.uniform(0.3, 0.8)
                s = rng.uniform(w / 2 + 0.02, L - w / 2 - 0.02)
                if any(o.wall == wall and s - w / 2 < o.s1 + 0.1 and o.s0 - 0.1 < s + w / 2 for o in doors):
                    continue
                a = polygon[wall]
                d = (polygon[(wall + 1) % len(polygon)] - a) / L
                n_in = np.array([-d[1], d[0]])
                center = a + s * d + n_in * (depth / 2 + 0.01)
                obj: Box | Cylinder = Box(center, np.array([w / 2, depth / 2]), math.atan2(d[1], d[0]), top)
            elif kind == "free":
                center = np.array([rng.uniform(*room.bounds[0::2]), rng.uniform(*room.bounds[1::2])])
                half = rng.uniform(0.2, 0.7, 2)
                obj = Box(center, half, float(rng.uniform(0, np.pi)), top)
            else:
                center = np.array([rng.uniform(*room.bounds[0::2]), rng.uniform(*room.bounds[1::2])])
                obj = Cylinder(center, float(rng.uniform(0.15, 0.45)), top)
            fp = obj.footprint()
            if not inside.contains(fp) or any(fp.distance(o) < 0.05 for o in shapes):
                continue
            if any(fp.distance(_door_box(polygon, o)) < 0.6 for o in doors):
                continue
            objects.append(obj)
            shapes.append(fp)
            break
    return objects


def door_segment(polygon: np.ndarray, o: Opening) -> shapely.LineString:
    """The floor-level segment of opening ``o`` on its wall (for clearances)."""
    return _door_box(polygon, o)


def _door_box(polygon: np.ndarray, o: Opening) -> shapely.LineString:
    a = polygon[o.wall]
    d = polygon[(o.wall + 1) % len(polygon)] - a
    d = d / np.linalg.norm(d)
    return shapely.LineString([a + o.s0 * d, a + o.s1 * d])


def free_region(
    polygon: np.ndarray, objects: list[Box | Cylinder], clearance: float = CAMERA_CLEARANCE
) -> BaseGeometry:
    """Where a camera may stand: inside the room, ``clearance`` from walls and furniture footprints."""
    free = Polygon(polygon).buffer(-clearance)
    for o in objects:
        free = free.difference(o.footprint().buffer(clearance))
    return free


def random_cameras(
    rng: np.random.Generator,
    polygon: np.ndarray,
    objects: list[Box | Cylinder],
    views: int,
    height_range: tuple[float, float] = (0.9, 1.9),
    per_view_height: bool = False,
    min_separation: float = 0.5,
    max_tries: int = 2000,
) -> list[np.ndarray] | None:
    """``views`` camera centres ``(3,)`` in the free region with random heights, or ``None``.

    One height for every view unless ``per_view_height``; views keep
    ``min_separation`` apart (relaxed when the room is small).
    """
    free = free_region(polygon, objects)
    if free.is_empty or free.area < 1e-3:
        return None
    x0, y0, x1, y1 = free.bounds
    h = rng.uniform(*height_range)
    out: list[np.ndarray] = []
    sep = min_separation
    tries = 0
    while len(out) < views:
        tries += 1
        if tries > max_tries:
            return None
        if tries % 200 == 0:
            sep *= 0.5
        p = np.array([rng.uniform(x0, x1), rng.uniform(y0, y1)])
        if not free.contains(Point(p)):
            continue
        if any(np.linalg.norm(p - q[:2]) < sep for q in out):
            continue
        z = rng.uniform(*height_range) if per_view_height else h
        out.append(np.array([p[0], p[1], z]))
    return out


def random_room(
    rng: np.random.Generator,
    shape: str | None = None,
    furniture: tuple[int, int] = (1, 4),
    extent: tuple[float, float] = (2.5, 10.0),
    ceiling: tuple[float, float] = (2.3, 3.5),
) -> SyntheticRoom:
    """A room of the given (or a random) shape with openings and ``furniture`` (min, max) pieces."""
    shape = shape or str(rng.choice(SHAPES))
    poly = random_floor_polygon(rng, shape, extent)
    ceiling_z = float(rng.uniform(*ceiling))
    openings = random_openings(rng, poly, ceiling_z, int(rng.integers(0, 3)), int(rng.integers(0, 4)))
    n_obj = int(rng.integers(furniture[0], furniture[1] + 1))
    objects = random_furniture(rng, poly, ceiling_z, n_obj, openings)
    return SyntheticRoom(poly, 0.0, ceiling_z, shape, openings, objects)
