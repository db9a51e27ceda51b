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
