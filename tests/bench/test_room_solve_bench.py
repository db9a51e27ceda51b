"""``layoutmvs bench room-solve`` (layoutmvs.bench.room_solve): its wall-offset error and its JSON."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from layoutmvs.bench.room_solve import bench_room_solve, wall_errors, wall_matches
from layoutmvs.cli.main import main
from layoutmvs.layout.lift import layout_element_planes
from layoutmvs.layout.room_layout import room_to_layout2d

BOX = np.array([[0.0, 0.0], [4.0, 0.0], [4.0, 3.0], [0.0, 3.0]])


def _pose(yaw: float, x: float, y: float, z: float) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0, x], [s, c, 0, y], [0, 0, 1, z], [0, 0, 0, 1]], dtype=np.float64)


def test_wall_error_is_the_distance_to_the_true_wall():
    T = _pose(0.7, 1.0, 1.2, 1.5)
    layout = room_to_layout2d(BOX, 0.0, 2.8, T, 64, 128)
    planes = layout_element_planes(layout, 1.5)
    matches = wall_matches(T, planes, layout, BOX)
    assert sorted(matches) == [0, 1, 2, 3]
    assert all(abs(e) < 1e-9 for e in wall_errors(T, planes, matches).values())
    moved = planes.copy()
    moved[3, 3] += 0.1  # wall 1 is 10 cm farther: the true wall's point is 10 cm in front of it
    errs = wall_errors(T, moved, matches)
    assert errs[1] == pytest.approx(-0.1, abs=1e-9) and abs(errs[0]) < 1e-9


@pytest.fixture(scope="module")
def tiny_result() -> dict:
    return bench_room_solve(
        rooms=1, views=(3, 3), height=64, preset="textured", seed=3, layouts=("true",), methods=("photometric",)
    )


def test_bench_figures(tiny_result: dict):
    res = tiny_result["results"]["photometric/true"]
    for state in ("prior", "consensus", "room_solve"):
        for key in ("per_view", "fused"):
            assert res[state]["wall_error"][key]["count"] > 0
        assert res[state]["depth_rmse"]["count"] == res["panoramas"] == 3
    # true 2D layouts: the room solve is no worse than the consensus (issue 22.5: within 0.01 m)
    rs, co = res["room_solve"], res["consensus"]
    assert rs["wall_error"]["per_view"]["mean"] <= co["wall_error"]["per_view"]["mean"] + 0.01
    assert rs["depth_rmse"]["mean"] <= co["depth_rmse"]["mean"] + 0.01
    assert set(res["ratio"]) >= {"wall_error_per_view_vs_prior", "coherency_vs_consensus"}
    assert res["solve"]["rooms"] == 1 and 0 <= res["seconds"]["room_solve_share"] < 1
    json.dumps(tiny_result, allow_nan=False)


def test_bench_command(tmp_path, capsys: pytest.CaptureFixture[str]):
    args = ["bench", "room-solve", "--rooms", "1", "--views", "3", "3", "--height", "64", "--preset", "textured"]
    args += ["--layouts", "true", "--seed", "3", "-r", "corner_weight=0", "--estimates-dir", str(tmp_path)]
    assert main(args) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["settings"]["room_solve"]["corner_weight"] == 0.0
    assert len(list(tmp_path.glob("photometric_true_*.pkl"))) == 1
    assert main(args) == 0  # the second run reuses the estimates: the same figures
    again = json.loads(capsys.readouterr().out)
    assert again["results"]["photometric/true"]["room_solve"] == out["results"]["photometric/true"]["room_solve"]
