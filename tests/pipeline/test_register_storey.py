"""The storey check of the cross-room pairs: rooms must not overlap, loops of rooms must close."""

from __future__ import annotations

import math

import numpy as np
from shapely.geometry import Polygon, box

from layoutmvs.pipeline.register_cross import CrossConfig
from layoutmvs.pipeline.register_graph import GraphConfig
from layoutmvs.pipeline.register_pairs import Hypothesis, PairResult
from layoutmvs.pipeline.register_storey import compose, invert, room_overlap, storey_check


def _rot(a: float) -> np.ndarray:
    return np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])


def _pair(a: int, b: int, yaws, pos, score: float, ratio: float, kind: str, noise=(0.0, 0.0)) -> PairResult:
    """An accepted pair of views a, b at their true relative pose (plus ``noise``: yaw, x in a's frame)."""
    t = _rot(-yaws[a]) @ (pos[b] - pos[a])
    h = Hypothesis(yaws[b] - yaws[a] + noise[0], t + [noise[1], 0.0], "test", score=score, kind=kind)
    return PairResult(a, b, [h], h, 0.5, ratio, "accepted")


def _polygons(rooms: list[Polygon], room_of: list[int], yaws, pos) -> list[np.ndarray]:
    """Each view's floor polygon in its camera frame: its room's (world) outline moved by the inverse pose."""
    out = []
    for v, r in enumerate(room_of):
        xy = np.asarray(rooms[r].exterior.coords)[:-1]
        out.append((xy - pos[v]) @ _rot(-yaws[v]).T)
    return out


def test_placements_compose_and_invert():
    p, q = (0.4, np.array([1.0, -2.0])), (-1.1, np.array([0.3, 0.5]))
    x = np.array([0.7, 0.2])
    yaw, t = compose(p, q)
    assert np.allclose(_rot(yaw) @ x + t, _rot(p[0]) @ (_rot(q[0]) @ x + q[1]) + p[1])
    yaw, t = compose(p, invert(p))
    assert abs(yaw) < 1e-12 and np.allclose(t, 0.0)


def test_room_overlap_is_the_shared_fraction_of_the_smaller_room():
    assert room_overlap(box(0, 0, 2, 2), box(1, 0, 2, 1)) == 1.0  # the small one lies inside
    assert abs(room_overlap(box(0, 0, 2, 2), box(1.5, 0, 3.5, 2)) - 0.25) < 1e-12
    assert room_overlap(box(0, 0, 2, 2), box(2.2, 0, 4, 2)) == 0.0


# three rooms in a row: A [0, 2], B [2.2, 4.2], C [4.4, 6.4] (x), each 2 deep, 0.2 walls between; one view each
ROW = [box(0, 0, 2, 2), box(2.2, 0, 4.2, 2), box(4.4, 0, 6.4, 2)]
ROW_YAWS = np.array([0.2, -0.7, 1.9])
ROW_POS = np.array([[1.0, 1.0], [3.1, 0.8], [5.5, 1.2]])


def test_a_link_that_makes_two_rooms_overlap_is_rejected():
    polys = _polygons(ROW, [0, 1, 2], ROW_YAWS, ROW_POS)
    ab = _pair(0, 1, ROW_YAWS, ROW_POS, 1.5, 3.0, "cross-room")
    # B-C, wrong: C 4.4 camera heights off along -x of the world, onto room A (a strong pair alone, as a
    # wrong one can be)
    wrong_pos = ROW_POS.copy()
    wrong_pos[2] -= [4.4, 0.0]
    bc = _pair(1, 2, ROW_YAWS, wrong_pos, 1.2, 3.0, "cross-room")
    # independently: where the link puts room C, and how much of it lands on room A
    c_world = Polygon(polys[2] @ _rot(ROW_YAWS[2]).T + wrong_pos[2])
    shared = c_world.intersection(ROW[0]).area / min(c_world.area, ROW[0].area)
    assert shared > 0.9
    verdicts = [v for _, v in storey_check(3, polys, [], [ab, bc], CrossConfig(), GraphConfig())]
    assert verdicts[0] is None
    assert verdicts[1] is not None and "overlap" in verdicts[1] and f"{100 * shared:.0f} %" in verdicts[1]
    # the same link at the true pose is kept: the rooms lie side by side
    bc_right = _pair(1, 2, ROW_YAWS, ROW_POS, 1.2, 3.0, "cross-room")
    assert [v for _, v in storey_check(3, polys, [], [ab, bc_right], CrossConfig(), GraphConfig())] == [None, None]


