"""``layoutmvs bench tour``: the capture it writes, the JSON it prints, where the time goes (issue 34, item 1)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from layoutmvs.bench import tour as bench
from layoutmvs.cli.main import main
from layoutmvs.formats.folder import read_scene, write_scene
from layoutmvs.importers.pose_file import read_pose_file
from layoutmvs.synthetic.generate import GeneratorConfig
from layoutmvs.synthetic.storey import StoreyConfig
from layoutmvs.synthetic.storey_scene import generate_storey_scene


@pytest.fixture(scope="module")
def storey_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    cfg = StoreyConfig(rooms_min=2, rooms_max=2, views_min=2, views_max=2)
    scene = generate_storey_scene(0, 0, GeneratorConfig(preset="textured", height=64), cfg)
    return write_scene(scene, tmp_path_factory.mktemp("bench_tour") / "storey")


def test_the_capture_is_the_scene_s_panoramas_and_poses(storey_dir: Path, tmp_path: Path) -> None:
    n = bench.write_capture(storey_dir, tmp_path / "panos", tmp_path / "poses.json")
    scene = read_scene(storey_dir, load_images=False)
    assert n == len(scene.panoramas) == len(list((tmp_path / "panos").glob("*.png")))
    entries, units = read_pose_file(tmp_path / "poses.json")
    assert units == "m"
    poses = {e.image: e for e in entries}
    for p in scene.panoramas:
        got = poses[f"{p.id}.png"]
        T = np.asarray(p.T_world_cam)
        np.testing.assert_allclose(got.T_world_cam[:3, 3], T[:3, 3], atol=1e-9)
        yaw = math.atan2(got.T_world_cam[1, 0], got.T_world_cam[0, 0])
        assert math.isclose(yaw, math.atan2(T[1, 0], T[0, 0]), abs_tol=1e-9)
        assert got.room == p.room
        assert (tmp_path / "panos" / f"{p.id}.png").read_bytes() == (storey_dir / "rgb" / f"{p.id}.png").read_bytes()


def test_the_json_reports_each_step_and_the_profile(monkeypatch, capsys) -> None:
    """The tour itself replaced by a stand-in that spends known time in two profiled entry points."""
    import time

    import layoutmvs.pipeline.tour as tour_mod
    from layoutmvs.pipeline.tour_record import TourInputs, TourResult, TourStep

    calls = []

    def fake_tour(panos, poses, out, cfg, *a, **k):
        calls.append(cfg)
        import layoutmvs.pipeline.consensus as consensus

        t0 = time.perf_counter()
        try:
            consensus.consensus_for_estimates({}, {}, 0.05)
        except Exception:
            pass
        while time.perf_counter() - t0 < 0.05:
            pass
        steps = {s: TourStep("done", "", "", 1.0) for s in ("import", "reconstruct", "fuse")}
        inputs = TourInputs(str(panos), str(poses), "poses")
        return TourResult({**steps, "adapt": TourStep("skipped", "", "", 0.0)}, inputs, "", {}, 0)

    monkeypatch.setattr(tour_mod, "run_tour", fake_tour)
    argv = ["bench", "tour", "--views", "3", "--height", "64", "--no-adapt", "--no-report", "--threads", "1"]
    assert main(argv) == 0
    data = json.loads(capsys.readouterr().out)
    n = data["panoramas"]
    assert n >= 2 and data["height"] == 64 and data["threads"] == 1 and data["exit_code"] == 0
    assert data["steps"]["reconstruct"] == {"status": "done", "seconds": 1.0, "seconds_per_panorama": round(1 / n, 3)}
    assert data["steps"]["adapt"]["status"] == "skipped"
    assert set(data["profile"]) == set(bench.PROFILE_POINTS)
    assert data["profile"]["consensus"]["calls"] == 1 and data["profile"]["ncc"]["calls"] == 0
    assert data["peak_rss_mb"] >= data["render_peak_rss_mb"] > 0 and data["total_seconds"] >= 0.05
    assert calls[0].adapt is False and calls[0].report is False
    assert data["accuracy"] == {  # the stand-in wrote no reconstruction and no plan
        "views": 0,
        "camera_height_error_mean": None,
        "camera_height_error_max": None,
        "room_iou_mean": None,
        "room_iou_min": None,
    }


@pytest.mark.parametrize(
    ("argv", "word"),
    [(["--views", "1"], "--views"), (["--height", "63"], "--height"), (["--threads", "0"], "--threads")],
)
def test_bad_options_are_one_line(argv, word, capsys) -> None:
    assert main(["bench", "tour", *argv]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and word in err[0]


@pytest.mark.slow
def test_a_real_small_tour_runs_every_step(capsys) -> None:
    assert main(["bench", "tour", "--views", "3", "--height", "64", "--no-adapt"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert [data["steps"][s]["status"] for s in ("import", "reconstruct", "fuse", "report")] == ["done"] * 4
    assert (
        data["profile"]["cost volume"]["calls"] > 0 and data["profile"]["layout network"]["calls"] == data["panoramas"]
    )
    acc = data["accuracy"]  # against the storey's truth
    assert acc["views"] == data["panoramas"] and 0 <= acc["camera_height_error_mean"] <= acc["camera_height_error_max"]
    assert acc["camera_height_error_max"] < 0.5 and 0 < acc["room_iou_min"] <= acc["room_iou_mean"] <= 1
