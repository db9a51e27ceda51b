"""Safety and data integrity (issue: no user file deleted, no traceback, no silent wrong answer).

Each case reproduces a failure found on an earlier version; checkpoint cases are in
tests/systems/test_checkpoint.py, training cases in tests/cli/test_train.py.
"""

from __future__ import annotations

import json
import os
import signal
import struct
import subprocess
import sys
import time
import zlib
from pathlib import Path

import pytest
from support import tiny_config

from layoutmvs.cli.main import main
from layoutmvs.formats.folder import SceneFormatError, read_scene, write_scene
from layoutmvs.formats.layout_io import read_horizonnet_json
from layoutmvs.formats.reconstruction_io import record_path
from layoutmvs.formats.scene import Panorama, Scene
from layoutmvs.io.outdir import MANIFEST
from layoutmvs.pipeline.config import ReconstructConfig
from layoutmvs.pipeline.reconstruct import reconstruct_scene
from layoutmvs.synthetic.generate import generate_scene

# scene_mem, scene_dir (read-only), scene_layouts: the tiny scene of tests/conftest.py, made once per run


@pytest.fixture()
def layouts(scene_layouts: Path) -> Path:
    return scene_layouts


def _recon(scene: Path, out: Path, layouts: Path, *extra: str) -> int:
    args = ["reconstruct", str(scene), "--out", str(out), "--layouts", str(layouts), "--method", "mono"]
    return main([*args, "--no-progress", *extra])


def _one_error_line(err: str) -> str:
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1, err
    assert "Traceback" not in err
    return lines[0]


# ------------------------------------------------------------------------------------------- --overwrite


def test_reconstruct_overwrite_never_deletes_the_input_scene(scene_mem: Scene, layouts: Path, tmp_path: Path, capsys):
    out = tmp_path / "out"
    inner = write_scene(scene_mem, out / "scene")  # the scene folder sits inside OUT
    before = sorted(p.relative_to(inner) for p in inner.rglob("*"))
    assert _recon(inner, out, layouts, "--overwrite") == 2
    assert "contains the input" in _one_error_line(capsys.readouterr().err)
    assert sorted(p.relative_to(inner) for p in inner.rglob("*")) == before
    # and OUT inside the scene folder is refused too (it would write into the user's scene)
    assert _recon(inner, inner / "pred", layouts) == 2
    assert "lies inside the input" in _one_error_line(capsys.readouterr().err)
    assert not (inner / "pred").exists()


def test_reconstruct_overwrite_refuses_files_it_did_not_write(scene_dir: Path, layouts: Path, tmp_path: Path, capsys):
    out = tmp_path / "out"
    assert _recon(scene_dir, out, layouts) == 0
    assert _recon(scene_dir, out, layouts, "--overwrite") == 0  # its own output: replaced
    capsys.readouterr()
    metrics = out / "metrics.json"
    assert main(["evaluate", str(out), str(scene_dir), "--out", str(metrics)]) == 2  # never into an input
    assert "lies inside the input" in _one_error_line(capsys.readouterr().err) and not metrics.exists()
    metrics.write_text("{}")  # the user's own file in the old output
    assert _recon(scene_dir, out, layouts, "--overwrite") == 2
    assert "metrics.json" in _one_error_line(capsys.readouterr().err) and metrics.is_file()
    metrics.unlink()
    (out / "notes").mkdir()
    (out / "notes" / "thesis.tex").write_text("mine")
    assert _recon(scene_dir, out, layouts, "--overwrite") == 2
    assert "thesis.tex" in _one_error_line(capsys.readouterr().err)
    assert (out / "notes" / "thesis.tex").read_text() == "mine"


def test_overwrite_refuses_a_folder_of_another_kind(scene_dir: Path, layouts: Path, tmp_path: Path, capsys):
    out = tmp_path / "out"
    assert _recon(scene_dir, out, layouts) == 0
    fused = tmp_path / "fused"
    assert main(["fuse", str(out), "--out", str(fused)]) == 0
    capsys.readouterr()
    assert _recon(scene_dir, fused, layouts, "--overwrite") == 2  # a fusion output is not a reconstruction
    assert "not a reconstruction" in _one_error_line(capsys.readouterr().err)
    user = tmp_path / "user"
    user.mkdir()
    (user / "a.txt").write_text("x")
    assert main(["demo", "--out", str(user), "--overwrite", "--rooms", "1", "--no-progress"]) == 2
    assert "was not written by layoutmvs" in _one_error_line(capsys.readouterr().err)
    assert (user / "a.txt").read_text() == "x"


