"""``layoutmvs tour`` (layoutmvs.pipeline.tour): every step end to end, resumption step by step, when adapt runs,
and the command's refusals."""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from support import PAIR_DIR, write_pair_poses

from layoutmvs.cli.main import main
from layoutmvs.formats.plan import read_plan
from layoutmvs.formats.scene import Panorama, Scene
from layoutmvs.io.outdir import read_manifest
from layoutmvs.pipeline.config import ReconstructConfig
from layoutmvs.pipeline.tour import STEPS, TourConfig, adapt_decision, read_tour, run_tour

REAL_PAIR = PAIR_DIR


def _poses_file(scene_dir: Path, path: Path, rooms: bool = True) -> Path:
    """A pose file for the generated scene's panoramas (images named relative to the scene folder)."""
    data = json.loads((scene_dir / "scene.json").read_text())
    pans = []
    for p in data["panoramas"]:
        entry = {"image": p["image"], "id": p["id"], "T_world_cam": p["T_world_cam"]}
        if rooms and p.get("room") is not None:
            entry["room"] = p["room"]
        pans.append(entry)
    path.write_text(json.dumps({"units": "m", "panoramas": pans}))
    return path


@pytest.fixture(scope="module")
def tour(scene_dir: Path, tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path, Path]:
    """A finished tour of the tiny scene (3 views; adapt skipped: fewer than 4 views)."""
    root = tmp_path_factory.mktemp("tour")
    poses = _poses_file(scene_dir, root / "poses.json")
    out = root / "t"
    assert main(["tour", str(scene_dir), str(poses), "--out", str(out), "-q", "-o", "height=64"]) == 0
    return scene_dir, poses, out


