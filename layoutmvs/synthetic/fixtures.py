"""What real rooms have that the plain presets lack (the ``real`` preset): built-ins, open doors and
the space behind them, door leaves, ceiling lamps, lights, trims.

The ground truth stays the bare room's: built-ins (kitchen runs, wardrobes, shelves, flush to a
wall), open door leaves and ceiling lamps are furniture (:class:`~.rooms.Box` /
:class:`~.rooms.Cylinder` in ``room.objects``: in the full range, not in the layout); baseboards,
crown moulding and door / window casings are appearance bands on the walls (:class:`Trim`); an open
door (:class:`OpenDoor`) shows a room, a corridor or a closet behind the wall, which
:mod:`.photoreal` ray casts as a box, while the layout runs across the doorway as in ZInD.

Everything is drawn from the scene's generator in a fixed order.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from typing import Any, cast

import numpy as np
from shapely.geometry import Point, Polygon

from layoutmvs.io.jsonfile import plain_json

from .rooms import (
    Box,
    Cylinder,
    Opening,
    SyntheticRoom,
    door_segment,
    random_floor_polygon,
    random_furniture,
    random_openings,
)

__all__ = [
    "AmbientOcclusion",
    "Fixtures",
    "Light",
    "OpenDoor",
    "Trim",
    "add_lamps",
    "random_builtins",
    "random_real_room",
]

#: Kinds of space seen through an open door.
BEYOND = ("room", "corridor", "closet")


@dataclass
class Light:
    """A point light: ``position`` ``(3,)`` (m), linear RGB ``color`` ``(3,)`` (intensity included).

    ``direction`` ``(3,)``: the axis of a cosine emission lobe (windows shine into the room); ``None``
    emits evenly. Irradiance falls off as ``1 / (d^2 + radius^2)``.
    """

    position: np.ndarray
    color: np.ndarray
    direction: np.ndarray | None = None
    radius: float = 0.3


@dataclass
class OpenDoor:
    """An open door: opening ``opening`` (index into ``room.openings``) shows a box-shaped space.

    Attributes:
        kind: ``"room"``, ``"corridor"`` or ``"closet"``.
        thickness: wall thickness (the jamb's depth, m).
        left, right: extent of the space along the door's wall, from the wall's start (m),
            ``left <= s0 < s1 <= right``.
        depth: how far it reaches behind the wall's back face (m).
        height: its ceiling above the floor (m), above the door's top.
        brightness: its light level relative to the room's ambient light.
    """

    opening: int
    kind: str
    thickness: float
    left: float
    right: float
    depth: float
    height: float
    brightness: float


@dataclass
class Trim:
    """Appearance bands on the walls (m): baseboard and crown moulding heights (0 = none), casing width."""

    baseboard: float
    moulding: float
    casing: float
    color: np.ndarray


@dataclass
class AmbientOcclusion:
    """Darkening of the indirect light, ``1 - strength exp(-distance / scale)`` per feature.

    ``edge``: at floor-wall and ceiling-wall edges and concave vertical corners; ``contact`` and
    ``broad``: near furniture (contact shadows), two scales.
    """

    edge: float = 0.45
    edge_scale: float = 0.2
    contact: float = 0.55
    contact_scale: float = 0.06
    broad: float = 0.2
    broad_scale: float = 0.35


@dataclass
class Fixtures:
    """The real-room additions of one room (object lists are indices into ``room.objects``)."""

    trim: Trim
    ao: AmbientOcclusion
    ambient: np.ndarray
    open_doors: list[OpenDoor] = field(default_factory=list)
    lights: list[Light] = field(default_factory=list)
    builtins: list[int] = field(default_factory=list)
    door_leaves: list[int] = field(default_factory=list)
    lamps: list[int] = field(default_factory=list)

    @property
    def num_fixed(self) -> int:
        """Objects drawn before the free furniture (built-ins and door leaves, at the start of the list)."""
        return len(self.builtins) + len(self.door_leaves)

    def object_classes(self, num_objects: int) -> list[int]:
        """Semantic class of each object: 4 (door) for door leaves, 6 (object) for the rest."""
        leaves = set(self.door_leaves)
        return [4 if k in leaves else 6 for k in range(num_objects)]

    def metadata(self) -> dict[str, Any]:
        """JSON-ready description (for ``Scene.metadata``)."""
        return cast(  # plain_json keeps a dict a dict
            "dict[str, Any]",
            plain_json(
                {
                    "trim": asdict(self.trim),
                    "ambient_occlusion": asdict(self.ao),
                    "ambient": self.ambient,
                    "open_doors": [asdict(o) for o in self.open_doors],
                    "lights": [asdict(li) for li in self.lights],
                    "builtins": self.builtins,
                    "door_leaves": self.door_leaves,
                    "lamps": self.lamps,
                }
            ),
        )


def _wall_frame(polygon: np.ndarray, wall: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """Start vertex ``a``, unit direction ``d``, inward normal ``n`` and length of polygon wall ``wall``."""
    a = polygon[wall]
    e = polygon[(wall + 1) % len(polygon)] - a
    L = float(np.linalg.norm(e))
    d = e / L
    return a, d, np.array([-d[1], d[0]]), L


def random_builtins(
    rng: np.random.Generator,
    polygon: np.ndarray,
    ceiling_z: float,
    openings: list[Opening],
    count: int,
    avoid: Sequence[Polygon] = (),
) -> list[Box]:
    """Up to ``count`` built-ins flush to walls: kitchen runs (low cabinets, maybe wall cabinets above),
    wardrobes and shelves. They keep clear of doors (and tall ones of windows) and of ``avoid``."""
    inside = Polygon(polygon).buffer(-0.005)
    shapes = list(avoid)
    out: list[Box] = []
    for _ in range(count):
        kind = str(rng.choice(["kitchen", "wardrobe", "shelves"], p=[0.45, 0.35, 0.2]))
        for _try in range(30):
            wall = int(rng.integers(len(polygon)))
            a, d, n, L = _wall_frame(polygon, wall)
            if kind == "kitchen":
                depth, z0, z1 = rng.uniform(0.56, 0.62), 0.0, rng.uniform(0.86, 0.92)
                width = rng.uniform(1.2, 3.6)
            elif kind == "wardrobe":
                depth, z0, z1 = rng.uniform(0.55, 0.65), 0.0, min(rng.uniform(1.9, 2.4), ceiling_z - 0.03)
                width = rng.uniform(0.8, 2.4)
            else:
                depth, z0, z1 = rng.uniform(0.3, 0.4), 0.0, min(rng.uniform(1.6, 2.2), ceiling_z - 0.05)
                width = rng.uniform(0.6, 1.6)
            width = min(width, L - 0.04)
            if width < 0.5:
                continue
            s = rng.uniform(width / 2 + 0.01, L - width / 2 - 0.01)
            lo, hi = s - width / 2, s + width / 2
            blocked = False
            for o in openings:
                if o.wall != wall or not (lo < o.s1 + 0.15 and o.s0 - 0.15 < hi):
                    continue
                if o.kind == "door" or o.z0 < z1 + 0.02:
                    blocked = True
            if blocked:
                continue
            yaw = math.atan2(d[1], d[0])
            box = Box(a + s * d + n * (depth / 2 + 0.006), np.array([width / 2, depth / 2]), yaw, float(z1), z0)
            fp = box.footprint()
            if not inside.contains(fp) or any(fp.distance(p) < 0.02 for p in shapes):
                continue
            if any(fp.distance(door_segment(polygon, o)) < 0.5 for o in openings if o.kind == "door"):
                continue
            out.append(box)
            shapes.append(fp)
            if kind == "kitchen" and rng.random() < 0.6:  # wall cabinets above the run
                uz0, uz1 = rng.uniform(1.4, 1.55), min(rng.uniform(2.1, 2.35), ceiling_z - 0.03)
                free = all(
                    not (o.wall == wall and lo < o.s1 + 0.15 and o.s0 - 0.15 < hi and o.z1 > uz0 - 0.02)
                    for o in openings
                )
                if free and uz1 > uz0 + 0.3:
                    ud = rng.uniform(0.3, 0.36)
                    out.append(Box(a + s * d + n * (ud / 2 + 0.006), np.array([width / 2, ud / 2]), yaw, uz1, uz0))
            break
    return out


def _door_leaf(rng: np.random.Generator, polygon: np.ndarray, o: Opening, shapes: list[Polygon]) -> Box | None:
    """The leaf of door ``o`` swung into the room (30-105 degrees), or ``None`` if it does not fit."""
    inside = Polygon(polygon).buffer(-0.005)
    a, d, n, _L = _wall_frame(polygon, o.wall)
    at_start = rng.random() < 0.5
    angle = rng.uniform(math.radians(30), math.radians(105))
    width, thick = o.s1 - o.s0 - 0.02, 0.04
    e_h = d if at_start else -d
    hinge = a + (o.s0 + 0.02 if at_start else o.s1 - 0.02) * d + n * 0.03
    for _try in range(4):
        u = math.cos(angle) * e_h + math.sin(angle) * n
        leaf = Box(hinge + u * width / 2, np.array([width / 2, thick / 2]), math.atan2(u[1], u[0]), o.z1 - 0.01)
        fp = leaf.footprint()
        if inside.contains(fp) and all(fp.distance(p) >= 0.02 for p in shapes):
            return leaf
        angle *= 0.7
    return None


def random_trim(rng: np.random.Generator) -> Trim:
    """Baseboards (85 %), crown moulding (40 %), casings; white paint (75 %) or wood."""
    baseboard = float(rng.uniform(0.06, 0.14)) if rng.random() < 0.85 else 0.0
    moulding = float(rng.uniform(0.05, 0.12)) if rng.random() < 0.4 else 0.0
    casing = float(rng.uniform(0.05, 0.09))
    if rng.random() < 0.75:
        color = np.full(3, rng.uniform(0.8, 0.92)) * np.array([1.0, 1.0, 0.98])
    else:
        color = np.array([0.45, 0.3, 0.18]) * rng.uniform(0.8, 1.3)
    return Trim(baseboard, moulding, casing, np.clip(color, 0, 1))


def random_real_room(
    rng: np.random.Generator, shape: str, furniture: tuple[int, int] = (2, 6)
) -> tuple[SyntheticRoom, Fixtures]:
    """A room of ``shape`` with 1-3 doors (70 % open: a room, a corridor or a closet beyond), 0-3
    windows, 0-2 built-ins, open door leaves, trims and ``furniture`` (min, max) free pieces.

    ``room.objects`` is built-ins, door leaves, then furniture (``Fixtures.num_fixed`` come first);
    lamps and lights follow once the cameras stand (:func:`add_lamps`).
    """
    poly = random_floor_polygon(rng, shape)
    ceiling_z = float(rng.uniform(2.4, 3.2))
    openings = random_openings(rng, poly, ceiling_z, int(rng.integers(1, 4)), int(rng.integers(0, 4)))
    trim = random_trim(rng)
    ao = AmbientOcclusion(
        float(rng.uniform(0.3, 0.55)),
        float(rng.uniform(0.12, 0.3)),
        float(rng.uniform(0.4, 0.7)),
        float(rng.uniform(0.04, 0.1)),
        float(rng.uniform(0.12, 0.3)),
        float(rng.uniform(0.25, 0.5)),
    )
    open_doors: list[OpenDoor] = []
    for i, o in enumerate(openings):
        if o.kind != "door" or rng.random() < 0.3:
            continue
        kind = str(rng.choice(BEYOND, p=[0.45, 0.35, 0.2]))
        thick = float(rng.uniform(0.1, 0.2))
        if kind == "room":
            left, right = o.s0 - rng.uniform(0.5, 3.0), o.s1 + rng.uniform(0.5, 3.0)
            depth, height, bright = rng.uniform(2.5, 6.0), rng.uniform(max(o.z1 + 0.1, 2.3), 3.2), rng.uniform(0.5, 1.6)
        elif kind == "corridor":
            left, right = o.s0 - rng.uniform(1.5, 6.0), o.s1 + rng.uniform(1.5, 6.0)
            depth, height, bright = rng.uniform(1.0, 1.6), rng.uniform(o.z1 + 0.1, 2.7), rng.uniform(0.3, 1.2)
        else:
            left, right = o.s0 - rng.uniform(0.05, 0.3), o.s1 + rng.uniform(0.05, 0.3)
            depth, height, bright = rng.uniform(0.45, 0.7), o.z1 + rng.uniform(0.05, 0.3), rng.uniform(0.15, 0.5)
        extent = (float(left), float(right), float(depth), float(height), float(bright))
        open_doors.append(OpenDoor(i, kind, thick, *extent))
    builtins = random_builtins(rng, poly, ceiling_z, openings, int(rng.integers(0, 3)))
    shapes = [b.footprint() for b in builtins]
    leaves: list[Box] = []
    for od in open_doors:
        if rng.random() < (0.8 if od.kind == "closet" else 0.5):
            leaf = _door_leaf(rng, poly, openings[od.opening], shapes)
            if leaf is not None:
                leaves.append(leaf)
                shapes.append(leaf.footprint())
    n_free = int(rng.integers(furniture[0], furniture[1] + 1))
    free = random_furniture(rng, poly, ceiling_z, n_free, openings, avoid=shapes)
    objects: list[Box | Cylinder] = [*builtins, *leaves, *free]
    nb = len(builtins)
    fixtures = Fixtures(
        trim,
        ao,
        np.zeros(3),
        open_doors,
        builtins=list(range(nb)),
        door_leaves=list(range(nb, nb + len(leaves))),
    )
    return SyntheticRoom(poly, 0.0, ceiling_z, shape, openings, objects), fixtures


def add_lamps(rng: np.random.Generator, room: SyntheticRoom, fixtures: Fixtures) -> None:
    """Append 1-3 flush ceiling lamps to ``room.objects`` and set ``fixtures``' lights and ambient.

    Lamps are on (warm point lights under them) 75 % of the time, always when there is no window;
    each window is a daylight source shining into the room.
    """
    poly = Polygon(room.polygon)
    area = poly.buffer(-0.5)
    cz = room.ceiling_z
    lamps: list[Cylinder] = []
    if not area.is_empty:
        x0, y0, x1, y1 = area.bounds
        want = int(rng.integers(1, 4))
        for _try in range(40):
            if len(lamps) == want:
                break
            p = np.array([rng.uniform(x0, x1), rng.uniform(y0, y1)])
            r, drop = float(rng.uniform(0.1, 0.25)), float(rng.uniform(0.04, 0.15))
            if not area.contains(Point(p)) or any(np.linalg.norm(p - q.center) < 1.2 for q in lamps):
                continue
            disc = Point(p).buffer(r + 0.05)
            if any(o.z1 > cz - drop - 0.3 and o.footprint().intersects(disc) for o in room.objects):
                continue
            lamps.append(Cylinder(p, r, cz, cz - drop))
    windows = [o for o in room.openings if o.kind == "window"]
    lamps_on = not windows or rng.random() < 0.75
    warmth = rng.uniform(0.0, 1.0)
    warm = np.array([1.0, 0.82 + 0.14 * warmth, 0.62 + 0.3 * warmth])
    lights: list[Light] = []
    for lamp in lamps:
        power = float(rng.uniform(2.0, 6.0))
        if lamps_on:
            pos = np.array([lamp.center[0], lamp.center[1], lamp.z0 - 0.03])
            lights.append(Light(pos, warm * power, None, 0.3))
    daylight = float(rng.uniform(1.5, 5.0))
    sky = np.array([0.95, 1.0, 1.08])
    for o in windows:
        a, d, n, _L = _wall_frame(room.polygon, o.wall)
        mid = a + 0.5 * (o.s0 + o.s1) * d + 0.15 * n
        area_m2 = (o.s1 - o.s0) * (o.z1 - o.z0)
        pos = np.array([mid[0], mid[1], 0.5 * (o.z0 + o.z1)])
        lights.append(Light(pos, sky * daylight * area_m2, np.array([n[0], n[1], 0.0]), 0.5))
    level = float(rng.uniform(0.12, 0.3))
    tint = warm if lamps_on else sky
    fixtures.ambient = level * (0.5 + 0.5 * tint / tint.max())
    fixtures.lights = lights
    k0 = len(room.objects)
    room.objects.extend(lamps)
    fixtures.lamps = list(range(k0, k0 + len(lamps)))
