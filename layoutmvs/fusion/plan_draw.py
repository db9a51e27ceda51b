"""The storey plan as people draw it: one SVG page (``floor_plan.svg``; the report's plan picture).

Drawn from ``fused/plan.json`` (docs/design.md "Storey plan"; any mapping of that shape,
:func:`.plan_geometry.plan_dict`):

* the walls filled with their thickness (:func:`.plan_geometry.wall_mass`: the bands, shared walls once), the
  openings as gaps in them (a door with its leaf and a thin swing arc, a passage a plain gap);
* each room's label (its name, else its id) and area inside it, at its pole of inaccessibility
  (``shapely.ops.polylabel``), shrunk to fit the room;
* the outer walls' lengths as dimension lines outside the storey (extension lines, ticks, the length), and the
  storey's overall width and depth beyond them; inner walls' lengths small, beside the wall, left out where
  they would clash;
* the cameras as small marks with short numbers, and a table of the panorama ids (number -> id) below the plan;
* a scale bar and a north arrow (the world's +y), the title and the units.

No two labels overlap: every text's box (its font size and length, :func:`text_box`) is checked against
the boxes already placed, in priority order (room labels, cameras, outer lengths, inner lengths); a label
tries its other places and sizes, then is dropped. Every file-derived string goes through
:func:`layoutmvs.text.terminal` and is XML-escaped; every length through :func:`layoutmvs.text.length`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from layoutmvs.text import CAMERA_HEIGHTS, SHORT_UNIT_LEGEND, area, length, terminal

from .export import xml_text
from .plan_geometry import bounds, opening_frame, plan_dict, polygons, wall_mass

__all__ = ["PAGE_WIDTH", "CHAR_WIDTH", "LINE_HEIGHT", "text_box", "camera_numbers", "plan_svg"]

#: The page's width in px (A4 portrait at 96 dpi is 794 x 1123).
PAGE_WIDTH = 794
#: A character's width and a line's height in font sizes: a generous estimate for DejaVu Sans / Arial.
CHAR_WIDTH, LINE_HEIGHT = 0.62, 1.2
_MARGIN, _DIM, _TOP = 24.0, 50.0, 64.0
#: A text's axis-aligned box ``(x0, y0, x1, y1)`` in page pixels.
Box = tuple[float, float, float, float]
_FONT = 'font-family="DejaVu Sans, Arial, Helvetica, sans-serif"'


def text_box(text: str, size: float, x: float, y: float, angle: float = 0.0, anchor: str = "middle") -> Box:
    """``(x0, y0, x1, y1)``: the axis-aligned box of ``text`` at font ``size`` centred vertically on ``y``,
    anchored at ``x`` (``middle``, ``start`` or ``end``) and turned by ``angle`` degrees about ``(x, y)``."""
    w, h = len(text) * CHAR_WIDTH * size, LINE_HEIGHT * size
    a0 = {"middle": -w / 2, "start": 0.0, "end": -w}[anchor]
    c, s = math.cos(math.radians(angle)), math.sin(math.radians(angle))
    xs, ys = [], []
    for dx, dy in ((a0, -h / 2), (a0 + w, -h / 2), (a0 + w, h / 2), (a0, h / 2)):
        xs.append(x + c * dx - s * dy)
        ys.append(y + s * dx + c * dy)
    return min(xs), min(ys), max(xs), max(ys)


def _clash(a: Box, b: Box, pad: float = 1.5) -> bool:
    return bool(a[0] < b[2] + pad and b[0] < a[2] + pad and a[1] < b[3] + pad and b[1] < a[3] + pad)


@dataclass
class _Text:
    text: str
    x: float
    y: float
    size: float
    angle: float = 0.0
    anchor: str = "middle"
    weight: str = "normal"
    fill: str = "#222"

    @property
    def box(self) -> Box:
        return text_box(self.text, self.size, self.x, self.y, self.angle, self.anchor)

    def svg(self) -> str:
        rot = f' transform="rotate({self.angle:.2f} {self.x:.2f} {self.y:.2f})"' if self.angle else ""
        weight = ' font-weight="bold"' if self.weight == "bold" else ""
        return (
            f'<text x="{self.x:.2f}" y="{self.y:.2f}" font-size="{self.size:.2f}" text-anchor="{self.anchor}" '
            f'dominant-baseline="central" fill="{self.fill}"{weight}{rot}>{xml_text(self.text)}</text>'
        )


class _Placer:
    """Labels placed first come first served: a label takes the first of its candidates whose box clashes
    with nothing placed (texts and obstacles such as camera marks), else it is dropped."""

    def __init__(self) -> None:
        self.boxes: list[Box] = []
        self.texts: list[_Text] = []

    def free(self, box: Box) -> bool:
        return not any(_clash(box, b) for b in self.boxes)

    def place(self, candidates: Sequence[_Text]) -> _Text | None:
        for t in candidates:
            if self.free(t.box):
                self.boxes.append(t.box)
                self.texts.append(t)
                return t
        return None


def _line(p: Any, q: Any, extra: str = "") -> str:
    return f'<line x1="{p[0]:.2f}" y1="{p[1]:.2f}" x2="{q[0]:.2f}" y2="{q[1]:.2f}"{extra}/>'


def _upright(angle: float) -> float:
    """A text angle (SVG degrees, y down) turned so the text never reads upside down."""
    a = (angle + 180.0) % 360.0 - 180.0
    return a - 180.0 if a > 90.0 else a + 180.0 if a <= -90.0 else a


def _short(text: str, size: float, room: float) -> str:
    """``text`` cut (with an ellipsis) to fit ``room`` px at font ``size``."""
    n = int(room / (CHAR_WIDTH * size))
    return text if len(text) <= n else (text[: max(n - 1, 1)] + "\u2026")


def camera_numbers(
    plan: Any, cameras: Mapping[str, Sequence[float] | np.ndarray] | None = None
) -> list[tuple[int, str, str]]:
    """``(number, panorama id, room id)`` of every view: the rooms' views in the plan's order, then any camera
    of ``cameras`` no room lists (room ``""``). The numbers the plan's camera marks carry."""
    plan = plan_dict(plan)
    out: list[tuple[int, str, str]] = []
    seen: set[str] = set()
    for room in plan["rooms"]:
        for v in room.get("views", []):
            if str(v) not in seen:
                seen.add(str(v))
                out.append((len(out) + 1, str(v), str(room["id"])))
    for v in cameras or {}:
        if str(v) not in seen:
            seen.add(str(v))
            out.append((len(out) + 1, str(v), ""))
    return out