def _bytes(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def test_every_step_writes_its_folder_and_the_summary_says_why(tour: tuple[Path, Path, Path]) -> None:
    scene_dir, _poses, out = tour
    summary = read_tour(out)
    assert summary is not None and set(summary["steps"]) == set(STEPS)
    assert [summary["steps"][s]["status"] for s in STEPS] == ["done", "skipped", "done", "done", "done"]
    assert "3 view" in summary["steps"]["adapt"]["line"] and "at least 4" in summary["steps"]["adapt"]["line"]
    kinds = {"scene": "scene", "reconstruction": "reconstruction", "fused": "fusion", "report": "report"}
    for folder, kind in kinds.items():
        assert read_manifest(out / folder)["layoutmvs_output"] == kind
    assert not (out / "adapt").exists()
    # the import is the scene's own panoramas at their poses
    imported = json.loads((out / "scene" / "scene.json").read_text())
    original = json.loads((scene_dir / "scene.json").read_text())
    assert [p["id"] for p in imported["panoramas"]] == [p["id"] for p in original["panoramas"]]
    for a, b in zip(imported["panoramas"], original["panoramas"], strict=True):
        np.testing.assert_allclose(a["T_world_cam"], b["T_world_cam"], atol=1e-9)
    # the reconstruction's camera heights are the ones the summary lists, and the fusion read it
    rec = json.loads((out / "reconstruction" / "summary.json").read_text())
    assert summary["steps"]["reconstruct"]["camera_heights"] == [round(p["camera_height"], 4) for p in rec["panoramas"]]
    assert rec["config"]["options"] == {"height": 64} and rec["config"]["layout_ckpt"] is None
    assert (out / "fused" / "scene_layout.json").is_file() and (out / "report" / "index.html").is_file()
    fusion = json.loads((out / "fused" / "summary.json").read_text())["fusion"]
    assert fusion["mode"] == "room" and fusion["tol"] == 0.3  # the tour's fusion (TOUR_FUSION), not fuse's
    plan = read_plan(out / "fused")  # the storey plan, its rooms named by the pose file's room
    assert plan is not None and not plan.settings.manhattan and plan.rooms
    pose_rooms = {p["id"]: p.get("room") for p in original["panoramas"]}
    for room in plan.rooms:
        if len({pose_rooms[v] for v in room.views}) == 1:
            assert room.name == pose_rooms[room.views[0]]
    assert any(room.name for room in plan.rooms)  # the pose file's labels, kept by the import
    assert summary["exit_code"] == 0


def test_a_second_run_redoes_nothing_and_changes_no_byte(tour: tuple[Path, Path, Path], capsys) -> None:
    scene_dir, poses, out = tour
    before = _bytes(out)
    assert main(["tour", str(scene_dir), str(poses), "--out", str(out), "-o", "height=64"]) == 0
    captured = capsys.readouterr()
    assert captured.err.count("up to date") == len(STEPS), captured.err
    assert "is up to date" in captured.out
    assert _bytes(out) == before


def test_a_changed_setting_redoes_that_step_and_the_later_ones(tour: tuple[Path, Path, Path], tmp_path: Path, capsys):
    import shutil

    scene_dir, poses, out = tour
    copy = tmp_path / "t"
    shutil.copytree(out, copy)
    scene_before = _bytes(copy / "scene")
    assert main(["tour", str(scene_dir), str(poses), "--out", str(copy), "-o", "height=64", "--no-room-solve"]) == 0
    err = capsys.readouterr().err
    assert "import: up to date" in err and "adapt: up to date" in err
    for step in ("reconstruct", "fuse", "report"):
        assert f"{step}: wrote" in err
    assert _bytes(copy / "scene") == scene_before
    rec = json.loads((copy / "reconstruction" / "summary.json").read_text())
    assert rec["config"]["room_solve"]["enabled"] is False
    # a plan option redoes the fusion and the report only
    args = ["tour", str(scene_dir), str(poses), "--out", str(copy), "-o", "height=64", "--no-room-solve", "--manhattan"]
    assert main(args) == 0
    err = capsys.readouterr().err
    assert "reconstruct: up to date" in err and "fuse: wrote" in err and "report: wrote" in err
    assert read_plan(copy / "fused").settings.manhattan  # type: ignore[union-attr]
    # a touched panorama (its modification time) re-imports, and so redoes every later step
    img = scene_dir / json.loads((scene_dir / "scene.json").read_text())["panoramas"][0]["image"]
    st = img.stat()
    try:
        os.utime(img, ns=(st.st_atime_ns, st.st_mtime_ns + 10**9))
        assert main(["tour", str(scene_dir), str(poses), "--out", str(copy), "-o", "height=64", "--no-room-solve"]) == 0
        err = capsys.readouterr().err
        assert "import: wrote" in err and "reconstruct: wrote" in err
    finally:
        os.utime(img, ns=(st.st_atime_ns, st.st_mtime_ns))


def _copied(tour: tuple[Path, Path, Path], tmp_path: Path) -> tuple[Path, Path, Path]:
    """The finished tour's scene and poses, and a copy of its folder to resume."""
    scene_dir, poses, out = tour
    copy = tmp_path / "t"
    shutil.copytree(out, copy)
    return scene_dir, poses, copy


def test_new_method_defaults_redo_reconstruct_and_the_later_steps(
    tour: tuple[Path, Path, Path], tmp_path: Path, monkeypatch, capsys
) -> None:
    """A release that changes the method's default options (not the given ones) redoes reconstruct."""
    import layoutmvs.pipeline.tour as tour_module

    scene_dir, poses, copy = _copied(tour, tmp_path)
    assert tour_module.method_defaults("photometric")["num_hypotheses"] >= 3  # the options dataclass's defaults
    assert tour_module.method_defaults("no-such-method") == {}
    real = tour_module.method_defaults
    monkeypatch.setattr(tour_module, "method_defaults", lambda m: {**real(m), "num_hypotheses": 7})
    assert main(["tour", str(scene_dir), str(poses), "--out", str(copy), "-o", "height=64"]) == 0
    err = capsys.readouterr().err
    assert "import: up to date" in err and "reconstruct: wrote" in err and "fuse: wrote" in err, err


def test_new_adapt_defaults_redo_adapt_and_the_later_steps(
    tour: tuple[Path, Path, Path], tmp_path: Path, monkeypatch, capsys
) -> None:
    """A release that changes adapt's own defaults (here: the blocks its fine-tuning holds fixed) redoes adapt."""
    import layoutmvs.pipeline.tour as tour_module

    scene_dir, poses, copy = _copied(tour, tmp_path)
    defaults = tour_module.adapt_defaults()
    assert defaults["steps"] == 200 and "frozen_blocks" in defaults and "options" not in defaults
    assert main(["tour", str(scene_dir), str(poses), "--out", str(copy), "-o", "height=64"]) == 0
    assert "adapt: up to date" in capsys.readouterr().err  # unchanged: nothing redone
    monkeypatch.setattr(tour_module, "adapt_defaults", lambda: {**defaults, "frozen_blocks": 9})
    assert main(["tour", str(scene_dir), str(poses), "--out", str(copy), "-o", "height=64"]) == 0
    err = capsys.readouterr().err
    assert "import: up to date" in err and "adapt: skipped" in err and "reconstruct: wrote" in err, err


def test_a_tour_killed_in_a_step_resumes_there(scene_dir: Path, tmp_path: Path, monkeypatch, capsys) -> None:
    import layoutmvs.pipeline.reconstruct as rec_mod

    poses = _poses_file(scene_dir, tmp_path / "poses.json")
    out = tmp_path / "t"
    cfg = TourConfig(reconstruct=ReconstructConfig(options={"height": 64}), report=False)

    def killed(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(rec_mod, "reconstruct_scene", killed)
    with pytest.raises(KeyboardInterrupt):
        run_tour(scene_dir, poses, out, cfg)
    partial = read_tour(out)
    assert set(partial["steps"]) == {"import", "adapt"} and not (out / "reconstruction").exists()
    assert not [p for p in out.iterdir() if p.name.startswith(".")]  # no staging folder left

    def broken(*args, **kwargs):
        raise ValueError("a bad panorama\nsecond line")

    monkeypatch.setattr(rec_mod, "reconstruct_scene", broken)
    with pytest.raises(ValueError, match="bad panorama"):
        run_tour(scene_dir, poses, out, cfg)
    assert read_tour(out)["stopped"] == {"step": "reconstruct", "error": "a bad panorama"}
    monkeypatch.undo()
    lines: list[str] = []
    summary = run_tour(scene_dir, poses, out, cfg, log=lines.append)
    assert "stopped" not in read_tour(out) and summary.ran == ("reconstruct", "fuse")
    assert lines[0].startswith("import: up to date") and lines[2].startswith("reconstruct: wrote")
    assert set(summary.steps) == {"import", "adapt", "reconstruct", "fuse"} and not (out / "report").exists()
    # the typed result is the file's record, field for field (with the steps this call ran)
    assert summary.to_json() == {**read_tour(out), "ran": ["reconstruct", "fuse"]}
    assert summary.steps["reconstruct"].seconds == read_tour(out)["steps"]["reconstruct"]["seconds"]
    assert summary.outputs["fuse"] == str(out / "fused") and summary.exit_code == 0
    assert "reconstruct: done" in repr(summary) and "ran: reconstruct, fuse" in repr(summary)


def _scene(positions, rooms=None, units="m") -> Scene:
    pans = []
    for i, (x, y) in enumerate(positions):
        T = np.eye(4)
        T[:3, 3] = [x, y, 1.5]
        pans.append(Panorama(id=f"p{i}", T_world_cam=T, room=None if rooms is None else rooms[i]))
    return Scene(name="s", panoramas=pans, units=units)


@pytest.mark.parametrize(
    ("positions", "rooms", "units", "run"),
    [
        ([(0, 0), (3, 0)], None, "m", False),  # a pair: never enough
        ([(0, 0), (3, 0), (0, 3), (3, 3)], None, "m", True),
        ([(0, 0), (3, 0), (0, 3), (3, 3)], ["a", "b", "c", "d"], "m", False),  # four rooms of one view each
        ([(0, 0), (3, 0), (0, 3), (3, 3)], ["a", "a", "b", "b"], "m", True),
        ([(0, 0), (20, 0), (40, 0), (60, 0)], None, "m", False),  # too far apart to see each other
        ([(0, 0), (6, 0), (12, 0), (18, 0)], None, "camera-heights", False),  # 6 camera heights ~ 9.6 m
        ([(0, 0), (4, 0), (8, 0), (12, 0)], None, "camera-heights", True),
    ],
)
def test_adapt_runs_only_on_views_that_see_each_other(monkeypatch, positions, rooms, units, run) -> None:
    import layoutmvs.formats.folder as folder

    monkeypatch.setattr(folder, "read_scene", lambda path, load_images=True: _scene(positions, rooms, units))
    decision = adapt_decision("unused", TourConfig())
    assert decision.run is run, decision
    assert decision.views == len(positions) and 0 <= decision.with_neighbour <= len(positions)
    assert decision.to_json() == {"views": decision.views, "with_neighbour": decision.with_neighbour,
                                  "run": run, "why": decision.why}  # fmt: skip
    off = adapt_decision("unused", TourConfig(adapt=False))
    assert off.why == "--no-adapt" and off.run is False


def test_adapt_runs_and_the_reconstruction_uses_its_checkpoint(scene_dir: Path, tmp_path: Path) -> None:
    poses = _poses_file(scene_dir, tmp_path / "poses.json")
    out = tmp_path / "t"
    rc = ReconstructConfig(options={"height": 64})
    cfg = TourConfig(reconstruct=rc, adapt_steps=1, adapt_min_views=2, report=False)
    summary = run_tour(scene_dir, poses, out, cfg)
    adapt = summary.steps["adapt"]
    ckpt = out / "adapt" / "layout.safetensors"
    assert adapt.status == "done" and ckpt.is_file() and (out / "adapt" / "layout.adapt.json").is_file()
    assert adapt.figures["decision"]["with_neighbour"] == 3
    rec = json.loads((out / "reconstruction" / "summary.json").read_text())
    assert rec["config"]["layout_ckpt"] == str(ckpt)
    lines: list[str] = []
    run_tour(scene_dir, poses, out, cfg, log=lines.append)
    assert len(lines) == 4 and all("up to date" in line for line in lines)
    # a checkpoint gone behind the tour's back is not "up to date": adapt and every later step redo
    ckpt.unlink()
    lines.clear()
    run_tour(scene_dir, poses, out, cfg, log=lines.append)
    assert lines[0].startswith("import: up to date"), lines
    assert all(any(line.startswith(f"{step}: wrote") for line in lines) for step in ("adapt", "reconstruct", "fuse"))
    assert ckpt.is_file()


_TOUR_NO_LIGHTNING = """
import json, sys
from pathlib import Path
import layoutmvs as lm
from layoutmvs.pipeline.config import ReconstructConfig
scene_dir, poses, out = (Path(a) for a in sys.argv[1:4])
result = lm.tour(scene_dir, poses, out, reconstruct=ReconstructConfig(options={"height": 64}), adapt_steps=1,
                 adapt_min_views=2, report=False)
assert result.steps["adapt"].status == "done", result.steps["adapt"]
rec = json.loads((out / "reconstruction" / "summary.json").read_text())
assert rec["config"]["layout_ckpt"] == str(out / "adapt" / "layout.safetensors")
print("LIGHTNING", sorted(m for m in sys.modules if m.split(".")[0] == "pytorch_lightning")[:3])
"""


def test_a_tour_that_adapts_imports_no_lightning(scene_dir: Path, tmp_path: Path) -> None:
    """``lm.tour`` with adapt (the layout network predicted, fine-tuned, written and predicted again), in a fresh
    interpreter: pytorch_lightning is never imported (issue 34; the layout network is systems.layout_model's)."""
    import subprocess
    import sys

    repo = Path(__file__).resolve().parents[2]
    poses = _poses_file(scene_dir, tmp_path / "poses.json")
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(repo), os.environ.get("PYTHONPATH", "")])}
    res = subprocess.run(
        [sys.executable, "-c", _TOUR_NO_LIGHTNING, str(scene_dir), str(poses), str(tmp_path / "t")],
        cwd=repo, env=env, capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    assert res.returncode == 0, res.stderr[-3000:]
    assert res.stdout.strip().splitlines()[-1] == "LIGHTNING []", res.stdout[-2000:]


def _err_line(capsys) -> str:
    captured = capsys.readouterr()
    lines = [line for line in captured.err.splitlines() if line.strip()]
    assert len(lines) == 1, captured.err
    return lines[0]


def test_refusals_are_one_line_exit_2_and_touch_nothing(scene_dir: Path, tmp_path: Path, capsys) -> None:
    poses = _poses_file(scene_dir, tmp_path / "poses.json")
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "notes.txt").write_text("my notes")
    args = ["tour", str(scene_dir), str(poses), "--out"]
    assert main([*args, str(mine)]) == 2
    assert "not a tour folder" in _err_line(capsys)
    assert [p.name for p in mine.iterdir()] == ["notes.txt"] and (mine / "notes.txt").read_text() == "my notes"

    inside = scene_dir / "tour_out"
    assert main([*args, str(inside)]) == 2
    assert "input" in _err_line(capsys) and not inside.exists()

    assert main(["tour", str(scene_dir), str(tmp_path / "missing.json"), "--out", str(tmp_path / "x")]) == 2
    assert "missing.json" in _err_line(capsys) and not (tmp_path / "x").exists()

    assert main(["tour", str(scene_dir), str(tmp_path), "--out", str(tmp_path / "y")]) == 2
    assert "neither a scene folder" in _err_line(capsys) and not (tmp_path / "y").exists()

    fake = tmp_path / "fake"
    fake.mkdir()
    (fake / "tour.json").write_text('{"written_by": "someone else"}')
    assert main([*args, str(fake)]) == 2
    assert "not written by layoutmvs tour" in _err_line(capsys)
    assert (fake / "tour.json").read_text() == '{"written_by": "someone else"}'

    assert main([*args, str(tmp_path / "z"), "--adapt-steps", "0"]) == 2
    assert "adapt-steps" in _err_line(capsys) and not (tmp_path / "z").exists()
    assert main([*args, str(tmp_path / "z"), "--fuse-tol", "-1"]) == 2  # refused before the import runs
    assert "tol" in _err_line(capsys) and not (tmp_path / "z").exists()
    with pytest.raises(ValueError, match="unknown"):
        TourConfig(fuse_options={"tolerance": 0.3})
    assert main([*args, str(tmp_path / "z"), "-o", "heigth=64"]) == 2  # a method option: also before the import
    assert "heigth" in _err_line(capsys) and not (tmp_path / "z").exists()


