"""The record builder's one call per view (layoutmvs.methods.record_builder.reconstruction_output): the record, with
the room solve's element fields and the sanitizer's report, and the view's layout range."""

from __future__ import annotations

import numpy as np
import pytest

from layoutmvs.layout.lift import layout_element_planes
from layoutmvs.layout.room_layout import room_element_planes, room_to_layout2d
from layoutmvs.methods.base import ViewEstimate
from layoutmvs.methods.record_builder import (
    RECORD_ELEMENT_FIELDS,
    estimate_layout_range,
    reconstruction_output,
    solved_layout_range,
    view_record,
)

RECT = np.array([[0.0, 0.0], [5.0, 0.0], [5.0, 4.0], [0.0, 4.0]])
H = 64
T = np.array([[1.0, 0, 0, 2.0], [0, 1.0, 0, 1.5], [0, 0, 1.0, 1.4], [0, 0, 0, 1.0]])


def _estimate(info: dict | None = None):
    layout = room_to_layout2d(RECT, 0.0, 2.6, T, H, 2 * H)
    planes = room_element_planes(RECT, 0.0, 2.6, T)
    E = planes.shape[0]
    measured = np.array([True, True] + [False] * (E - 2))
    return ViewEstimate(planes, measured, np.full(E, 0.5), "test", dict(info or {}), {}), layout


def test_a_view_the_room_solve_left_alone_gets_its_own_fields_and_the_layout_range():
    est, layout = _estimate({"note": 1})
    record, rng = reconstruction_output("p0", T, (H, 2 * H), est, layout, ("p1",), "file")
    plain = view_record("p0", T, (H, 2 * H), est, layout, ("p1",), "file")
    assert record.camera_height == pytest.approx(1.4, abs=1e-9) and record.floor_z == pytest.approx(0.0, abs=1e-9)
    assert np.allclose(record.distances, plain.distances, atol=1e-12) and record.method_info == {"note": 1}
    assert all(el.extra == {} for el in plain.elements)  # without room_fields: no element fields
    prior = layout_element_planes(layout, 1.4)[:, 3]
    for e, el in enumerate(record.elements):
        assert list(el.extra) == list(RECORD_ELEMENT_FIELDS)
        assert el.extra["prior_distance"] == pytest.approx(prior[e], abs=1e-6)
        assert el.extra["views_used"] == (["p0"] if e < 2 else []) and el.extra["room_plane"] is None
    assert record.layout_sanitized is None and record.layout_repaired is None
    assert tuple(rng.shape) == (H, 2 * H)
    assert np.allclose(rng.numpy(), estimate_layout_range(est, layout).numpy(), atol=1e-9)


def test_a_solved_view_gets_the_solve_fields_and_its_metric_room_and_the_sanitizer_report():
    E = 2 + len(RECT)
    elements = [
        {"prior_distance": 1.0 + e, "measured_distance": 2.0, "views_used": ["p0", "p1"], "sharpness": 0.5,
         "moved": e == 3, "room_plane": e, "other": "not recorded"}
        for e in range(E)
    ]  # fmt: skip
    est, layout = _estimate({"room_solve": {"elements": elements, "render_room": True}, "after": True})
    report = {"changed": True, "repaired": {"method": "star"}}
    record, rng = reconstruction_output("p0", T, (H, 2 * H), est, layout, layout_sanitized=report)
    assert list(record.method_info) == ["after", "room_solve"] and record.method_info["room_solve"] == {"applied": True}
    for e, el in enumerate(record.elements):
        assert el.extra == {k: elements[e][k] for k in RECORD_ELEMENT_FIELDS}
    assert record.layout_sanitized == report and record.layout_repaired == {"method": "star"}
    solved = solved_layout_range(est, T, (H, 2 * H))
    assert solved is not None and np.allclose(rng.numpy(), solved.numpy(), atol=1e-12)
    assert (rng.numpy() > 0).all()  # the metric room around the camera: every pixel meets a plane
    # without render_room the range is the 2D layout's element map with the planes
    est2, _ = _estimate({"room_solve": {"elements": elements, "render_room": False}})
    assert solved_layout_range(est2, T, (H, 2 * H)) is None
    _, rng2 = reconstruction_output("p0", T, (H, 2 * H), est2, layout)
    assert np.allclose(rng2.numpy(), estimate_layout_range(est2, layout).numpy(), atol=1e-12)


def test_planes_that_do_not_fit_the_layout_are_one_value_error():
    est, layout = _estimate()
    est.planes[1, 3] = -1.0
    with pytest.raises(ValueError, match="panorama 'p0'"):
        reconstruction_output("p0", T, (H, 2 * H), est, layout)
