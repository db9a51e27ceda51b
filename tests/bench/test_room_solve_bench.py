"""``layoutmvs bench room-solve`` (layoutmvs.bench.room_solve): its wall-offset error and its JSON."""

from __future__ import annotations

import json
import math
import pickle
import pickletools
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch

from layoutmvs.bench.estimates_cache import SavedEstimates, read_estimates, write_estimates
from layoutmvs.bench.room_solve import bench_room_solve, wall_errors, wall_matches
from layoutmvs.cli.main import main
from layoutmvs.errors import InputError
from layoutmvs.layout.lift import layout_element_planes
from layoutmvs.layout.room_layout import room_to_layout2d
from layoutmvs.methods.base import ViewEstimate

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


class _Evil:
    """Unpickling it creates ``marker`` (a harmless stand-in for ``os.system``)."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self) -> tuple[Any, tuple[str, str]]:
        return open, (str(self.marker), "w")


def _evil_pickle(path: Path, marker: Path) -> Path:
    path.write_bytes(pickle.dumps({"meta": _Evil(marker)}))
    # the payload is real (read statically, never unpickled): it calls open(marker, ...) when loaded
    ops = [(op.name, arg) for op, arg, _pos in pickletools.genops(path.read_bytes())]
    assert ("REDUCE", None) in ops and any(arg == str(marker) for _name, arg in ops)
    return path


def _figures(out: dict) -> dict:
    return {k: {s: v for s, v in res.items() if s != "seconds"} for k, res in out["results"].items()}


def test_bench_command(tmp_path: Path, capsys: pytest.CaptureFixture[str]):
    est, marker = tmp_path / "estimates", tmp_path / "marker"
    est.mkdir()
    # a malicious pickle at the old cache's name: never read (no code runs), the estimates are computed
    _evil_pickle(est / "photometric_true_scene_00000.pkl", marker)
    args = ["bench", "room-solve", "--rooms", "1", "--views", "3", "3", "--height", "64", "--preset", "textured"]
    args += ["--layouts", "true", "--seed", "3", "-r", "corner_weight=0", "--estimates-dir", str(est)]
    with _no_unpickling():
        assert main(args) == 0
        out = json.loads(capsys.readouterr().out)
        assert not marker.exists()
        assert out["settings"]["room_solve"]["corner_weight"] == 0.0
        cache = est / "photometric_true_scene_00000.safetensors"
        assert {p.name for p in est.iterdir()} == {cache.name, "photometric_true_scene_00000.pkl"}
        assert main(args) == 0  # the second run reads the estimates: every figure the same
        again = json.loads(capsys.readouterr().out)
    assert _figures(again) == _figures(out) and _figures(out)["photometric/true"]["room_solve"]
    assert again["results"]["photometric/true"]["seconds"]["method_per_view"] == pytest.approx(
        out["results"]["photometric/true"]["seconds"]["method_per_view"], abs=1e-4
    )
    # another seed: the same scene folder name, another scene; the file says so, it is not reused
    other = [a if a != "3" or args[i - 1] != "--seed" else "4" for i, a in enumerate(args)]
    assert main(other) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and str(cache) in err and "delete it to recompute" in err
    assert "'seed': 3" in err
    # a damaged file and a pickle at the new name: one line naming the file, exit 2, nothing unpickled
    good = cache.read_bytes()
    for bad in (
        good[: len(good) // 2],
        good[:8] + b"[" + good[9:],
        good.replace(b"layoutmvs-room-solve", b"layoutmvs-room-SOLVE"),
        b"",
        None,
    ):
        if bad is None:
            _evil_pickle(cache, marker)
        else:
            cache.write_bytes(bad)
        with _no_unpickling():
            assert main(args) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and str(cache) in err and "delete it to recompute" in err, err
        assert not marker.exists()
        assert bad is not None or "never unpickled" in err


class _no_unpickling:
    """Fail on any unpickling while inside."""

    def __enter__(self) -> None:
        self.patch = pytest.MonkeyPatch()

        def refuse(*a: Any, **k: Any) -> Any:
            raise AssertionError("the estimates cache must not unpickle")

        for mod, name in ((pickle, "load"), (pickle, "loads"), (pickle, "Unpickler"), (torch, "load")):
            self.patch.setattr(mod, name, refuse)

    def __exit__(self, *exc: Any) -> None:
        self.patch.undo()


def test_the_cache_round_trips_every_field(tmp_path: Path):
    rng = np.random.default_rng(0)
    T = _pose(0.3, 1.0, 2.0, 1.4)
    layout = room_to_layout2d(BOX, 0.0, 2.8, T, 32, 64)
    layout.floor_boundary, layout.ceiling_boundary = rng.random(64), None
    planes = layout_element_planes(layout, 1.4)
    E = len(planes)
    est = ViewEstimate(planes, np.arange(E) % 2 == 0, rng.random(E), "photometric", {"scale": None, "x": [1, 2.5]})
    est.evidence = {"curves": {0: (rng.random(7), rng.random(7)), 1: (rng.random(7), rng.random(7))}}
    saved = SavedEstimates({2: ("p2", "r0", T, layout)}, {2: est}, {2: (32, 64)}, {2: 0.125}, 0.5)
    key = {"method": "photometric", "layouts": "true", "scene": "s", "seed": 1, "scene_json_sha256": "ab"}
    path = write_estimates(tmp_path / "c.safetensors", saved, key)
    back = read_estimates(path, key)
    assert back.sizes == saved.sizes and back.seconds == saved.seconds and back.consensus_s == 0.5
    pid, room, T2, lay2 = back.meta[2]
    assert (pid, room) == ("p2", "r0") and np.array_equal(T2, T) and T2.dtype == np.float64
    for name in ("corners", "occluded", "floor_boundary"):
        assert np.array_equal(getattr(lay2, name), getattr(layout, name))
    assert lay2.ceiling_boundary is None and (lay2.height, lay2.width) == (32, 64)
    e2 = back.estimates[2]
    for name in ("planes", "measured", "confidence"):
        assert (
            np.array_equal(getattr(e2, name), getattr(est, name))
            and getattr(e2, name).dtype == getattr(est, name).dtype
        )
    assert e2.method == "photometric" and e2.info == est.info and "weight" not in e2.evidence
    assert sorted(e2.evidence["curves"]) == [0, 1]
    for k, (d, c) in est.evidence["curves"].items():
        assert np.array_equal(e2.evidence["curves"][k][0], d) and np.array_equal(e2.evidence["curves"][k][1], c)
    with pytest.raises(InputError, match="made for"):
        read_estimates(path, {**key, "layouts": "predicted"})