def test_a_step_folder_holding_a_user_file_is_not_replaced(tour: tuple[Path, Path, Path], tmp_path: Path, capsys):
    import shutil

    scene_dir, poses, out = tour
    copy = tmp_path / "t"
    shutil.copytree(out, copy)
    (copy / "fused" / "my_plan.dxf").write_text("mine")
    before = _bytes(copy / "reconstruction")
    assert main(["tour", str(scene_dir), str(poses), "--out", str(copy), "-o", "height=64", "--no-room-solve"]) == 2
    err = capsys.readouterr().err
    assert "my_plan.dxf" in err and "the tour's fuse folder" in err and len(err.strip().splitlines()) == 1
    assert (copy / "fused" / "my_plan.dxf").read_text() == "mine"
    assert _bytes(copy / "reconstruction") == before  # refused before any step ran, not after reconstruct


@pytest.mark.skipif(not REAL_PAIR.is_dir(), reason="../shared/fixtures/real/zind_pair_1050 is absent")
def test_the_real_pair_tour_skips_adapt_and_says_why(tmp_path: Path) -> None:
    poses = write_pair_poses(tmp_path / "poses.json")
    cfg = TourConfig(reconstruct=ReconstructConfig(options={"height": 128}), report=False)
    summary = run_tour(REAL_PAIR, poses, tmp_path / "t", cfg)
    assert summary.steps["adapt"].status == "skipped"
    assert "2 of 2" in summary.steps["adapt"].line and "camera heights" in summary.steps["adapt"].line
    heights = summary.steps["reconstruct"].figures["camera_heights"]
    assert len(heights) == 2 and all(0.5 < h < 2.0 for h in heights)  # camera heights, not metres


