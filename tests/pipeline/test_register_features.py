"""The feature-match hypotheses of registration: the upright essential matrix, RANSAC, matching, the scale."""

from __future__ import annotations

import math

import numpy as np
import pytest

from layoutmvs.pipeline.register_features import (
    FeatureConfig,
    ViewFeatures,
    features_available,
    match_features,
    triangulate,
    upright_essential,
    upright_ransac,
)


def _rot(yaw: float) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _scene(n: int, yaw: float, t: np.ndarray, seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Points in A's frame on a box room around both cameras, and their bearings from A and from B
    (B at ``X_A = R(yaw) X_B + (t, 0)``): an independent construction of the two views."""
    rng = np.random.default_rng(seed)
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    half = np.array([4.0, 3.0, 1.4])
    scale = np.min(half / np.maximum(np.abs(d), 1e-9), axis=1)
    pts = d * scale[:, None] + np.array([0.0, 0.0, 0.2])
    t3 = np.array([t[0], t[1], 0.0])
    fa = pts / np.linalg.norm(pts, axis=1, keepdims=True)
    pb = (pts - t3) @ _rot(yaw)  # R^T (X_A - t), row vectors
    fb = pb / np.linalg.norm(pb, axis=1, keepdims=True)
    return pts, fa, fb


@pytest.mark.parametrize("yaw", [0.0, 0.7, -2.9, math.pi / 2])
def test_upright_essential_recovers_the_yaw_and_the_baseline_direction(yaw: float) -> None:
    t = np.array([1.3, -0.6])
    _, fa, fb = _scene(40, yaw, t)
    fit = upright_essential(fa, fb)
    assert fit is not None
    got, d = fit
    assert abs((got - yaw + math.pi) % (2 * math.pi) - math.pi) < 1e-9
    assert abs(abs(float(d @ t)) / np.linalg.norm(t) - 1.0) < 1e-9  # the direction, up to its sign
    assert upright_essential(fa[:2], fb[:2]) is None  # three matches at least


def test_ransac_finds_the_pose_among_outliers_and_fixes_the_sign_by_cheirality() -> None:
    yaw, t = 0.4, np.array([-0.9, 2.1])
    pts, fa, fb = _scene(120, yaw, t, seed=1)
    rng = np.random.default_rng(2)
    bad = rng.choice(120, 40, replace=False)
    fb = fb.copy()
    fb[bad] = rng.normal(size=(40, 3))
    fb[bad] /= np.linalg.norm(fb[bad], axis=1, keepdims=True)
    pose = upright_ransac(fa, fb, FeatureConfig(iterations=400, min_inliers=10, threshold_px=0.5))
    assert pose is not None
    assert abs(pose.yaw - yaw) < 1e-6
    assert float(pose.direction @ (t / np.linalg.norm(t))) > 1 - 1e-9  # the sign too, not just the line
    good = np.setdiff1d(np.arange(120), bad)
    assert set(good) <= set(pose.inliers.tolist()) and len(pose.inliers) <= 80 + 3
    assert pose.front > 0.99
    # the triangulated ranges with the true baseline are the points' distances from A
    la, lb = triangulate(fa[good], fb[good], yaw, t)
    assert np.allclose(la, np.linalg.norm(pts[good], axis=1), rtol=1e-6)
    assert np.allclose(lb, np.linalg.norm(pts[good] - np.array([t[0], t[1], 0.0]), axis=1), rtol=1e-6)
    # seeded: the same inliers again; too few matches: no pose
    again = upright_ransac(fa, fb, FeatureConfig(iterations=400, min_inliers=10, threshold_px=0.5))
    assert again is not None and np.array_equal(again.inliers, pose.inliers)
    assert upright_ransac(fa[:5], fb[:5], FeatureConfig(min_inliers=12)) is None


def _features(desc: np.ndarray) -> ViewFeatures:
    n = len(desc)
    d = desc / np.linalg.norm(desc, axis=1, keepdims=True)
    return ViewFeatures(np.tile([1.0, 0.0, 0.0], (n, 1)), np.zeros(n), np.zeros(n), d.astype(np.float32), 64)


def test_matching_keeps_mutual_distinct_nearest_neighbours() -> None:
    rng = np.random.default_rng(3)
    a = rng.normal(size=(50, 128))
    perm = rng.permutation(50)
    b = a[perm] + 0.01 * rng.normal(size=(50, 128))
    ia, ib = match_features(_features(a), _features(b))
    assert len(ia) == 50 and np.array_equal(perm[ib], ia)
    # a descriptor of A twice in B (nearly): its match fails the ratio test, the rest stay
    b2 = np.vstack([b, a[perm[0]] + 0.01 * rng.normal(size=128)])
    ia2, _ = match_features(_features(a), _features(b2))
    assert perm[0] not in set(ia2.tolist()) and len(ia2) == 49
    empty = match_features(_features(a[:1]), _features(b))
    assert len(empty[0]) == 0


@pytest.mark.skipif(not features_available(), reason="pycolmap (the colmap extra) is not installed")
def test_a_textured_rooms_two_views_give_a_right_feature_hypothesis() -> None:
    """SIFT on two rendered panoramas of a textured room, with their true layouts: the hypothesis is near the
    true relative pose (yaw within 1 degree, position within 0.1 camera heights)."""
    from layoutmvs.geometry import relative_pose  # noqa: F401  (the generator's poses are world-from-camera)
    from layoutmvs.pipeline.register_features import extract_features, feature_hypotheses, feature_pair
    from layoutmvs.pipeline.register_pairs import make_view
    from layoutmvs.synthetic.generate import GeneratorConfig, generate_scene

    scene = generate_scene(1, 0, GeneratorConfig(preset="furnished", height=512, views_min=2, views_max=2))
    pa, pb = scene.panoramas[:2]
    cam_h = float(pa.T_world_cam[2, 3] - scene.rooms[0].floor_z)
    rel = np.linalg.inv(pa.T_world_cam) @ pb.T_world_cam
    true_yaw, true_t = math.atan2(rel[1, 0], rel[0, 0]), rel[:2, 3] / cam_h
    va = make_view(pa.id, np.asarray(pa.image), pa.layout)
    vb = make_view(pb.id, np.asarray(pb.image), pb.layout)
    cfg = FeatureConfig(height=512)
    fa, fb = extract_features(np.asarray(pa.image), cfg), extract_features(np.asarray(pb.image), cfg)
    assert len(fa.bearings) > 50 and np.allclose(np.linalg.norm(fa.bearings, axis=1), 1.0)
    fp = feature_pair(va, vb, fa, fb, cfg)
    hyps, across = feature_hypotheses(va, vb, fp, cfg)
    info = (fp.matches, fp.why, across)
    assert hyps and not across, info  # one room: a same-room hypothesis
    h = hyps[0]
    assert abs(math.degrees((h.yaw - true_yaw + math.pi) % (2 * math.pi) - math.pi)) < 1.0, info
    assert float(np.linalg.norm(h.t - true_t)) < 0.1, (h.t, true_t, info)
    assert h.source.startswith("features") and math.isfinite(h.score)


def test_a_pose_that_leaves_both_rooms_is_a_cross_room_hypothesis_at_the_larger_scale() -> None:
    """Placed at the median of each inlier's larger scale, a camera outside the other's room makes a cross-room
    hypothesis (no photometric check, the inliers over link_inliers as its evidence); inside, a same-room one."""
    from layoutmvs.pipeline.register_features import FeaturePair, UprightPose, cross_scale, feature_hypotheses
    from layoutmvs.pipeline.register_pairs import make_view
    from layoutmvs.synthetic.generate import GeneratorConfig, generate_scene

    scene = generate_scene(0, 0, GeneratorConfig(preset="textured", height=128, views_min=2, views_max=2))
    pa, pb = scene.panoramas[:2]
    va = make_view(pa.id, np.asarray(pa.image), pa.layout)
    vb = make_view(pb.id, np.asarray(pb.image), pb.layout)
    yaw = float((va.alpha - vb.alpha + math.pi / 2 + math.pi) % (2 * math.pi) - math.pi)  # on the rooms' axes
    pose = UprightPose(yaw, np.array([1.0, 0.0]), np.arange(5), 1.0)
    far = np.array([[20.0, 40.0, 41.0, 40.0, 44.0], [40.0, 30.0, 40.0, 41.0, 38.0]])
    fp = FeaturePair(100, pose, np.arange(5), np.arange(5), far)
    assert cross_scale(fp) == pytest.approx(41.0)  # the median of the larger of each inlier's two scales
    same, cross = feature_hypotheses(va, vb, fp, FeatureConfig(link_inliers=20))
    assert not same and len(cross) == 1
    h = cross[0]
    assert h.kind == "cross-room" and np.allclose(h.t, [41.0, 0.0]) and h.yaw == pytest.approx(yaw)
    assert h.score == pytest.approx(5 / 20) and h.matches == 5
    # 10 degrees off the layouts' axes: neither (the tolerance is 2.5)
    skew = UprightPose(yaw + math.radians(10), pose.direction, pose.inliers, 1.0)
    assert feature_hypotheses(va, vb, FeaturePair(100, skew, np.arange(5), np.arange(5), far)) == ([], [])
    near = np.full((2, 5), 0.05 + 1e-3)  # both cameras at the same spot: one room
    fp_near = FeaturePair(100, pose, np.arange(5), np.arange(5), near)
    same, cross = feature_hypotheses(va, vb, fp_near, FeatureConfig(min_score=-1.0))
    assert len(same) == 1 and not cross and same[0].kind == "same-room" and math.isfinite(same[0].score)
    # a same-room hypothesis below min_score is dropped, not sent to the storey check
    assert feature_hypotheses(va, vb, fp_near, FeatureConfig(min_score=same[0].score + 0.01)) == ([], [])
    assert feature_hypotheses(va, vb, FeaturePair(3, why="fewer than 12 inliers")) == ([], [])


@pytest.mark.skipif(not features_available(), reason="pycolmap (the colmap extra) is not installed")
def test_a_blank_panorama_has_no_keypoints_and_no_hypothesis() -> None:
    from layoutmvs.pipeline.register_features import extract_features

    f = extract_features(np.zeros((64, 128, 3), np.uint8), FeatureConfig(height=64))
    assert f.bearings.shape == (0, 3) and f.descriptors.shape == (0, 128) and len(f.rows) == 0
    ia, ib = match_features(f, f)
    assert len(ia) == len(ib) == 0
