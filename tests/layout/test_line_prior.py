"""Tests of layoutmvs.layout.line_prior / line_evidence: the boundary curves against the camera's projection, the
prior on rendered rooms against their true layouts, the combination with a network, bad input, determinism."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from layoutmvs.geometry import column_to_longitude, latitude_to_row, project_points, row_to_latitude
from layoutmvs.layout.draw import boundary_rows
from layoutmvs.layout.lift import layout_ratio, layout_to_room
from layoutmvs.layout.line_evidence import image_tangent_normals, line_evidence
from layoutmvs.layout.line_prior import (
    LinePriorConfig,
    combine_with_network,
    estimate_line_prior,
    line_prior_layout,
    network_confidence,
    wall_boundary_latitudes,
)
from layoutmvs.synthetic.generate import GeneratorConfig, generate_scene

H = 128
CFG = LinePriorConfig(height=H)
ROOMS = GeneratorConfig(preset="textured", height=H, views_min=1, views_max=1, shapes=("rectangle", "L"), supersample=1)


@pytest.fixture(scope="module")
def rooms():
    """Two rendered Manhattan rooms (seed 0, scenes 1 and 3): the panorama and its true layout."""
    out = []
    for index in (1, 3):
        pano = generate_scene(0, index, ROOMS).panoramas[0]
        out.append((pano.image, pano.layout))
    return out


@pytest.fixture(scope="module")
def priors(rooms):
    return [estimate_line_prior(image, CFG) for image, _ in rooms]


def test_boundary_curves_match_the_projection_of_the_wall_lines() -> None:
    # a wall with normal at longitude alpha, plane distance d; its floor line at z = -h, ceiling line at z = +c
    rng = np.random.default_rng(0)
    for _ in range(5):
        alpha, d, h, c = rng.uniform(-math.pi, math.pi), rng.uniform(0.5, 5), rng.uniform(1, 2), rng.uniform(0.5, 2)
        n = np.array([math.cos(alpha), math.sin(alpha)])
        s = np.linspace(-3 * d, 3 * d, 41)  # along the wall, around the foot point
        xy = d * n[None] + s[:, None] * np.array([-n[1], n[0]])[None]
        for z, which in ((-h, 1), (c, 0)):
            pts = torch.tensor(np.c_[xy, np.full(len(s), z)], dtype=torch.float64)
            uv, _ = project_points(pts, H, 2 * H)
            theta = column_to_longitude(uv[:, 0].numpy(), 2 * H)
            rows = latitude_to_row(wall_boundary_latitudes(theta, alpha, d, h, c)[which], H)
            np.testing.assert_allclose(rows, uv[:, 1].numpy(), atol=1e-9)
    # columns looking away from the wall have no boundary
    phi_c, phi_f = wall_boundary_latitudes(np.array([0.0, math.pi]), 0.0, 2.0, 1.0, 1.0)
    assert np.isfinite(phi_c[0]) and np.isnan(phi_c[1]) and np.isnan(phi_f[1])


def test_edge_normals_of_a_drawn_great_circle() -> None:
    # the gradient of a smooth image whose level sets are the curves of one horizontal 3D line: the normals
    # recovered from it are perpendicular to the line's direction and to the line's foot point
    W = 2 * H
    u = np.arange(W) + 0.5
    theta = column_to_longitude(u, W)
    v = np.arange(H)[:, None] + 0.5
    v_line = latitude_to_row(wall_boundary_latitudes(theta, 0.3, 2.0, 1.0, 1.0)[1], H)
    img = np.tanh((v - np.nan_to_num(v_line, nan=-1e3)[None]) / 2.0)
    gv, gu = np.gradient(img)
    n, _ = image_tangent_normals(gu, gv)
    cols = np.flatnonzero(np.cos(theta - 0.3) > 0.5)
    rows = np.round(v_line[cols] - 0.5).astype(int)
    a = np.array([-math.sin(0.3), math.cos(0.3), 0.0])  # the line's direction
    foot = np.array([2 * math.cos(0.3), 2 * math.sin(0.3), -1.0])
    assert np.abs(n[rows, cols] @ a).max() < 0.03
    assert np.abs(n[rows, cols] @ (foot / np.linalg.norm(foot))).max() < 0.03


def _true_yaw(layout) -> float:
    poly = layout_to_room(layout, 1.0).polygon_xy
    d = np.diff(np.vstack([poly, poly[:1]]), axis=0)
    a = 4 * np.arctan2(d[:, 1], d[:, 0])  # walls every pi / 2 apart: a circular mean of four times the angle
    return float(np.mod(np.arctan2(np.sin(a).sum(), np.cos(a).sum()) / 4, math.pi / 2))


def test_prior_recovers_the_true_boundaries_of_rendered_rooms(rooms, priors) -> None:
    yaw_errors = []
    for (image, truth), prior in zip(rooms, priors, strict=True):
        yaw_errors.append(abs((prior.yaw - _true_yaw(truth) + math.pi / 4) % (math.pi / 2) - math.pi / 4))
        vc, vf = boundary_rows(truth)
        rc, rf = prior.rows(H)
        assert np.mean(np.abs(rc - vc) < 2.0) > 0.9 and np.mean(np.abs(rf - vf) < 2.0) > 0.9
        # the tie: one ceiling-over-camera-height ratio for the room, the true one within 5 %
        assert prior.ratio == pytest.approx(layout_ratio(truth), rel=0.05)
        assert prior.confidence.min() >= 0 and prior.confidence.max() <= 1 and prior.confidence.mean() > 0.3
        layout, _ = line_prior_layout(image, CFG)
        assert (layout.height, layout.width) == (H, 2 * H)
    # the voted yaw: 0.2 degrees off in the first room; 5.5 in the second (its textures vote too), where the
    # search's drift between distances still puts the boundaries within 2 px
    assert yaw_errors[0] < math.radians(1.0) and max(yaw_errors) < math.radians(6.0)


def test_combination_is_never_worse_than_both_inputs(rooms, priors) -> None:
    image, truth = rooms[0]
    prior = priors[0]
    W = 2 * H
    vc, vf = boundary_rows(truth)
    phi_true = np.stack([row_to_latitude(vc, H), row_to_latitude(vf, H)])
    # a network that is right except on one stretch of columns, where its floor is 30 % too far
    r_true = 1 / np.tan(-phi_true[1])
    r_net = r_true.copy()
    bad = slice(40, 110)
    r_net[bad] *= 1.3
    kappa = prior.ratio
    net = np.stack([np.arctan(kappa / r_net), -np.arctan(1 / r_net)])
    corner = np.zeros(W)
    out = combine_with_network(prior, net, corner)
    r_out = 1 / np.tan(-out["boundary"][1])
    err = lambda r: np.abs(np.log(r) - np.log(r_true))  # noqa: E731
    worst = np.maximum(err(r_net), err(out["guided"]))
    assert (err(r_out) <= worst + 1e-9).all()
    # where the network is wrong and the lines are clear, the combination is closer to the truth
    assert err(r_out)[bad].mean() < 0.75 * err(r_net)[bad].mean()
    assert out["boundary"].shape == (2, W) and out["corner"].shape == (W,)
    # a network at a coarser column count
    small = combine_with_network(prior, net[:, ::2], corner[::2])
    assert small["boundary"].shape == (2, W // 2)


def test_network_confidence_trusts_columns_whose_ceiling_and_floor_agree() -> None:
    r = np.full(16, 2.0)
    b = np.stack([np.arctan(0.8 / r), -np.arctan(1 / r)])
    b[0, 3] = np.arctan(1.6 / r[3])  # this column's ceiling says the wall is twice as near
    conf, kappa = network_confidence(b)
    assert kappa == pytest.approx(0.8)
    assert conf[3] < 0.01 and np.allclose(np.delete(conf, 3), 1.0)


def test_bad_input_is_one_clear_error(priors) -> None:
    with pytest.raises(ValueError, match="2:1") as e:
        estimate_line_prior(np.zeros((64, 100, 3), np.uint8), CFG)
    assert "\n" not in str(e.value)
    img = np.zeros((64, 128, 3))
    img[3, 4, 1] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        estimate_line_prior(img, CFG)
    with pytest.raises(ValueError, match="RGB"):
        estimate_line_prior(np.zeros((64, 128)), CFG)
    with pytest.raises(ValueError, match="height"):
        estimate_line_prior(np.zeros((64, 128, 3)), LinePriorConfig(height=15))
    with pytest.raises(ValueError, match="NaN"):
        combine_with_network(priors[0], np.full((2, 256), np.nan), np.zeros(256))
    with pytest.raises(ValueError, match="shapes"):
        combine_with_network(priors[0], np.zeros((3, 256)), np.zeros(256))


def test_deterministic_and_resized(rooms, priors) -> None:
    image, _ = rooms[0]
    again = estimate_line_prior(image, CFG)
    np.testing.assert_array_equal(again.distance, priors[0].distance)
    np.testing.assert_array_equal(again.confidence, priors[0].confidence)
    assert again.yaw == priors[0].yaw and again.ratio == priors[0].ratio
    # an image twice the working size is resized to it: the same walls within a few percent
    big = np.repeat(np.repeat(image, 2, axis=0), 2, axis=1)
    other = estimate_line_prior(big, CFG)
    assert other.width == 2 * H
    assert np.median(np.abs(np.log(other.distance / priors[0].distance))) < 0.05


def test_blank_image_gives_a_valid_prior() -> None:
    ev = line_evidence(np.full((64, 128, 3), 0.5))
    assert ev.yaw == 0.0 and not ev.edges.any()
    prior = estimate_line_prior(np.full((64, 128, 3), 128, np.uint8), LinePriorConfig(height=64))
    assert np.isfinite(prior.distance).all() and prior.confidence.max() < 1e-6


def test_layout_predictor_with_the_line_prior(rooms) -> None:
    from layoutmvs.systems.layout_predict import LayoutPredictor

    image, _ = rooms[0]
    plain = LayoutPredictor()
    combined = LayoutPredictor(line_prior=LinePriorConfig(height=H))
    lay, _ = combined(image)
    assert (lay.height, lay.width) == (H, 2 * H) and lay.num_corners >= 4
    assert combined.last_combination is not None and plain.last_combination is None
    with pytest.raises(ValueError, match="line_prior"):
        LayoutPredictor(line_prior="yes")