def _colmap_model(scene_dir: Path, folder: Path, size: tuple[int, int], scale: float = 1.0) -> Path:
    """A COLMAP text model (EQUIRECTANGULAR camera, COLMAP's x right / y down / z forward) of the scene's poses."""
    from scipy.spatial.transform import Rotation

    folder.mkdir(parents=True)
    w, h = size
    (folder / "cameras.txt").write_text(f"1 EQUIRECTANGULAR {w} {h} {w} {h}\n")
    lines = []
    for k, p in enumerate(json.loads((scene_dir / "scene.json").read_text())["panoramas"]):
        T = np.asarray(p["T_world_cam"], dtype=float)
        R, c = T[:3, :3], T[:3, 3]
        R_cw = np.stack([-R[:, 1], -R[:, 2], R[:, 0]])  # rows: the camera's right, down, forward in the world
        x, y, z, qw = (float(v) for v in Rotation.from_matrix(R_cw).as_quat())
        t = [float(v) for v in -R_cw @ (scale * c)]
        lines += [f"{k + 1} {qw!r} {x!r} {y!r} {z!r} {t[0]!r} {t[1]!r} {t[2]!r} 1 {p['image']}", ""]
    (folder / "images.txt").write_text("\n".join(lines) + "\n")
    (folder / "points3D.txt").write_text("\n")
    return folder