def test_demo_overwrite_keeps_the_old_output_until_the_new_one_is_complete(tmp_path: Path, capsys):
    out = tmp_path / "demo"
    args = ["demo", "--out", str(out), "--rooms", "1", "--views", "2", "2", "--height", "64", "--no-progress"]
    assert main([*args, "--methods", "mono", "--fuse"]) == 0
    before = (out / "metrics.json").read_bytes()
    capsys.readouterr()
    # a run that fails after the checks (a bad checkpoint for learned is only found when the method loads)
    bad = tmp_path / "bad.safetensors"
    bad.write_bytes(b"not a checkpoint")
    code = main([*args, "--methods", "mono", "learned", "--fuse", "--ckpt", f"learned={bad}", "--overwrite"])
    assert code == 2
    _one_error_line(capsys.readouterr().err)
    assert (out / "metrics.json").read_bytes() == before
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []


def test_generate_overwrite_checks_every_scene_folder_first(tmp_path: Path, capsys):
    out = tmp_path / "gen"
    args = ["generate", "--out", str(out), "--scenes", "2", "--height", "32", "--views-min", "2", "--views-max", "2"]
    assert main([*args, "--no-progress"]) == 0
    (out / "scene_00001" / "mine.txt").write_text("keep")
    stamp = (out / "scene_00000" / "scene.json").stat().st_mtime_ns
    assert main([*args, "--no-progress", "--overwrite"]) == 2
    assert "mine.txt" in _one_error_line(capsys.readouterr().err)
    assert (out / "scene_00001" / "mine.txt").read_text() == "keep"
    assert (out / "scene_00000" / "scene.json").stat().st_mtime_ns == stamp  # nothing rewritten before the check


# ------------------------------------------------------------------------------------------- output names


def test_panorama_ids_cannot_collide_with_output_names(scene_mem: Scene, tmp_path: Path):
    ids = ["summary", "scene_layout", "floor_plan"]
    panos = [Panorama(i, p.T_world_cam, p.room, p.image) for i, p in zip(ids, scene_mem.panoramas, strict=True)]
    for new, p in zip(panos, scene_mem.panoramas, strict=True):
        new.layout = p.layout
    root = write_scene(Scene("names", panos, scene_mem.rooms), tmp_path / "scene")
    out = tmp_path / "out"
    summary = reconstruct_scene(
        root, out, ReconstructConfig(method="mono", layouts_dir=root / "layout"), progress=False
    ).summary.to_json()
    assert [p["id"] for p in summary["panoramas"]] == ids
    assert json.loads((out / "summary.json").read_text())["method"] == "mono"
    assert json.loads(record_path(out, "summary").read_text())["pano_id"] == "summary"
    fused = tmp_path / "fused"
    assert main(["fuse", str(out), "--out", str(fused)]) == 0
    assert "rooms" in json.loads((fused / "scene_layout.json").read_text())
    assert json.loads(record_path(fused, "scene_layout").read_text())["pano_id"] == "scene_layout"


def test_panorama_ids_must_match_the_pattern_in_full(scene_dir: Path, tmp_path: Path):
    meta = json.loads((scene_dir / "scene.json").read_text())
    meta["panoramas"][0]["id"] = "p0\n"
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / "scene.json").write_text(json.dumps(meta))
    with pytest.raises(SceneFormatError, match="invalid panorama id"):
        read_scene(bad, load_images=False)


# ------------------------------------------------------------------------------------------- wrong answers


def test_evaluate_refuses_another_scenes_predictions(mono_rec: Path, tmp_path: Path, capsys):
    out = mono_rec  # _recon(scene_dir, out, layouts) == 0 of the tiny scene, once per run (tests/conftest.py)
    other = write_scene(generate_scene(5, 0, tiny_config()), tmp_path / "other")  # same ids p0..p2, other poses
    capsys.readouterr()
    assert main(["evaluate", str(out), str(other)]) == 2
    assert "the pose of panorama 'p0' differs" in _one_error_line(capsys.readouterr().err)


