"""``layoutmvs.eval.plan_eval``: the storey plan's metrics against hand computations on boxes."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from layoutmvs.eval.plan_eval import (
    area_error,
    evaluate_plan,
    match_rooms,
    opening_precision,
    opening_recall,
    opening_scores,
    overlap_ratio,
    plan_iou,
    room_ious,
    wall_thickness_error,
)
from layoutmvs.formats.plan import PlanOpening, PlanRoom, PlanSettings, PlanWall, StoreyPlan


def box(x0, y0, x1, y1):
    return [[x0, y0], [x1, y0], [x1, y1], [x0, y1]]


TRUE = {"A": box(0, 0, 4, 3), "B": box(4.2, 0, 8.2, 3)}


def test_plan_iou_of_the_unions() -> None:
    plan = [box(0, 0, 4, 3), box(4, 0, 8, 3)]  # 24 m^2; truth 24 m^2 in two parts with a 0.2 m gap
    # intersection: [0, 4] x 3 + [4.2, 8] x 3 = 12 + 11.4; union: 24 + 0.2 * 3 (B's x 8..8.2) = 24.6
    assert plan_iou(plan, list(TRUE.values())) == pytest.approx((12 + 11.4) / 24.6)
    assert plan_iou(list(TRUE.values()), list(TRUE.values())) == pytest.approx(1.0)


def test_rooms_are_matched_by_their_views() -> None:
    room_of = {"a1": "A", "a2": "A", "b1": "B", "b2": "B", "b3": "B"}
    # plan room 0 holds a1, a2, b1 (mostly A); room 1 holds b2, b3; room 2 holds no known view
    match = match_rooms([["a1", "a2", "b1"], ["b2", "b3"], ["zz"]], room_of)
    assert match == {0: "A", 1: "B"}
    # one plan room holding both rooms' views: matched to the one with most of them
    assert match_rooms([["a1", "b1", "b2"]], room_of) == {0: "B"}
    assert match_rooms([], room_of) == {}


def test_room_iou_area_error_and_overlap() -> None:
    plan = [box(0, 0, 4, 2), box(4.2, 0, 8.2, 3.3)]
    match = {0: "A", 1: "B"}
    ious = room_ious(plan, TRUE, match)
    assert ious[0] == pytest.approx(8 / 12) and ious[1] == pytest.approx(12 / 13.2)
    assert area_error(plan, TRUE, match) == pytest.approx(0.5 * (4 / 12 + 1.2 / 12))
    assert area_error(plan, TRUE, {}) is None
    assert overlap_ratio(list(TRUE.values())) == 0.0
    # two 2 x 2 squares overlapping by 1 x 2: 2 / union 6
    assert overlap_ratio([box(0, 0, 2, 2), box(1, 0, 3, 2)]) == pytest.approx(2 / 6)


def test_opening_recall_and_wall_thickness_error() -> None:
    true_open = [{"rooms": ["A", "B"], "center": [4.1, 1.5]}, {"rooms": ["A", "C"], "center": [2.0, 3.1]}]
    plan_to_true = {"R1": "A", "R2": "B", "R3": "C"}
    near = [{"rooms": ["R2", "R1"], "center": [4.1, 1.9]}]  # 0.4 m off: found; the A|C one is missing
    assert opening_recall(true_open, near, plan_to_true) == 0.5
    far = [{"rooms": ["R1", "R2"], "center": [4.1, 2.1]}]  # 0.6 m off
    assert opening_recall(true_open, far, plan_to_true) == 0.0
    wrong_pair = [{"rooms": ["R1", "R3"], "center": [4.1, 1.5]}]
    assert opening_recall(true_open[:1], wrong_pair, plan_to_true) == 0.0
    assert opening_recall([], near, plan_to_true) is None
    # precision: of the plan's openings, the share matching a true one (one used once: a duplicate is false)
    two = near + [{"rooms": ["R1", "R2"], "center": [4.1, 1.6]}, {"rooms": ["R3", "R1"], "center": [2.2, 3.0]}]
    assert opening_precision(true_open, two, plan_to_true) == pytest.approx(2 / 3)
    assert opening_recall(true_open, two, plan_to_true) == 1.0
    assert opening_precision(true_open, far, plan_to_true) == 0.0
    assert opening_precision(true_open, [], plan_to_true) is None and opening_precision([], near, plan_to_true) is None
    # both from one matching, as evaluate_plan reports them
    assert opening_scores(true_open, two, plan_to_true) == (1.0, pytest.approx(2 / 3))
    assert opening_scores([], two, plan_to_true) == (None, None)
    true_walls = [
        {"rooms": ["A", "B"], "line": [[4.1, 0], [4.1, 3]], "thickness": 0.2},
        {"rooms": ["A"], "line": [[0, 0], [0, 3]], "thickness": 0.15},
    ]
    plan_walls = [
        {"rooms": ["R1", "R2"], "line": [[4.12, 0], [4.12, 3]], "thickness": 0.17},
        {"rooms": ["R1"], "line": [[-0.1, 0], [-0.1, 3]], "thickness": 0.15},
    ]
    assert wall_thickness_error(true_walls, plan_walls, plan_to_true) == pytest.approx(0.03)
    assert wall_thickness_error([], plan_walls, plan_to_true) is None


def test_evaluate_plan_reads_the_truth_from_the_scene_or_scene_json(tmp_path) -> None:
    rooms = (
        PlanRoom("R1", None, ("room0",), tuple(map(tuple, TRUE["B"])), 12.0, 14.0, 0.0, 2.7, 2.7, ("b1",), ()),
        PlanRoom("R2", None, ("room1",), tuple(map(tuple, box(0, 0, 4, 2.5))), 10.0, 13.0, 0.0, 2.7, 2.7, ("a1",), ()),
    )
    walls = (PlanWall("W1", ("R1", "R2"), ((4.1, 0.0), (4.1, 3.0)), 0.25, "measured"),)
    openings = (PlanOpening("O1", "W1", ("R1", "R2"), (4.1, 1.2), 0.9, "door", ("a1",)),)
    plan = StoreyPlan("m", PlanSettings(), None, (), rooms, walls, openings)
    panos = [SimpleNamespace(id="a1", room="A"), SimpleNamespace(id="b1", room="B")]
    true_rooms = [SimpleNamespace(id=k, floor_polygon=np.asarray(v)) for k, v in TRUE.items()]
    scene = SimpleNamespace(rooms=true_rooms, panoramas=panos)
    out = evaluate_plan(plan, scene)
    assert out["matched"] == {"R1": "B", "R2": "A"} and out["rooms"] == {"plan": 2, "true": 2}
    assert out["room_iou"] == pytest.approx(0.5 * (1.0 + 10 / 12))
    assert out["area_error"] == pytest.approx(0.5 * (0 + 2 / 12))
    assert out["overlap"] == 0.0 and out["opening_recall"] is None and out["wall_thickness_error"] is None
    # the truth from the raw scene.json (a Scene type without walls / openings)
    (tmp_path / "scene.json").write_text(
        '{"openings": [{"rooms": ["A", "B"], "center": [4.1, 1.5], "width": 0.9, "kind": "door"}],'
        ' "walls": [{"rooms": ["A", "B"], "line": [[4.1, 0], [4.1, 3]], "thickness": 0.2}]}'
    )
    out = evaluate_plan(plan, scene, tmp_path)
    assert out["opening_recall"] == 1.0 and out["wall_thickness_error"] == pytest.approx(0.05)
    # or from the Scene's own attributes when it has them
    scene.openings = [SimpleNamespace(rooms=("A", "B"), center=(4.1, 2.0), width=0.9, kind="door")]
    assert evaluate_plan(plan, scene, tmp_path)["opening_recall"] == 0.0  # 0.8 m off