def test_a_colmap_model_is_imported_by_the_tour(scene_dir: Path, tmp_path: Path) -> None:
    pytest.importorskip("pycolmap", reason="the 'colmap' extra (pycolmap) is not installed")
    from layoutmvs.formats.folder import read_scene

    original = read_scene(scene_dir, load_images=False)
    model = _colmap_model(scene_dir, tmp_path / "sparse", (128, 64))
    cfg = TourConfig(reconstruct=ReconstructConfig(options={"height": 64}), units="m", report=False)
    summary = run_tour(scene_dir, model, tmp_path / "t", cfg)
    assert summary.inputs.source == "colmap" and summary.steps["import"].status == "done"
    imported = read_scene(tmp_path / "t" / "scene", load_images=False)
    assert len(imported.panoramas) == len(original.panoramas)
    # the importer re-centres the world: the relative poses are the scene's own
    T0, U0 = original.panoramas[0].T_world_cam, imported.panoramas[0].T_world_cam
    for a, b in zip(original.panoramas[1:], imported.panoramas[1:], strict=True):
        np.testing.assert_allclose(np.linalg.inv(T0) @ a.T_world_cam, np.linalg.inv(U0) @ b.T_world_cam, atol=1e-6)
    assert (tmp_path / "t" / "fused" / "scene_layout.json").is_file()


