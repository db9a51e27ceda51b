"""Cross-room registration: two panoramas of neighbouring rooms linked through the doorway between them."""

from __future__ import annotations

import math

import numpy as np
import pytest
from shapely import contains_xy

from layoutmvs.pipeline.register import RegisterConfig, register_views
from layoutmvs.pipeline.register_cross import CrossConfig, _grid, cross_pair, evidence, top_views
from layoutmvs.pipeline.register_pairs import make_view, register_pair
from layoutmvs.synthetic.generate import GeneratorConfig
from layoutmvs.synthetic.storey import StoreyConfig
from layoutmvs.synthetic.storey_scene import generate_storey_scene

# the smallest storey that has a door: two rooms, one panorama each (256 rows: the doorway is a few columns)
TWO_ROOMS = StoreyConfig(rooms_min=2, rooms_max=2, views_min=1, views_max=1)


def _storey(preset: str):
    return generate_storey_scene(2, 0, GeneratorConfig(preset=preset, height=256), TWO_ROOMS)


@pytest.fixture(scope="module")
def storey():
    return _storey("textured")


def _truth(scene) -> tuple[float, np.ndarray, float]:
    """Yaw (rad), position (camera heights) of view 1 in view 0's frame, and the camera height (m)."""
    pa, pb = scene.panoramas
    h = pa.T_world_cam[2, 3] - scene.rooms[0].floor_z
    T = np.linalg.inv(pa.T_world_cam) @ pb.T_world_cam
    return math.atan2(T[1, 0], T[0, 0]), T[:2, 3] / h, h


ON = RegisterConfig(cross_room=True)  # the cross-room step is opt-in (--cross-room)


def _yaw_err(a: float, b: float) -> float:
    return abs(math.degrees((a - b + math.pi) % (2 * math.pi) - math.pi))


def test_the_two_rooms_of_a_storey_are_linked_at_their_true_relative_pose(storey):
    pa, pb = storey.panoramas
    assert pa.room != pb.room and storey.openings  # two rooms, joined by a door only
    views = [make_view(p.id, p.image, p.layout) for p in storey.panoramas]
    assert register_pair(views[0], views[1], 0, 1).accepted is None  # the layouts alone cannot link them
    off = register_views(["a", "b"], [pa.image, pb.image], [pa.layout, pb.layout])[0]
    assert off.component.tolist() == [-1, -1]  # the default (no cross-room step) leaves the rooms apart
    graph, pairs, rec = register_views(["a", "b"], [pa.image, pb.image], [pa.layout, pb.layout], ON)
    assert graph.component.tolist() == [0, 0]
    yaw, t, h = _truth(storey)
    acc = pairs[0].accepted
    assert acc is not None and acc.kind == "cross-room" and rec.pairs[0].kind == "cross-room"
    assert pairs[0].accepted_by == rec.pairs[0].accepted_by == "cross-room"
    assert _yaw_err(acc.yaw, yaw) < 1.0 and np.linalg.norm(acc.t - t) < 0.05
    # the gap between the two floors is the wall's thickness (the storey's, in camera heights)
    thickness = storey.metadata["storey"]["thickness"] / h
    assert acc.gap == pytest.approx(thickness, abs=0.05)
    # the graph's poses: view b where the truth puts it in a's frame
    c, s = math.cos(-graph.yaw[0]), math.sin(-graph.yaw[0])
    rel = np.array([[c, -s], [s, c]]) @ (graph.position[1] - graph.position[0])
    assert np.linalg.norm(rel - t) < 0.05 and _yaw_err(graph.yaw[1] - graph.yaw[0], yaw) < 1.0
    assert pairs[0].ratio >= CrossConfig().ratio and pairs[0].margin > 0


def test_the_top_views_split_the_floor_into_inside_and_beyond_the_layout(storey):
    view = make_view("a", storey.panoramas[0].image, storey.panoramas[0].layout)
    tv = top_views(view)
    g = _grid(CrossConfig())
    for k in range(4):  # the grid in the camera frame: X = R(alpha - k pi/2) u
        a = view.alpha - k * math.pi / 2
        p = g @ np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]]).T
        inside = contains_xy(view.shape, p[..., 0], p[..., 1])
        assert tv.seen[k].sum() > 0.8 * inside.sum() and not (tv.seen[k] & ~inside).any()
        assert not (tv.past[k] & inside).any() and tv.past[k].sum() > 10 * tv.seen[k].sum()
        assert tv.mask[k].sum() == inside.sum()


def test_the_doorway_evidence_peaks_at_the_truth(storey):
    views = [make_view(p.id, p.image, p.layout) for p in storey.panoramas]
    ta, tb = (top_views(v) for v in views)
    yaw, t, _ = _truth(storey)
    cfg = CrossConfig()
    k = round((yaw - (views[0].alpha - views[1].alpha)) / (math.pi / 2)) % 4
    a = -views[0].alpha
    tau = np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]]) @ t  # in A's Manhattan frame
    di, dj = (int(round(v)) for v in (tau[1] / cfg.cell, tau[0] / cfg.cell))
    right = sum(evidence(ta, tb, k, di, dj, cfg))
    assert right > cfg.min_area
    for ddi, ddj in ((0, 10), (10, 0), (-10, 0), (0, -10)):  # half a camera height off
        assert sum(evidence(ta, tb, k, di + ddi, dj + ddj, cfg)) < 0.5 * right


def test_no_doorway_evidence_is_refused_and_no_pose_guessed():
    flat = _storey("textureless")  # the same storey, untextured: nothing to see through the door
    pa, pb = flat.panoramas
    graph, pairs, rec = register_views(["a", "b"], [pa.image, pb.image], [pa.layout, pb.layout], ON)
    assert graph.component.tolist() == [-1, -1] and rec.unregistered == ["a", "b"]
    assert pairs[0].accepted is None and "cross-room" in pairs[0].why
    assert all(r.why for r in rec.panoramas) and np.isnan(graph.position).all()


def test_an_ambiguous_cross_room_pair_is_refused_by_the_ratio_test(storey):
    views = [make_view(p.id, p.image, p.layout) for p in storey.panoramas]
    ta, tb = (top_views(v) for v in views)
    strict = cross_pair(views[0], views[1], ta, tb, 0, 1, CrossConfig(ratio=1e3))  # no rival is that much worse
    assert strict.accepted is None and "rival" in strict.why and len(strict.hypotheses) > 1
    off = register_views(
        ["a", "b"],
        [p.image for p in storey.panoramas],
        [p.layout for p in storey.panoramas],
        RegisterConfig(cross_room=True, cross=CrossConfig(ratio=1e3)),
    )[0]
    assert off.component.tolist() == [-1, -1]  # the register step with the strict ratio links nothing