def test_the_weakest_link_of_a_loop_that_does_not_close_is_dropped():
    # four rooms, 2 x 2 (0.2 walls): A B over C D; the loop A-B-D-C-A; views one per room
    rooms = [box(0, 0, 2, 2), box(2.2, 0, 4.2, 2), box(0, 2.2, 2, 4.2), box(2.2, 2.2, 4.2, 4.2)]
    yaws = np.array([0.0, 0.5, -1.0, 2.5])
    pos = np.array([[1.0, 1.0], [3.0, 1.2], [0.8, 3.1], [3.3, 3.3]])
    polys = _polygons(rooms, [0, 1, 2, 3], yaws, pos)
    strong = [
        _pair(0, 1, yaws, pos, 1.5, 3.0, "cross-room"),
        _pair(1, 3, yaws, pos, 1.4, 3.0, "cross-room"),
        _pair(2, 3, yaws, pos, 1.3, 3.0, "cross-room"),
    ]
    off = 0.6  # A-C, weakest, 0.6 camera heights off along A's x
    ac = _pair(0, 2, yaws, pos, 1.0, 3.0, "cross-room", noise=(0.0, off))
    # independently: the other three links are exact, so the loop misses by the link's own error, the offset
    # turned into the world: C where A-C puts it against where A-B-D-C puts it
    via_link = pos[0] + _rot(yaws[0]) @ (_rot(-yaws[0]) @ (pos[2] - pos[0]) + [off, 0.0])
    miss = float(np.linalg.norm(via_link - pos[2]))
    assert abs(miss - off) < 1e-9 and miss > GraphConfig().cycle_t
    verdicts = [v for _, v in storey_check(4, polys, [], strong + [ac], CrossConfig(), GraphConfig())]
    assert verdicts[:3] == [None, None, None]
    assert verdicts[3] is not None and "loop" in verdicts[3] and f"{miss:.3f} camera heights" in verdicts[3]
    # the same link at the truth closes the loop and is kept
    right = _pair(0, 2, yaws, pos, 1.0, 3.0, "cross-room")
    assert all(v is None for _, v in storey_check(4, polys, [], strong + [right], CrossConfig(), GraphConfig()))


def test_cross_room_pairs_are_kept_only_when_the_pairs_between_two_rooms_agree():
    # rooms: {0, 1} (a same-room pair), {2, 3} (one), {4}, {5}
    yaws = np.array([0.3, 1.0, -0.5, 2.0, 0.1, -1.2])
    pos = np.array([[0.0, 0.0], [1.0, 0.5], [3.0, 0.0], [3.5, 1.2], [0.0, 3.0], [6.0, 0.0]])
    rooms = [box(-0.5, -0.5, 1.5, 1.0), box(2.4, -0.6, 4.4, 1.8), box(-0.8, 2.2, 0.8, 3.8), box(5.0, -1.0, 7.0, 1.0)]
    polys = _polygons(rooms, [0, 0, 1, 1, 2, 3], yaws, pos)
    same = [_pair(0, 1, yaws, pos, 0.8, 2.0, "same-room"), _pair(2, 3, yaws, pos, 0.8, 2.0, "same-room")]
    cross = [
        _pair(0, 2, yaws, pos, 1.0, 1.8, "cross-room"),  # two agreeing pairs between rooms {0, 1} and {2, 3}
        _pair(1, 3, yaws, pos, 0.4, 1.7, "cross-room"),
        _pair(0, 3, yaws, pos, 0.25, 1.9, "cross-room", noise=(0.0, 1.0)),  # a third, one camera height off
        _pair(1, 4, yaws, pos, 1.2, 3.0, "cross-room"),  # alone, strong
        _pair(3, 5, yaws, pos, 0.5, 1.8, "cross-room"),  # alone, weak
    ]
    verdicts = [v for _, v in storey_check(6, polys, same, cross, CrossConfig(), GraphConfig())]
    assert verdicts[0] is None and verdicts[1] is None
    assert verdicts[2] is not None and "disagrees" in verdicts[2]
    assert verdicts[3] is None
    assert verdicts[4] is not None and "only pair" in verdicts[4]
    # two agreeing pairs, neither strong (each below what a link needs of its strongest pair): both refused
    weak = [_pair(0, 2, yaws, pos, 0.5, 1.8, "cross-room"), _pair(1, 3, yaws, pos, 0.4, 1.7, "cross-room")]
    assert max(0.5, 0.4) < CrossConfig().link_area
    verdicts = [v for _, v in storey_check(6, polys, same, weak, CrossConfig(), GraphConfig())]
    assert all(v is not None and "strongest" in v for v in verdicts)


