"""Cross-room registration with *predicted* layouts (:mod:`layoutmvs.pipeline.register_cross_floor`): two rooms
linked through their doorway from the floor alone, whatever the predicted walls say."""

from __future__ import annotations

import math

import numpy as np
import pytest
from shapely import contains_xy

from layoutmvs.pipeline.register import RegisterConfig, register_views
from layoutmvs.pipeline.register_cross_floor import (
    CrossFloorConfig,
    cross_floor_pair,
    cross_floor_views,
)
from layoutmvs.pipeline.register_floor import floor_views
from layoutmvs.pipeline.register_pairs import make_view
from layoutmvs.synthetic.generate import GeneratorConfig
from layoutmvs.synthetic.storey import StoreyConfig
from layoutmvs.synthetic.storey_scene import generate_storey_scene

# two rooms joined by a door, one panorama each (the storey of tests/pipeline/test_register_cross.py)
TWO_ROOMS = StoreyConfig(rooms_min=2, rooms_max=2, views_min=1, views_max=1)
ON = RegisterConfig(cross_room=True)


@pytest.fixture(scope="module")
def storey():
    return generate_storey_scene(2, 0, GeneratorConfig(preset="textured", height=256), TWO_ROOMS)


@pytest.fixture(scope="module")
def predicted(storey):
    """The shipped layout network's layouts of the two panoramas (their walls are off, as a network's are)."""
    from layoutmvs.systems.layout_predict import LayoutPredictor

    predictor = LayoutPredictor()
    return [predictor(p.image)[0] for p in storey.panoramas]


def _truth(scene) -> tuple[float, np.ndarray]:
    """Yaw (rad) and position (camera heights) of view 1 in view 0's frame, from the poses alone."""
    pa, pb = scene.panoramas
    h = pa.T_world_cam[2, 3] - scene.rooms[0].floor_z
    T = np.linalg.inv(pa.T_world_cam) @ pb.T_world_cam
    return math.atan2(T[1, 0], T[0, 0]), T[:2, 3] / h


def _yaw_err(a: float, b: float) -> float:
    return abs(math.degrees((a - b + math.pi) % (2 * math.pi) - math.pi))


def test_predicted_layouts_link_two_rooms_at_their_true_pose(storey, predicted):
    pa, pb = storey.panoramas
    images = [pa.image, pb.image]
    off = register_views(["a", "b"], images, predicted, predicted=[True, True])[0]
    assert off.component.tolist() == [-1, -1]  # without the cross-room step the rooms stay apart
    graph, pairs, rec = register_views(["a", "b"], images, predicted, ON, predicted=[True, True])
    assert graph.component.tolist() == [0, 0], pairs[0].why
    acc = pairs[0].accepted
    assert acc is not None and acc.kind == "cross-room" and acc.source.startswith("cross-floor")
    assert pairs[0].accepted_by == rec.pairs[0].accepted_by == "cross-room"
    yaw, t = _truth(storey)
    assert _yaw_err(acc.yaw, yaw) < 1.0 and np.linalg.norm(acc.t - t) < 0.05
    assert acc.score == pytest.approx(sum(acc.doorway)) and acc.score >= CrossFloorConfig().min_area
    assert math.isfinite(acc.floor)  # the search's z-score, recorded
    # the predicted walls are off: the layouts' own cross-room step (given layouts) does not find this pose
    given = register_views(["a", "b"], images, predicted, ON)[1][0]
    assert given.accepted is None or not given.accepted.source.startswith("cross-floor")


def test_the_top_views_keep_the_predicted_walls_uncertainty_out(storey, predicted):
    p = storey.panoramas[0]
    view = make_view("a", p.image, predicted[0])
    cfg = CrossFloorConfig()
    tv = cross_floor_views(view, 0.3, cfg)
    n = int(round(2 * cfg.extent / cfg.cell))
    c = -cfg.extent + (np.arange(n) + 0.5) * cfg.cell
    g = np.stack(np.meshgrid(c, c), axis=-1)
    inner, outer = view.shape.buffer(-cfg.margin), view.shape.buffer(cfg.margin)
    for k in range(4):  # the grid in the camera frame: X = R(alpha - k pi/2) u
        a = 0.3 - k * math.pi / 2
        q = g @ np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]]).T
        assert tv.seen[k].any() and tv.past[k].any()
        assert not (tv.seen[k] & ~contains_xy(inner, q[..., 0], q[..., 1])).any()  # inside: the shrunk room
        assert not (tv.past[k] & contains_xy(outer, q[..., 0], q[..., 1])).any()  # beyond: past the grown one
        assert not ((tv.seen[k] | tv.past[k]) & (np.hypot(q[..., 0], q[..., 1]) >= cfg.radius)).any()
        assert (tv.inside[k][~tv.seen[k]] == 0).all() and (tv.beyond[k][~tv.past[k]] == 0).all()


def test_a_strict_ratio_or_an_untextured_storey_links_nothing(storey, predicted):
    pa, pb = storey.panoramas
    va, vb = make_view("a", pa.image, predicted[0]), make_view("b", pb.image, predicted[1])
    alphas = tuple(floor_views(p.image).alpha for p in storey.panoramas)  # the panoramas' own lines
    ta, tb = (cross_floor_views(v, al) for v, al in zip((va, vb), alphas, strict=True))
    strict = cross_floor_pair(va, vb, ta, tb, 0, 1, CrossFloorConfig(ratio=1e3))
    assert strict.accepted is None and "rival" in strict.why and len(strict.hypotheses) > 1
    assert strict.accepted_by is None
    flat = generate_storey_scene(2, 0, GeneratorConfig(preset="textureless", height=256), TWO_ROOMS)
    images = [p.image for p in flat.panoramas]
    graph, pairs, rec = register_views(["a", "b"], images, predicted, ON, predicted=[True, True])
    assert graph.component.tolist() == [-1, -1] and rec.unregistered == ["a", "b"]
    assert pairs[0].accepted is None and "cross-room (floor)" in pairs[0].why