def test_colocated_sources_fall_back_and_say_so(scene_mem: Scene, tmp_path: Path):
    p0, p1 = scene_mem.panoramas[:2]
    twin = Panorama("twin", p0.T_world_cam.copy(), p0.room, p1.image)
    twin.layout = p1.layout
    p0c = Panorama("p0", p0.T_world_cam, p0.room, p0.image)
    p0c.layout = p0.layout
    root = write_scene(Scene("twins", [p0c, twin], scene_mem.rooms), tmp_path / "scene")
    out = tmp_path / "out"
    summary = reconstruct_scene(
        root, out, ReconstructConfig(method="photometric", layouts_dir=root / "layout"), progress=False
    ).summary.to_json()
    assert len(summary["warnings"]) == 2 and "no parallax" in summary["warnings"][0]
    rec = json.loads(record_path(out, "p0").read_text())
    assert rec["method_info"]["fallback"] == "mono" and rec["camera_height"] == pytest.approx(1.6)
    assert not any(e["measured"] for e in rec["elements"])


def test_layout_coordinates_outside_the_unit_range_are_errors_in_file_units(tmp_path: Path):
    good = {"uv": [[0.1, 0.3], [0.1, 0.7], [0.4, 0.3], [0.4, 0.7], [0.7, 0.3], [0.7, 0.7], [0.9, 0.3], [0.9, 0.7]]}
    for i, value, want in (
        (0, [-0.01, 0.3], r"uv\[0\] = \[-0.01, 0.3\]"),
        (5, [1.2, 0.7], r"uv\[5\] = \[1.2, 0.7\]"),
        (1, [0.1, 1.5], r"uv\[1\] = \[0.1, 1.5\]"),
    ):
        bad = json.loads(json.dumps(good))
        bad["uv"][i] = value
        path = tmp_path / "l.json"
        path.write_text(json.dumps(bad))
        with pytest.raises(ValueError, match=want + r" is outside \[0, 1\]"):
            read_horizonnet_json(path, 256, 512)


def test_bad_option_values_name_the_option(scene_dir: Path, layouts: Path, tmp_path: Path, capsys):
    args = ["reconstruct", str(scene_dir), "--out", str(tmp_path / "o"), "--layouts", str(layouts), "--no-progress"]
    assert main([*args, "--method", "photometric", "-o", "height=abc"]) == 2
    assert "option height: expected an integer, got 'abc'" in _one_error_line(capsys.readouterr().err)
    assert main([*args, "--method", "mono", "-o", "camera_height=-1"]) == 2
    assert "option camera_height" in _one_error_line(capsys.readouterr().err)
    assert not (tmp_path / "o").exists()


def test_single_panorama_scenes(scene_mem: Scene, tmp_path: Path, capsys):
    p = scene_mem.panoramas[0]
    solo = Panorama("solo", p.T_world_cam, p.room, p.image)
    solo.layout = p.layout
    root = write_scene(Scene("solo", [solo], scene_mem.rooms), tmp_path / "scene")
    for method in ("mono", "mono-sp"):
        out = tmp_path / method
        assert main(["reconstruct", str(root), "--out", str(out), "--method", method, "--no-progress"]) == 0
    capsys.readouterr()
    # a multi-view method falls back to the 2D layout; no other view has a camera height: the fixed 1.6 m
    assert main(["reconstruct", str(root), "--out", str(tmp_path / "ph"), "--method", "photometric"]) == 0
    assert "panorama 'solo': it is the only panorama of room" in capsys.readouterr().err
    rec = json.loads(record_path(tmp_path / "ph", "solo").read_text())
    assert rec["method_info"]["fallback"] == "mono" and rec["method_info"]["camera_height_source"] == "fixed"
    assert rec["camera_height"] == pytest.approx(1.6) and rec["source_ids"] == []


# ------------------------------------------------------------------------------------------- big inputs