def test_two_rival_placements_of_two_rooms_reject_both():
    yaws = np.array([0.0, 0.4, 0.4])
    pos = np.array([[1.0, 1.0], [3.1, 0.8], [3.1, 0.8]])
    polys = _polygons(ROW, [0, 1, 1], yaws, pos)
    same = [_pair(1, 2, yaws, pos, 0.8, 2.0, "same-room")]
    # two pairs between the rooms of A and of B, 0.8 camera heights apart, evidence 0.9 and 0.8: ambiguous
    cross = [
        _pair(0, 1, yaws, pos, 0.9, 3.0, "cross-room"),
        _pair(0, 2, yaws, pos, 0.8, 3.0, "cross-room", noise=(0.0, 0.8)),
    ]
    verdicts = [v for _, v in storey_check(3, polys, same, cross, CrossConfig(), GraphConfig())]
    assert verdicts[0] is not None and "two placements" in verdicts[0]
    assert verdicts[1] is not None and "disagrees" in verdicts[1]
    # with the rival at a fifth of the evidence the better placement is kept (0.9 / 0.18 >= the ratio)
    cross[1] = _pair(0, 2, yaws, pos, 0.18, 3.0, "cross-room", noise=(0.0, 0.8))
    assert 0.9 / 0.18 >= CrossConfig().ratio
    verdicts = [v for _, v in storey_check(3, polys, same, cross, CrossConfig(), GraphConfig())]
    assert verdicts[0] is None and "disagrees" in str(verdicts[1])


def test_a_link_onto_a_room_placed_by_an_earlier_link_is_rejected():
    # A-B placed first (strong, right); then C-A, wrong, puts room C onto room B (not onto A): the check must
    # compare C with B where the A-B link put B, not in B's own frame
    yaws = np.array([0.2, 2.4, 1.9])
    pos = np.array([[1.0, 1.0], [3.9, 1.7], [5.5, 1.2]])
    polys = _polygons(ROW, [0, 1, 2], yaws, pos)
    ab = _pair(0, 1, yaws, pos, 1.5, 3.0, "cross-room")
    wrong_pos = pos.copy()
    wrong_pos[2] -= [2.2, 0.0]  # room C exactly on room B
    ac = _pair(0, 2, yaws, wrong_pos, 1.2, 3.0, "cross-room")
    c_on = Polygon(polys[2] @ _rot(yaws[2]).T + wrong_pos[2])
    assert room_overlap(c_on, ROW[1]) > 0.99 and room_overlap(c_on, ROW[0]) == 0.0
    # B's room in B's own frame (where a check that forgot A-B's placement would look) is clear of C there
    b_own = Polygon(polys[1]).buffer(-0.05)
    c_in_a = Polygon((np.asarray(c_on.exterior.coords)[:-1] - pos[0]) @ _rot(-yaws[0]).T)
    assert room_overlap(b_own, c_in_a) < 0.1
    verdicts = [v for _, v in storey_check(3, polys, [], [ab, ac], CrossConfig(), GraphConfig())]
    assert verdicts[0] is None
    assert verdicts[1] is not None and "overlap" in verdicts[1]
    # the same link at the truth is kept
    ac_right = _pair(0, 2, yaws, pos, 1.2, 3.0, "cross-room")
    assert [v for _, v in storey_check(3, polys, [], [ab, ac_right], CrossConfig(), GraphConfig())] == [None, None]
