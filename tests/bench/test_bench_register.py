"""``layoutmvs bench register``: the alignment behind its figures, and a clean skip without the real pair."""

from __future__ import annotations

import math

import numpy as np

from layoutmvs.bench.register import bench_register, pose_errors, umeyama_2d


def test_umeyama_recovers_a_similarity_and_the_errors_vanish():
    rng = np.random.default_rng(0)
    src = rng.normal(size=(6, 2))
    a = 0.7
    R = np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
    dst = 1.6 * src @ R.T + [3.0, -1.0]
    s, R2, t = umeyama_2d(src, dst)
    assert abs(s - 1.6) < 1e-9 and np.allclose(R2, R) and np.allclose(t, [3.0, -1.0])
    yaw = rng.uniform(-3, 3, 6)
    err = pose_errors(src, yaw, dst, yaw + a)
    assert err["median_position_error"] == 0 and err["median_yaw_error_deg"] == 0


def test_the_real_pair_is_skipped_when_absent(tmp_path):
    out = bench_register(None, real=str(tmp_path / "absent"))
    assert "skipped" in out["real_pair"]


def test_a_kept_pair_is_wrong_when_off_the_true_relative_pose():
    from layoutmvs.bench.register import WRONG_T, _right

    def pose(yaw: float, x: float, y: float) -> np.ndarray:
        T = np.eye(4)
        T[:2, :2] = [[math.cos(yaw), -math.sin(yaw)], [math.sin(yaw), math.cos(yaw)]]
        T[:3, 3] = [x, y, 1.5]
        return T

    ta, tb, cam_h = pose(0.5, 1.0, 2.0), pose(-0.3, 4.0, 0.5), 1.5
    # independently: B's position in A's frame is R(-0.5) (b - a), in camera heights; the yaw is -0.3 - 0.5
    c, s = math.cos(-0.5), math.sin(-0.5)
    t = np.array([[c, -s], [s, c]]) @ np.array([3.0, -1.5]) / cam_h
    truth = {"yaw_deg": math.degrees(-0.8), "t": t.tolist()}
    assert _right(truth, ta, tb, cam_h)
    assert not _right({**truth, "t": (t + [0.0, WRONG_T + 0.01]).tolist()}, ta, tb, cam_h)
    assert not _right({**truth, "yaw_deg": truth["yaw_deg"] + 6.0}, ta, tb, cam_h)
    assert _right({**truth, "yaw_deg": truth["yaw_deg"] + 360.0 - 4.0}, ta, tb, cam_h)  # wrapped, 4 degrees
