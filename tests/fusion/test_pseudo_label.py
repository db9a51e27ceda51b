"""``layoutmvs.fusion.pseudo_label``: pseudo-labels and agreement weights of ``layoutmvs adapt``.

The records are built from the true rooms of generated scenes (their true element planes, from
``room_element_planes``, independently of the fusion code); the expected labels come from the scene's own
true 2D layouts (the renderer's) and from ``horizonnet_targets`` (which lifts the corners and projects
them again: another path than the pseudo-label's ray casting).
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from layoutmvs.formats.record_types import ViewRecord
from layoutmvs.fusion.pseudo_label import agreement_weight, column_latitudes, median_boundary, pseudo_labels
from layoutmvs.layout.room_layout import room_element_planes
from layoutmvs.layout.targets import horizonnet_targets
from layoutmvs.methods import ViewEstimate
from layoutmvs.methods.record_builder import record_from_estimate
from layoutmvs.synthetic.generate import GeneratorConfig, generate_scene

H = 64
W = 2 * H


def _true_records(scene):
    room = scene.rooms[0]
    out = []
    for p in scene.panoramas:
        planes = room_element_planes(room.floor_polygon, room.floor_z, room.ceiling_z, p.T_world_cam)
        E = planes.shape[0]
        est = ViewEstimate(planes, np.ones(E, bool), np.ones(E), "truth")
        rec = record_from_estimate(p.id, p.T_world_cam, (H, W), est, p.layout)
        out.append(ViewRecord.from_json(rec, f"true record {p.id}"))
    return out


@pytest.fixture(scope="module")
def scene():
    cfg = GeneratorConfig(preset="textured", height=H, views_min=3, views_max=3, supersample=1, shapes=("L",))
    return generate_scene(3, 0, cfg)


@pytest.mark.parametrize("label", ["fused", "median"])
def test_true_records_give_the_true_layouts(scene, label: str) -> None:
    labels, fused, skipped = pseudo_labels(_true_records(scene), H, label=label)
    assert not skipped and [lab.pano_id for lab in labels] == [p.id for p in scene.panoramas]
    (room,) = fused["rooms"]
    assert sorted(room["views"]) == ["p0", "p1", "p2"]
    for lab, p in zip(labels, scene.panoramas, strict=True):
        true = p.layout  # the renderer's layout
        assert lab.layout.num_corners == true.num_corners
        assert np.allclose(lab.layout.corners, true.corners, atol=1e-3)
        assert np.array_equal(lab.layout.occluded, true.occluded)
        boundary, corner = horizonnet_targets(true, width=W)
        assert np.allclose(lab.boundary, boundary, atol=1e-4)
        assert np.allclose(lab.corner, corner, atol=1e-5)
        assert (lab.votes == 3).all()  # every view's polygon is the whole room: every view votes everywhere
        assert np.nanmax(lab.spread) < 1e-6 and lab.weight.min() > 0.999
        assert np.nanmax(lab.own_gap) < 1e-4


def _moved_wall(poly: np.ndarray, k: int, by: float) -> np.ndarray:
    """``poly`` with wall ``k`` (vertex k to k + 1) moved outward by ``by`` metres."""
    a, b = poly[k], poly[(k + 1) % len(poly)]
    e = (b - a) / np.linalg.norm(b - a)
    out = poly.copy()
    n = np.array([e[1], -e[0]])  # outward for a counter-clockwise polygon
    out[k] += by * n
    out[(k + 1) % len(poly)] += by * n
    return out


def test_one_view_off_lowers_the_weight_only_where_it_disagrees(scene) -> None:
    room = scene.rooms[0]
    poly = np.asarray(room.floor_polygon, dtype=np.float64)
    T0 = scene.panoramas[0].T_world_cam
    good = column_latitudes(poly, room.floor_z, room.ceiling_z, T0, W)
    off = None
    for k in range(len(poly)):  # a wall view 0 sees in some columns
        moved = column_latitudes(_moved_wall(poly, k, 0.4), room.floor_z, room.ceiling_z, T0, W)
        if np.isfinite(moved).all() and (np.abs(moved - good).max(axis=0) > 1e-3).sum() >= 8:
            off = moved
            break
    assert off is not None
    weight, spread, votes = agreement_weight(np.stack([good, good, off]), tau=0.05)
    affected = np.abs(off - good).max(axis=0) > 1e-3
    assert (votes == 3).all()
    assert weight[~affected].min() > 0.999
    assert weight[affected].max() < weight[~affected].min()
    # the spread is the population standard deviation of the three votes, boundaries pooled
    j = int(np.flatnonzero(affected)[0])
    votes_j = np.stack([good[:, j], good[:, j], off[:, j]])  # (3, 2)
    expect = math.sqrt(np.mean(np.var(votes_j, axis=0)))
    assert spread[j] == pytest.approx(expect, rel=1e-9)
    assert weight[j] == pytest.approx(math.exp(-expect / 0.05), rel=1e-6)
    # two of three agree: the median is the truth, the outlier does not move it
    assert np.allclose(median_boundary(np.stack([good, off, good])), good)


def test_median_label_resists_one_bad_record(scene) -> None:
    records = _true_records(scene)
    room = scene.rooms[0]
    poly = np.asarray(room.floor_polygon, dtype=np.float64)
    records[2] = replace(records[2], floor_polygon=_moved_wall(poly, 0, 0.5))
    labels, _fused, _skipped = pseudo_labels(records, H, label="median", distance_weighting=False)
    for lab, p in zip(labels, scene.panoramas, strict=True):
        boundary, _ = horizonnet_targets(p.layout, width=W)
        assert np.allclose(lab.boundary, boundary, atol=1e-4), lab.pano_id
    assert min(lab.weight.min() for lab in labels) < 0.5  # the disagreement shows in the weights


def test_agreement_weight_counts_votes() -> None:
    lat = np.full((3, 2, 4), np.nan)
    lat[0, :, 1:] = [[0.5], [-0.5]]  # column 0: no vote; column 1: one vote
    lat[1, :, 2:] = [[0.6], [-0.4]]  # columns 2, 3: two votes, 0.1 apart in both boundaries
    lat[2, :, 3] = [0.5, -0.5]  # column 3: three votes
    w, s, n = agreement_weight(lat, tau=0.1, single_weight=0.2)
    assert n.tolist() == [0, 1, 2, 3]
    assert w[0] == 0 and w[1] == pytest.approx(0.2) and math.isnan(s[0]) and math.isnan(s[1])
    assert s[2] == pytest.approx(0.05) and w[2] == pytest.approx(math.exp(-0.5), rel=1e-6)
    assert s[3] == pytest.approx(np.std([0.5, 0.6, 0.5]))
    # a vote with twice the weight counts twice
    vw = np.ones((3, 4))
    vw[1] = 2.0
    _, s2, _ = agreement_weight(lat, tau=0.1, vote_weight=vw)
    assert s2[3] == pytest.approx(np.std([0.5, 0.6, 0.6, 0.5]))
    assert median_boundary(lat, vw)[0, 2] == pytest.approx(0.6)  # weight 2 of 3 at 0.6
    with pytest.raises(ValueError, match="tau"):
        agreement_weight(lat, tau=0.0)
    with pytest.raises(ValueError, match="latitudes"):
        agreement_weight(lat[:, 0])


def test_camera_outside_a_polygon_casts_no_vote(scene) -> None:
    room = scene.rooms[0]
    T = np.array(scene.panoramas[0].T_world_cam, dtype=np.float64)
    T[0, 3] += 100.0
    assert np.isnan(column_latitudes(room.floor_polygon, room.floor_z, room.ceiling_z, T, W)).all()


def test_a_view_no_other_view_covers_gets_no_label(scene) -> None:
    records = _true_records(scene)[:1]
    labels, _fused, skipped = pseudo_labels(records, H)
    assert labels == [] and skipped[0]["pano_id"] == "p0" and "another view" in skipped[0]["reason"]
    labels, _fused, skipped = pseudo_labels(records, H, min_multi_view=0.0)
    assert [lab.pano_id for lab in labels] == ["p0"] and (labels[0].votes == 1).all()
    assert np.allclose(labels[0].weight, 0.1)  # single_weight


def test_own_votes_control_labels_each_view_with_its_own_layout(scene) -> None:
    records = _true_records(scene)
    room = scene.rooms[0]
    bad = _moved_wall(np.asarray(room.floor_polygon, dtype=np.float64), 0, 0.5)
    records[2] = replace(records[2], floor_polygon=bad)
    labels, _fused, _skipped = pseudo_labels(records, H, votes="own")
    lab = labels[2]
    own = column_latitudes(bad, room.floor_z, room.ceiling_z, scene.panoramas[2].T_world_cam, W)
    assert np.allclose(lab.boundary, own, atol=1e-6) and lab.weight.min() > 0.999
    with pytest.raises(ValueError, match="votes"):
        pseudo_labels(records, H, votes="nobody")