def _png_header_only(path: Path, width: int, height: int) -> None:
    """A PNG whose header claims ``width x height`` (no pixel data: it is refused before decoding)."""

    def chunk(kind: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)

    ihdr = struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0)
    path.write_bytes(b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IEND", b""))


def test_huge_panoramas_are_refused_up_front(scene_dir: Path, tmp_path: Path, capsys):
    import shutil

    root = tmp_path / "scene"
    shutil.copytree(scene_dir, root)
    (root / MANIFEST).unlink()
    _png_header_only(root / "rgb" / "p0.png", 16384, 8192)
    for name in ("semantic", "depth", "layout_depth"):
        (root / name / "p0.png").unlink(missing_ok=True)
    (root / "layout" / "p0.json").unlink(missing_ok=True)
    assert main(["reconstruct", str(root), "--out", str(tmp_path / "o"), "--method", "mono", "--no-progress"]) == 2
    assert "16384x8192, larger than the 8192x4096" in _one_error_line(capsys.readouterr().err)


_BIG_SCENE = """
import sys
import numpy as np
from PIL import Image
from layoutmvs.formats.folder import write_scene
from layoutmvs.synthetic.generate import generate_scene
scene = generate_scene(0, 0, GeneratorConfig(preset="textured", height=256, views_min=3, views_max=3))
p = scene.panoramas[0]
p.image = np.asarray(Image.fromarray(p.image).resize((8192, 4096), Image.BILINEAR))
p.semantic = p.depth = p.layout_depth = None
p.layout = None
write_scene(scene, sys.argv[1])
"""

_PEAK = """
import json, resource, sys
from layoutmvs.pipeline.config import ReconstructConfig
from layoutmvs.pipeline.reconstruct import reconstruct_scene
reconstruct_scene(sys.argv[1], sys.argv[2], ReconstructConfig(method=sys.argv[3]), progress=False)
print(json.dumps(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024))
"""


def peak_rss_mb(scene: Path, out: Path, method: str) -> float:
    """Peak resident memory (MB) of reconstructing ``scene`` with ``method`` in a fresh process."""
    res = subprocess.run(
        [sys.executable, "-c", _PEAK, str(scene), str(out), method], capture_output=True, text=True, timeout=1800
    )
    assert res.returncode == 0, res.stderr[-2000:]
    return float(res.stdout.strip().splitlines()[-1])


@pytest.mark.slow
def test_an_8192_panorama_reconstructs_within_3_gb(tmp_path: Path):
    """Peak RSS of reconstructing a scene with one 8192 x 4096 panorama, every method, each in a fresh process."""
    scene = tmp_path / "scene"
    res = subprocess.run([sys.executable, "-c", _BIG_SCENE, str(scene)], capture_output=True, text=True, timeout=900)
    assert res.returncode == 0, res.stderr[-2000:]
    peaks = {m: peak_rss_mb(scene, tmp_path / m, m) for m in ("mono", "mono-sp", "photometric", "learned", "mvsnet-pf")}
    print(json.dumps(peaks))
    assert max(peaks.values()) <= 3072, peaks


# ------------------------------------------------------------------------------------------- signals, pipes


def _default_sigint() -> None:
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _cli(*args: str, **kw) -> subprocess.Popen:
    """The CLI as a terminal starts it. A shell without job control starts background jobs with SIGINT
    ignored, and Python then installs no KeyboardInterrupt handler: the child gets the default."""
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    code = "from layoutmvs.cli.main import main; raise SystemExit(main())"
    return subprocess.Popen([sys.executable, "-c", code, *args], env=env, text=True, preexec_fn=_default_sigint, **kw)


@pytest.mark.parametrize(("sig", "code"), [(signal.SIGTERM, 143), (signal.SIGINT, 130)])
def test_signals_exit_cleanly_and_remove_staging_folders(tmp_path: Path, sig: int, code: int):
    out = tmp_path / "demo"
    proc = _cli(
        "demo",
        "--out",
        str(out),
        "--rooms",
        "3",
        "--height",
        "64",
        "--methods",
        "mono",
        "photometric",
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )
    deadline = time.time() + 120
    while time.time() < deadline and not any(p.name.startswith(".demo.tmp") for p in tmp_path.iterdir()):
        time.sleep(0.05)
    time.sleep(1.0)
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == code, err
    assert "Traceback" not in err and ("terminated" in err or "interrupted" in err)
    assert list(tmp_path.iterdir()) == []


def test_a_closed_stdout_pipe_is_not_a_traceback(scene_dir: Path, mono_rec: Path):
    out = mono_rec  # _recon(scene_dir, out, layouts) == 0, once per run (tests/conftest.py); only read here
    proc = _cli("evaluate", str(out), str(scene_dir), stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    proc.stdout.close()  # like `| head -0`
    proc.stdout = None
    with proc.stderr:
        err = proc.stderr.read()
    proc.wait(timeout=120)
    assert proc.returncode in (0, 141), err
    assert "Traceback" not in err and "BrokenPipe" not in err


def test_debug_shows_the_traceback(tmp_path: Path, capsys):
    assert main(["--debug", "reconstruct", str(tmp_path / "none"), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "Traceback" in err and "no such folder" in err.splitlines()[-1]


def test_internal_errors_are_one_line_with_exit_1(monkeypatch, tmp_path: Path, capsys):
    import layoutmvs.pipeline.reconstruct as rc

    def boom(*a, **k):
        raise ZeroDivisionError("a bug")

    monkeypatch.setattr(rc, "reconstruct_scene", boom)
    assert main(["reconstruct", str(tmp_path), "--out", str(tmp_path / "o")]) == 1
    line = _one_error_line(capsys.readouterr().err)
    assert "internal error: ZeroDivisionError: a bug" in line and "--debug" in line


# ------------------------------------------------------------------------------------------- found by the fuzz tests


@pytest.mark.parametrize("key", ["seed", "sources", "strict", "overwrite", "method", "out_dir", "scene_dir"])
def test_options_named_like_parameters_are_method_options(key, scene_dir: Path, layouts: Path, tmp_path: Path, capsys):
    assert _recon(scene_dir, tmp_path / "o", layouts, "-o", f"{key}=1") == 2
    assert f"unknown option(s) ['{key}']" in _one_error_line(capsys.readouterr().err)
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("value", ["-1", "100000000000000000000000", "x"])
def test_bad_seeds_name_the_option(value, scene_dir: Path, layouts: Path, tmp_path: Path, capsys):
    with pytest.raises(SystemExit) as exc:
        _recon(scene_dir, tmp_path / "o", layouts, "--seed", value)
    assert exc.value.code == 2 and "--seed: expected an integer in [0, 2**32)" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("field", "value", "want"),
    [
        ("confidence", [1.0], "'confidence' must be a finite number"),
        ("floor_polygon", 1e308, "floor_polygon|beyond"),
        ("layout", None, "'layout' must be a HorizonNet JSON object"),
        ("source_ids", None, "'source_ids' must be a list"),
        ("method_info", -1, "'method_info' must be a JSON object"),
    ],
)
def test_malformed_records_are_input_errors(field, value, want, mono_rec_copy, tmp_path, capsys):
    out = mono_rec_copy  # a copy of _recon(scene_dir, out, layouts) == 0 (tests/conftest.py)
    rec = json.loads(record_path(out, "p0").read_text())
    if field == "confidence":
        rec["elements"][0]["confidence"] = value
    elif field == "floor_polygon":
        rec["floor_polygon"][0][0] = value
    else:
        rec[field] = value
    record_path(out, "p0").write_text(json.dumps(rec))
    capsys.readouterr()
    assert main(["fuse", str(out), "--out", str(tmp_path / "fused")]) == 2
    line = _one_error_line(capsys.readouterr().err)
    assert any(w in line for w in want.split("|")), line
    assert not (tmp_path / "fused").exists()


def test_a_malformed_failed_list_is_an_input_error(scene_dir: Path, mono_rec_copy: Path, capsys):
    out = mono_rec_copy  # a copy of _recon(scene_dir, out, layouts) == 0 (tests/conftest.py)
    summary = json.loads((out / "summary.json").read_text())
    summary["failed"] = None
    (out / "summary.json").write_text(json.dumps(summary))
    capsys.readouterr()
    assert main(["evaluate", str(out), str(scene_dir)]) == 2
    assert "'failed' must be a list" in _one_error_line(capsys.readouterr().err)


def test_camera_heights_outside_a_room_are_refused(scene_dir: Path, layouts: Path, tmp_path: Path, capsys):
    for value in ("1e200", "1e-300"):
        assert _recon(scene_dir, tmp_path / "o", layouts, "-o", f"camera_height={value}") == 2
        assert "option camera_height" in _one_error_line(capsys.readouterr().err)