def _nice(x: float) -> float:
    e = 10 ** math.floor(math.log10(x))
    return float(max(m * e for m in (1, 2, 5, 10) if m * e <= x))


def plan_svg(
    plan: Any, cameras: Mapping[str, Sequence[float] | np.ndarray] | None = None, title: str | None = None
) -> str:
    """SVG text of the storey plan ``plan`` (see the module docstring): an A4-portrait-wide page (794 px, taller
    when the panorama table needs it). ``cameras``: panorama id -> world ``[x, y, ...]``."""
    from shapely.geometry import Point, Polygon, box
    from shapely.ops import polylabel

    plan = plan_dict(plan)
    units = str(plan.get("units", "m"))
    short = units == CAMERA_HEIGHTS
    cams = {str(k): (float(v[0]), float(v[1])) for k, v in (cameras or {}).items()}
    numbers = camera_numbers(plan, cams)
    x0, y0, x1, y1 = bounds(plan)
    pw, ph = max(x1 - x0, 1e-6), max(y1 - y0, 1e-6)

    # the panorama table's size (below the plan), then the scale that fits the plan into the page's width
    tsize = 8.5
    longest = max((len(terminal(pid)) + len(str(k)) + 3 for k, pid, _ in numbers), default=10)
    colw = longest * CHAR_WIDTH * tsize + 14
    ncols = max(1, int((PAGE_WIDTH - 2 * _MARGIN) // colw))
    nrows = math.ceil(len(numbers) / ncols)
    table_h = (28 + nrows * tsize * 1.45) if numbers else 0.0
    avail_w = PAGE_WIDTH - 2 * (_MARGIN + _DIM)
    avail_h = 1123 - _TOP - 2 * _DIM - 60 - table_h
    s = min(avail_w / pw, max(avail_h, 0.6 * avail_w * ph / pw) / ph)
    ox = _MARGIN + _DIM + (avail_w - pw * s) / 2
    oy = _TOP + _DIM
    plan_bottom = oy + ph * s
    page_h = plan_bottom + _DIM + 50 + table_h + _MARGIN

    def P(x: float, y: float) -> tuple[float, float]:
        return ox + (x - x0) * s, oy + (y1 - y) * s

    def path(poly: Any) -> str:
        rings = [poly.exterior, *poly.interiors]
        return " ".join(
            "M" + " L".join("{:.2f},{:.2f}".format(*P(x, y)) for x, y in r.coords[:-1]) + " Z" for r in rings
        )

    out = [
        f'<svg xmlns="http://www.w3.org/2000/svg" width="{PAGE_WIDTH}" height="{page_h:.0f}" '
        f'viewBox="0 0 {PAGE_WIDTH} {page_h:.0f}" {_FONT}>',
        f'<rect width="{PAGE_WIDTH}" height="{page_h:.0f}" fill="white"/>',
    ]
    placer = _Placer()
    total = sum(float(r.get("area", Polygon(r["polygon"]).area)) for r in plan["rooms"])
    head = title if title is not None else "Storey plan"
    head_line = f"{terminal(head)}: {len(plan['rooms'])} rooms, {area(total, units)}"
    placer.place([_Text(head_line, _MARGIN, _MARGIN + 6, 14, anchor="start", weight="bold")])
    sub = f"lengths in {length(1, units).split(' ', 1)[1]}; walls drawn with their thickness"
    if short:
        sub += f"; {SHORT_UNIT_LEGEND}"
    placer.place([_Text(sub, _MARGIN, _MARGIN + 24, 9, anchor="start", fill="#555")])

    # rooms, walls, openings
    for room in plan["rooms"]:
        label = terminal(room.get("name") or room["id"])
        out.append(
            f'<path d="{path(Polygon(room["polygon"]))}" fill="#f4f0e6" stroke="none">'
            f"<title>{xml_text(terminal(room['id']) + ': ' + label)}</title></path>"
        )
    mass = wall_mass(plan)
    d = " ".join(path(p) for p in polygons(mass))
    out.append(f'<path d="{d}" fill="#262626" fill-rule="evenodd" stroke="none"/>')
    walls = {str(w["id"]): w for w in plan["walls"]}
    room_poly = {str(r["id"]): Polygon(r["polygon"]) for r in plan["rooms"]}
    for o in plan.get("openings", []):
        if str(o["wall"]) not in walls:
            continue
        f = opening_frame(o, walls)
        if f.kind != "door":
            continue
        into = room_poly.get(str((o.get("rooms") or [""])[0]))
        n = f.n if into is None or into.contains(Point(f.corner(0, f.thickness))) else -f.n
        t, w = f.thickness / 2, f.width
        hinge = f.center - f.u * w / 2 + n * t
        leaf = hinge + n * w
        other = f.center + f.u * w / 2 + n * t
        (hx, hy), (lx, ly), (ex, ey) = P(*hinge), P(*leaf), P(*other)
        cross = (lx - hx) * (ey - hy) - (ly - hy) * (ex - hx)
        r = w * s
        out.append(
            f'<path d="M{hx:.2f},{hy:.2f} L{lx:.2f},{ly:.2f} A{r:.2f},{r:.2f} 0 0 {1 if cross > 0 else 0} '
            f'{ex:.2f},{ey:.2f}" fill="none" stroke="#555" stroke-width="0.8"/>'
        )

    # cameras: marks first (obstacles), numbers later
    marks = []
    for k, pid, _ in numbers:
        if pid in cams:
            cx, cy = P(*cams[pid])
            marks.append((k, pid, cx, cy))
            out.append(
                f'<circle cx="{cx:.2f}" cy="{cy:.2f}" r="3" fill="#c0392b" stroke="white" stroke-width="0.8">'
                f"<title>{xml_text(str(k) + ': ' + terminal(pid))}</title></circle>"
            )
            placer.boxes.append((cx - 3.5, cy - 3.5, cx + 3.5, cy + 3.5))

    # room labels: name and area at the pole of inaccessibility, shrunk to fit the room
    for room in plan["rooms"]:
        poly = room_poly[str(room["id"])]
        pole = polylabel(poly, tolerance=max(poly.length / 400, 1e-3))
        px, py = P(pole.x, pole.y)
        name = terminal(room.get("name") or room["id"])  # the id is in the page's title tooltip and the tables
        figure = area(room.get("area", poly.area), units, short=short)
        inner = Polygon([P(x, y) for x, y in poly.exterior.coords])
        wide = max(inner.bounds[2] - inner.bounds[0] - 6, 20)
        ix0, iy0, ix1, iy1 = inner.bounds
        grid = [(x, y) for x in np.arange(ix0 + 4, ix1 - 3, 5.0) for y in np.arange(iy0 + 4, iy1 - 3, 5.0)]
        spots = [(px, py)] + sorted(grid, key=lambda q: (q[0] - px) ** 2 + (q[1] - py) ** 2)[:240]
        placed = False
        for size in (12.0, 11.0, 10.0, 9.0, 8.0, 7.0):
            if len(name) * CHAR_WIDTH * size > wide and size > 7:
                continue  # the whole name at a smaller size before a cut one
            for x, yy in spots:
                nm = _Text(_short(name, size, wide), x, yy - 0.6 * size, size, weight="bold")
                ar = _Text(figure, x, yy + 0.8 * size, size * 0.85, fill="#444")
                if not _clash(nm.box, ar.box) and all(
                    inner.contains(box(*t.box)) and placer.free(t.box) for t in (nm, ar)
                ):
                    placer.place([nm])
                    placer.place([ar])
                    placed = True
                    break
            if placed:
                break
        if not placed:  # a room too small (or too crowded) for both: its name alone, small
            placer.place([_Text(_short(name, 7, wide), x, y, 7, weight="bold") for x, y in spots])

    for k, _, cx, cy in marks:  # the number beside its mark: the nearest free place around it
        cands = []
        for size in (8.0, 7.0):
            for r in (5.0, 9.0, 13.0):
                for dx, dy, anchor in (
                    (1, 0, "start"),
                    (-1, 0, "end"),
                    (0, -1, "middle"),
                    (0, 1, "middle"),
                    (0.7, -0.7, "start"),
                    (-0.7, 0.7, "end"),
                    (0.7, 0.7, "start"),
                    (-0.7, -0.7, "end"),
                ):
                    cands.append(_Text(str(k), cx + dx * r, cy + dy * (r + 2), size, anchor=anchor, fill="#c0392b"))
        placer.place(cands)

    # dimensions: the outer walls outside the storey, the overall width and depth beyond; inner walls small
    storey = Polygon([P(x, y) for x, y in box(x0, y0, x1, y1).exterior.coords])
    dims: list[str] = []

    def dimension(
        a: np.ndarray, b: np.ndarray, out_n: np.ndarray, off: float, value: float, size: float, gap: float = 2.0
    ) -> None:
        e = gap * out_n
        pa, pb = a + out_n * off, b + out_n * off
        for p, q in ((a, pa), (b, pb)):
            dims.append(_line(p + e, q + 3 * out_n))
        dims.append(_line(pa, pb))
        u = (pb - pa) / max(float(np.linalg.norm(pb - pa)), 1e-9)
        tick = (u + out_n) * 3.0 / math.sqrt(2)
        for p in (pa, pb):
            dims.append(_line(p - tick, p + tick, ' stroke-width="1.1"'))
        ang = _upright(math.degrees(math.atan2(u[1], u[0])))
        text = length(value, units, short=True)
        span = float(np.linalg.norm(pb - pa))
        mid = (pa + pb) / 2
        cands = []
        for sz in (size, size - 1, size - 1.5):
            for row in (0.75, 2.0):
                c = mid + out_n * row * sz
                if len(text) * CHAR_WIDTH * sz < span - 2 or row > 1:
                    cands.append(_Text(text, float(c[0]), float(c[1]), sz, ang))
        placer.place(cands)

    for w in plan["walls"]:
        rooms = [str(r) for r in w.get("rooms", [])]
        (ax, ay), (bx, by) = [P(*map(float, p)) for p in w["line"]]
        a, b = np.array([ax, ay]), np.array([bx, by])
        if float(np.linalg.norm(b - a)) < 1e-6:
            continue
        u = (b - a) / np.linalg.norm(b - a)
        n = np.array([-u[1], u[0]])
        t = float(w["thickness"]) * s / 2
        value = float(np.hypot(*(np.subtract(w["line"][1], w["line"][0]))))
        inside = [rp for r in rooms if (rp := room_poly.get(r)) is not None]
        probe = (a + b) / 2 + n * (t + 2)
        probe_w = ((probe[0] - ox) / s + x0, y1 - (probe[1] - oy) / s)
        n_in = n if any(rp.contains(Point(probe_w)) for rp in inside) else -n
        if len(rooms) == 1:
            dimension(a, b, -n_in, t + 12, value, 8.5, t + 2)
        else:
            mid = (a + b) / 2 + n_in * (t + 6)
            text = length(value, units, short=True)
            if len(text) * CHAR_WIDTH * 7 < float(np.linalg.norm(b - a)) * 0.5:
                ang = _upright(math.degrees(math.atan2(u[1], u[0])))
                c2 = (a + b) / 2 - n_in * (t + 6)
                placer.place([_Text(text, float(p[0]), float(p[1]), 7, ang, fill="#666") for p in (mid, c2)])
    sx0, sy0, sx1, sy1 = storey.bounds
    dimension(np.array([sx0, sy1]), np.array([sx1, sy1]), np.array([0.0, 1.0]), 34, pw, 9)
    dimension(np.array([sx1, sy1]), np.array([sx1, sy0]), np.array([1.0, 0.0]), 34, ph, 9)
    out.append('<g stroke="#333" stroke-width="0.6" fill="none">' + "".join(dims) + "</g>")

    # north arrow (the world's +y) and scale bar
    nx, ny = PAGE_WIDTH - _MARGIN - 14, _MARGIN + 8
    out.append(f'<path d="M{nx},{ny} l-7,22 l7,-6 l7,6 Z" fill="#222"/>')
    placer.place([_Text("N", nx, ny + 32, 10, weight="bold")])
    placer.place([_Text("world +y", nx - 4, ny + 44, 7, fill="#555")])
    bar = _nice(200 / s)
    bx0, by0 = _MARGIN + 4, plan_bottom + _DIM + 14
    for i in range(4):
        fill = "#222" if i % 2 == 0 else "white"
        out.append(
            f'<rect x="{bx0 + i * bar * s / 4:.2f}" y="{by0:.2f}" width="{bar * s / 4:.2f}" height="5" '
            f'fill="{fill}" stroke="#222" stroke-width="0.6"/>'
        )
    placer.place([_Text("0", bx0, by0 + 14, 8)])
    placer.place([_Text(length(bar, units, digits=1 if bar < 1 else 0), bx0 + bar * s, by0 + 14, 8)])

    # the panorama table
    if numbers:
        ty = by0 + 36
        placer.place(
            [_Text("Panoramas (number on the plan: panorama id)", _MARGIN, ty, 9.5, anchor="start", weight="bold")]
        )
        for i, (k, pid, _) in enumerate(numbers):
            col, row = divmod(i, nrows)
            placer.place(
                [
                    _Text(
                        f"{k:>3}  {terminal(pid)}",
                        _MARGIN + col * colw,
                        ty + 16 + row * tsize * 1.45,
                        tsize,
                        anchor="start",
                    )
                ]
            )
    out += [t.svg() for t in placer.texts]
    out.append("</svg>")
    return "\n".join(out) + "\n"
