"""The doorway evidence of a cross-room hypothesis: floor and walls seen through the doorway, on texture that pins a
position (layoutmvs.pipeline.register_doorway)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import shapely
from shapely.geometry import Polygon

from layoutmvs.pipeline.register_cross import CrossConfig, _verify, top_views
from layoutmvs.pipeline.register_doorway import (
    free_space,
    isotropy,
    perimeter,
    textured_blob_area,
    wall_evidence,
)
from layoutmvs.pipeline.register_pairs import Hypothesis, make_view, rot2
from layoutmvs.synthetic.generate import GeneratorConfig
from layoutmvs.synthetic.storey import StoreyConfig
from layoutmvs.synthetic.storey_scene import generate_storey_scene

TWO_ROOMS = StoreyConfig(rooms_min=2, rooms_max=2, views_min=1, views_max=1)


@pytest.fixture(scope="module")
def two_rooms():
    scene = generate_storey_scene(2, 0, GeneratorConfig(preset="textured", height=256), TWO_ROOMS)
    pa, pb = scene.panoramas
    h = pa.T_world_cam[2, 3] - scene.rooms[0].floor_z
    T = np.linalg.inv(pa.T_world_cam) @ pb.T_world_cam
    views = [make_view(p.id, p.image, p.layout) for p in scene.panoramas]
    return views, math.atan2(T[1, 0], T[0, 0]), T[:2, 3] / h


def _grid(n: int = 64) -> tuple[np.ndarray, np.ndarray]:
    return np.meshgrid(np.arange(n, dtype=np.float64), np.arange(n, dtype=np.float64))


def test_isotropy_is_low_for_ramps_and_stripes_and_high_for_a_texture_that_varies_both_ways():
    x, y = _grid()
    mask = np.ones(x.shape, dtype=bool)
    inner = (slice(8, -8), slice(8, -8))
    ramp = 0.01 * x + 0.002 * y
    stripes = np.sin(2 * math.pi * x / 9)
    noise = np.random.default_rng(0).normal(size=x.shape)
    assert isotropy(ramp, mask, 7)[inner].max() < 0.05
    assert isotropy(stripes, mask, 7)[inner].max() < 0.05
    assert np.median(isotropy(noise, mask, 7)[inner]) > 0.3
    assert isotropy(np.zeros_like(x), mask, 7).max() == 0.0  # flat: no structure at all


def test_stripes_match_at_any_shift_along_them_and_the_aperture_gate_refuses_them():
    x, y = _grid()
    mask = np.ones(x.shape, dtype=bool)
    stripes = np.sin(2 * math.pi * x / 9) + 0.3 * np.sin(2 * math.pi * y / 97)  # a faint ramp the other way
    shifted = np.roll(stripes, 11, axis=0)  # 11 cells along the stripes: a wrong position, alike
    assert textured_blob_area(stripes, shifted, mask, 7, 0.75, 0.0, 0.05) > 5.0  # NCC alone: a large match
    assert textured_blob_area(stripes, shifted, mask, 7, 0.75, 0.2, 0.05) == 0.0
    noise = np.random.default_rng(1).normal(size=x.shape)
    # a texture that varies both ways matches where it is itself, and the gate keeps it
    assert textured_blob_area(noise, noise, mask, 7, 0.75, 0.2, 0.05) > 0.5 * mask.size * 0.05**2
    assert textured_blob_area(noise, np.roll(noise, 11, axis=0), mask, 7, 0.75, 0.2, 0.05) < 0.01


def test_the_perimeter_walks_the_walls_one_point_per_cell_just_inside():
    square = np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 1.0], [0.0, 1.0]])
    for poly in (square, square[::-1]):  # either orientation
        pts = perimeter(poly, 0.05)
        assert pts.shape == (120, 2)
        shape = Polygon(poly)
        assert shapely.contains_xy(shape, pts[:, 0], pts[:, 1]).all()
        assert np.allclose(shapely.distance(shape.exterior, shapely.points(pts)), 0.01, atol=1e-9)


def _hyp(views, yaw: float, t: np.ndarray) -> Hypothesis:
    """The doorway evidence of B at ``(yaw, t)`` in A's frame (``_verify`` with the cells of that pose)."""
    a, b = views
    cfg = CrossConfig()
    ta, tb = top_views(a, cfg), top_views(b, cfg)
    k = round((yaw - (a.alpha - b.alpha)) / (math.pi / 2)) % 4
    tau = rot2(-a.alpha) @ t  # A's Manhattan frame
    di, dj = (int(round(v / cfg.cell)) for v in (tau[1], tau[0]))
    moved = Polygon(b.polygon @ rot2(yaw).T + t).buffer(0)
    free = free_space(a.shape, moved, max(float(a.shape.distance(moved)), cfg.gap[0]))
    return _verify(a, b, ta, tb, Hypothesis(yaw, np.asarray(t, dtype=np.float64), "test"), k, di, dj, free, cfg)


def test_the_true_pose_scores_far_above_a_shifted_or_flipped_one(two_rooms):
    views, yaw, t = two_rooms
    right = _hyp(views, yaw, t)
    assert right.score >= CrossConfig().link_area  # enough for a link alone
    assert sum(right.walls) > 0.3  # the walls of the other room, seen through the door, count
    a, b = views
    u = rot2(a.alpha)  # A's Manhattan axes: along and across the wall between the rooms
    shifted = [_hyp(views, yaw, t + s * u[:, j]) for j in (0, 1) for s in (-0.5, 0.5)]
    assert max(h.score for h in shifted) < 0.5 * right.score
    # the room turned half a turn about its centre: the same footprint, the door on the far side
    centre = np.asarray(b.shape.centroid.coords[0])
    flipped = _hyp(views, yaw + math.pi, t + 2 * rot2(yaw) @ centre)
    assert flipped.score < 0.3 * right.score


def test_the_walls_through_the_doorway_need_a_free_line_of_sight(two_rooms):
    views, yaw, t = two_rooms
    a, b = views
    cfg = CrossConfig()
    moved = Polygon(b.polygon @ rot2(yaw).T + t).buffer(0)
    free = free_space(a.shape, moved, max(float(a.shape.distance(moved)), cfg.gap[0]))
    free_b = shapely.transform(free, lambda xy: (xy - t) @ rot2(yaw))  # B's frame
    inv_yaw, inv_t = -yaw, -(rot2(-yaw) @ t)
    ways = [wall_evidence(a, b, yaw, t, free, cfg), wall_evidence(b, a, inv_yaw, inv_t, free_b, cfg)]
    assert max(ways) > 0.2
    # the looking view's room alone: no ray of its reaches the other room's walls
    assert wall_evidence(a, b, yaw, t, a.shape, cfg) == 0.0
    assert wall_evidence(b, a, inv_yaw, inv_t, b.shape, cfg) == 0.0