def test_a_known_camera_height_makes_a_tour_in_unknown_units_metric(scene_dir: Path, tmp_path: Path) -> None:
    """A COLMAP model at a tenth of the scene's scale, units unknown, with the cameras' true height given:
    the tour finds the scale (a probe reconstruction in the model's units) and reconstructs in metres."""
    pytest.importorskip("pycolmap", reason="the 'colmap' extra (pycolmap) is not installed")
    from layoutmvs.formats.folder import read_scene

    original = read_scene(scene_dir, load_images=False)
    truth = [float(p.T_world_cam[2, 3] - original.rooms[0].floor_z) for p in original.panoramas]
    model = _colmap_model(scene_dir, tmp_path / "sparse", (128, 64), scale=0.1)
    cfg = TourConfig(
        reconstruct=ReconstructConfig(options={"height": 64}), camera_height=float(np.mean(truth)), report=False
    )
    summary = run_tour(scene_dir, model, tmp_path / "t", cfg)
    step = summary.steps["import"].figures
    assert step["scale"] == pytest.approx(10.0, rel=0.03) and "metric scale" in summary.steps["import"].line
    assert step["probe_scale"] != step["scale"]  # the wide probe, then the one at the reconstruction's settings
    scene = read_scene(tmp_path / "t" / "scene", load_images=False)
    assert scene.units == "m" and scene.metadata["levelling"]["scale"] == step["scale"]
    a, b = original.panoramas, scene.panoramas  # the relative poses are the scene's, in metres (to the scale found)
    true_d = np.linalg.norm(a[1].T_world_cam[:3, 3] - a[0].T_world_cam[:3, 3])
    got_d = np.linalg.norm(b[1].T_world_cam[:3, 3] - b[0].T_world_cam[:3, 3])
    assert got_d == pytest.approx(true_d, rel=0.03)
    heights = summary.steps["reconstruct"].figures["camera_heights"]
    assert np.allclose(heights, truth, rtol=0.02), (heights, truth)  # metres, as the tripod height says


@pytest.mark.parametrize("method,probe", [("mono", "photometric"), ("photometric", "photometric")])
def test_the_scale_probe_always_measures(scene_dir: Path, monkeypatch, method: str, probe: str) -> None:
    """``--camera-height`` with a method that measures nothing (``mono``, any method without source views:
    every view at 1.6 m) would scale the capture by ``H / 1.6``: the probe measures with photometric."""
    import layoutmvs.pipeline.reconstruct as recon_mod
    from layoutmvs.methods.mono import MonoOptions, make_mono
    from layoutmvs.methods.registry import method_spec, register_method, unregister_method
    from layoutmvs.pipeline.tour_scale import metric_scale

    seen = []

    def fake(scene, out, cfg, progress=False):
        seen.append(cfg.method)
        return SimpleNamespace(views=[SimpleNamespace(camera_height=2.0)])  # a Reconstruction's views

    monkeypatch.setattr(recon_mod, "reconstruct_scene", fake)
    cfg = TourConfig(reconstruct=ReconstructConfig(method=method), camera_height=1.5)
    found = metric_scale(scene_dir, cfg, wide=False)
    assert found.scale == pytest.approx(0.75) and found.probe_camera_height == pytest.approx(2.0)
    assert seen == [probe]
    # a held-out single-view method, registered by a user: never trusted to measure either
    register_method("my_single_view", make_mono, options=MonoOptions, needs_sources=False)
    try:
        assert not method_spec("my_single_view").needs_sources
        cfg = TourConfig(reconstruct=ReconstructConfig(method="my_single_view"), camera_height=1.5)
        metric_scale(scene_dir, cfg, wide=False)
        assert seen[-1] == "photometric"
    finally:
        unregister_method("my_single_view")


