"""``fusion.polygons.as_polygon``: a valid polygon of any outline a view's layout gives, never a GEOS error."""

from __future__ import annotations

import numpy as np
import pytest
import shapely
from shapely.errors import GEOSException
from shapely.geometry import Polygon

from layoutmvs.fusion.polygons import as_polygon

# Self-crossing outlines with vertices a few tenths of a micrometre off a grid: snapping them to the 1 um grid
# raises GEOS's "unable to assign free hole to a shell" (found by a random search; a 50-panorama storey's
# pseudo-labels crashed on one).
FREE_HOLE = [
    [[2.9999997, 0.0], [-3e-07, 1.0], [2.0, 1.9999997], [3.0, 0.9999997], [2.9999997, 2.0000003]],
    [[3.0000003, 1.0000006], [-3e-07, 3.0000003], [3.0, 1.0], [1.9999997, 0.9999997], [-3e-07, 0.9999997]],
    [
        [2.9999997, 2.9999997],
        [-3e-07, 2.0000003],
        [0.0, 3.0],
        [3.0000006, 2.9999997],
        [1.0, 2.0000006],
        [1.9999997, 0.0],
    ],
]


# Two of them whose repaired region is a room-sized polygon (the others collapse to slivers once snapped).
FREE_HOLE_ROOMS = [
    [[2.0000003, 4.9999997], [3.0000006, 4.9999997], [3.9999997, 3.9999997], [4.0000003, 0.0], [0.9999997, 3.0],
     [3.0000003, 3.0], [3.0000003, 5.0]],
    [[4.0000003, 2.0000006], [1.0000006, 2.0000006], [2.0000006, 2.0000003], [4.0000003, 0.0], [4.0, 4.9999997],
     [1.0, 5.0000006], [1.0000006, 5.0000006], [4.0, 5.0000003]],
]  # fmt: skip


@pytest.mark.parametrize("xy", FREE_HOLE + FREE_HOLE_ROOMS)
def test_an_outline_geos_cannot_snap_gives_a_valid_polygon_not_an_error(xy) -> None:
    with pytest.raises(GEOSException, match="free hole"):
        shapely.set_precision(Polygon(xy), 1e-6)  # the failure this guards against
    poly = as_polygon(xy)
    assert poly.geom_type == "Polygon" and poly.is_valid
    if not poly.is_empty:
        coords = np.asarray(poly.exterior.coords)
        assert np.abs(coords * 1e6 - np.round(coords * 1e6)).max() < 1e-3  # on the 1 um grid


@pytest.mark.parametrize("xy", FREE_HOLE_ROOMS)
def test_a_room_geos_cannot_snap_keeps_its_region(xy) -> None:
    """The region is GEOS's own repair of the outline (its largest polygon), to the snapping's rounding."""
    parts = shapely.make_valid(Polygon(xy))
    largest = max((g for g in getattr(parts, "geoms", [parts]) if g.geom_type == "Polygon"), key=lambda g: g.area)
    poly = as_polygon(xy)
    assert largest.area > 1.0
    assert poly.symmetric_difference(largest).area < 1e-5 * largest.area


def test_a_simple_outline_is_snapped_and_kept() -> None:
    xy = [[0.0, 0.0], [4.0000004, 0.0], [4.0, 3.0], [0.0, 3.0000002]]
    poly = as_polygon(xy)
    assert poly.is_valid and poly.area == pytest.approx(12.0, abs=1e-5)
    assert sorted(map(tuple, np.round(np.asarray(poly.exterior.coords)[:-1], 6))) == [(0, 0), (0, 3), (4, 0), (4, 3)]
