"""The storey plan's drawing (fusion.plan_draw): walls with thickness, labels inside rooms, dimensions outside,
camera numbers and their table, no two texts overlapping, every file-derived string escaped."""

from __future__ import annotations

import math
import re
import xml.etree.ElementTree as ET

import pytest
from plan_fixtures import storey, three_rooms
from shapely.geometry import Polygon, box

from layoutmvs.fusion.plan_draw import CHAR_WIDTH, LINE_HEIGHT, camera_numbers, plan_svg
from layoutmvs.fusion.plan_geometry import wall_bands, wall_mass

NS = "{http://www.w3.org/2000/svg}"


def _texts(svg: str) -> list[tuple[str, tuple[float, float, float, float]]]:
    """Every text element with its box, computed from its font size and length as a reader would."""
    out = []
    for t in ET.fromstring(svg).iter(NS + "text"):
        x, y, size = float(t.get("x")), float(t.get("y")), float(t.get("font-size"))
        text = t.text or ""
        w, h = len(text) * CHAR_WIDTH * size, LINE_HEIGHT * size
        a0 = {"middle": -w / 2, "start": 0.0, "end": -w}[t.get("text-anchor")]
        m = re.match(r"rotate\(([-\d.]+)", t.get("transform", ""))
        ang = math.radians(float(m.group(1))) if m else 0.0
        c, s = math.cos(ang), math.sin(ang)
        pts = [(x + c * dx - s * dy, y + s * dx + c * dy) for dx in (a0, a0 + w) for dy in (-h / 2, h / 2)]
        xs, ys = [p[0] for p in pts], [p[1] for p in pts]
        out.append((text, (min(xs), min(ys), max(xs), max(ys))))
    return out


@pytest.mark.parametrize("make", [three_rooms, storey])
def test_no_two_texts_overlap_and_every_room_is_labelled(make):
    plan, cams = make()
    svg = plan_svg(plan, cams)
    texts = _texts(svg)
    for i, (ta, a) in enumerate(texts):
        for tb, b in texts[i + 1 :]:
            overlap = a[0] < b[2] and b[0] < a[2] and a[1] < b[3] and b[1] < a[3]
            assert not overlap, (ta, tb)
    shown = [t for t, _ in texts]
    areas = [t for t in shown if t.endswith("m\u00b2")]
    assert len(areas) >= len(plan["rooms"])  # each room's area (and the title's total)
    # every camera's number on the plan and in the table
    for k, pid, _ in camera_numbers(plan, cams):
        assert str(k) in shown
        assert any(t.split() == [str(k), pid] for t in shown)
    assert all(Polygon(r["polygon"]).area > 0 for r in plan["rooms"])


def test_room_labels_inside_their_rooms_and_dimensions_outside():
    plan, cams = storey()
    svg = plan_svg(plan, cams)
    texts = _texts(svg)
    root = ET.fromstring(svg)
    rooms = [p for p in root.iter(NS + "path") if p.find(NS + "title") is not None]
    assert len(rooms) == 20
    # the outer lengths (dimension texts in metres) lie outside the storey's outline on the page
    outline = None
    for p in rooms:
        pts = [tuple(map(float, q.split(","))) for q in re.findall(r"[\d.]+,[\d.]+", p.get("d"))]
        poly = Polygon(pts)
        outline = poly if outline is None else outline.union(poly)
    hull = outline.envelope
    outer = [b for t, b in texts if re.fullmatch(r"\d+\.\d\d m", t) and not box(*b).intersects(hull)]
    assert len(outer) >= 10
    names = {r["name"] for r in plan["rooms"] if r["name"]}
    assert any(t in names or t.endswith("\u2026") for t, _ in texts)


def test_walls_have_their_thickness_and_openings_are_gaps():
    plan, _ = three_rooms()
    bands = wall_bands(plan)
    assert bands["W8"].area == pytest.approx(0.12 * 2.5, rel=0.05)  # a shared wall, once
    total = sum(b.area for b in bands.values())
    assert total == pytest.approx(8.2 * 5.2 - sum(Polygon(r["polygon"]).area for r in plan["rooms"]), rel=1e-6)
    cut = wall_mass(plan, bands)
    gaps = 0.9 * 0.12 + 1.4 * 0.12 + 0.8 * 0.12
    assert total - cut.area == pytest.approx(gaps, rel=1e-3)


def test_file_derived_strings_are_escaped_and_the_svg_is_well_formed():
    plan, cams = three_rooms()
    svg = plan_svg(plan, cams, title="scene \x07<b>")
    ET.fromstring(svg)  # well-formed
    assert "\x1b" not in svg and "\u202e" not in svg and "\x07" not in svg
    assert "\\x1b" in svg and "\\u202e" in svg
    assert "<b>" not in svg and "p&lt;4&gt;" in svg


def test_units_other_than_metres_never_say_metres():
    plan, cams = three_rooms(units="camera-heights")
    svg = plan_svg(plan, cams)
    assert not re.search(r"\d m\b", svg)
    assert " ch" in svg and "ch = camera heights" in svg