@pytest.mark.parametrize(
    "damage,expect",
    [
        (lambda d: d.__setitem__("steps", []), "tour.json: steps: expected an object of steps, got list"),
        (lambda d: d["steps"]["reconstruct"].pop("line"), "tour.json: steps.reconstruct.line: missing or not a string"),
        (lambda d: d["steps"].__setitem__("import", 5), "tour.json: steps.import: expected an object"),
        (lambda d: d["steps"].__setitem__("bogus\x1b", {}), "tour.json: steps.bogus\\x1b: expected an object"),
        (lambda d: d["steps"]["fuse"].__setitem__("fingerprint", 7), "tour.json: steps.fuse.fingerprint: missing"),
    ],
)
def test_a_damaged_tour_json_is_exit_2_naming_it(tour, tmp_path: Path, capsys, damage, expect: str) -> None:
    scene_dir, poses, out = tour
    copy = tmp_path / "t"
    shutil.copytree(out, copy)
    data = json.loads((copy / "tour.json").read_text())
    damage(data)
    (copy / "tour.json").write_text(json.dumps(data))
    assert main(["tour", str(scene_dir), str(poses), "--out", str(copy), "-q", "-o", "height=64"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and expect in err and "\x1b" not in err, err


def test_a_truncated_tour_json_says_so(tour, tmp_path: Path, capsys) -> None:
    scene_dir, poses, out = tour
    copy = tmp_path / "t"
    shutil.copytree(out, copy)
    (copy / "tour.json").write_text((out / "tour.json").read_text()[:40])
    assert main(["tour", str(scene_dir), str(poses), "--out", str(copy), "-q", "-o", "height=64"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "tour.json: truncated or not valid JSON" in err, err
    assert "not written by layoutmvs tour" not in err


def test_the_exit_code_of_a_rerun_comes_from_the_folders_not_tour_json(tour, tmp_path: Path, capsys) -> None:
    scene_dir, poses, out = tour
    copy = tmp_path / "t"
    shutil.copytree(out, copy)
    data = json.loads((copy / "tour.json").read_text())
    data["steps"]["reconstruct"]["failed"] = ["made up"]
    (copy / "tour.json").write_text(json.dumps(data))
    assert main(["tour", str(scene_dir), str(poses), "--out", str(copy), "-q", "-o", "height=64"]) == 0
    assert read_tour(copy)["steps"]["reconstruct"]["failed"] == []


def test_a_step_entry_round_trips_through_its_type() -> None:
    from layoutmvs.pipeline.tour_record import TourStep

    entry = {"status": "done", "line": "wrote x", "fingerprint": "ab", "seconds": 1.25, "panoramas": 3, "scale": 0.5}
    step = TourStep.from_json(entry)
    assert (step.status, step.line, step.fingerprint, step.seconds) == ("done", "wrote x", "ab", 1.25)
    assert dict(step.figures) == {"panoramas": 3, "scale": 0.5} and step.to_json() == entry
    skipped = {"status": "skipped", "line": "POSES is a scene folder: s", "scene": "s"}  # no fingerprint, no time
    assert TourStep.from_json(skipped).fingerprint is None and TourStep.from_json(skipped).to_json() == skipped
    odd = {"status": "done", "line": "x", "fingerprint": "f", "seconds": None}  # kept as the file had it
    assert TourStep.from_json(odd).seconds is None and TourStep.from_json(odd).to_json() == odd
    with pytest.raises(TypeError):
        step.figures["scale"] = 1.0  # type: ignore[index]  # read-only
