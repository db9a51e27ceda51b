"""``layoutmvs batch``: the launchers give the same outputs, resumption, failures, the aggregate, bad input."""

# ruff: noqa: F811  (the fixtures serial_run and tiny_scenes come from batch_helpers)
from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from batch_helpers import BATCH_ARGS, run_cli, serial_run, snapshot, tiny_scenes  # noqa: F401 (the fixtures)

from layoutmvs.batch.plan import read_entry

REPO = Path(__file__).resolve().parents[2]


def test_serial_batch_writes_every_stage_and_the_aggregate(serial_run: Path, tiny_scenes: Path) -> None:
    agg = json.loads((serial_run / "batch.json").read_text())
    assert agg["counts"] == {"scenes": 2, "done": 2, "failed": 0, "stale": 0, "pending": 0}
    assert agg["panoramas"] == {"reconstructed": 4, "failed": 0}
    for name in ("scene_00000", "scene_00001"):
        folder = serial_run / name
        assert {p.name for p in folder.iterdir()} >= {"reconstruction", "fused", "metrics.json", "fused_metrics.json"}
        entry = read_entry(folder)
        assert (
            entry is not None and entry["status"] == "done" and entry["stages"] == ["reconstruct", "fuse", "evaluate"]
        )
        # what the outputs record names the final folder, never a staging one
        fused = json.loads((folder / "fused" / "summary.json").read_text())
        assert fused["source_reconstruction"] == str((serial_run / name / "reconstruction").resolve())
        assert json.loads((folder / "metrics.json").read_text())["pred_dir"] == str(
            (folder / "reconstruction").resolve()
        )
    assert not [p for p in serial_run.rglob("*") if ".tmp-" in p.name]
    # the aggregate's figures are those of the scenes' own metrics files, pooled over their panoramas
    per_view = []
    for name in ("scene_00000", "scene_00001"):
        per_view += [r["depth_rmse"] for r in json.loads((serial_run / name / "metrics.json").read_text())["panoramas"]]
    mean = agg["metrics"]["reconstruction"]["mean"]["depth_rmse"]
    assert mean == pytest.approx(sum(per_view) / len(per_view), rel=1e-12)
    table = (serial_run / "table.md").read_text()
    assert "| per view | mean | 4 |" in table and "| fused | median | 4 |" in table
    assert f"{mean:.3f}" in table


def test_rerun_skips_complete_scenes_and_redoes_a_changed_one(
    serial_run: Path, tiny_scenes: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "out"
    shutil.copytree(serial_run, out)
    before = snapshot(out)
    stamps = {p: p.stat().st_mtime_ns for p in out.rglob("batch_entry.json")}
    scenes = [str(tiny_scenes / "scene_00000"), str(tiny_scenes / "scene_00001")]
    code, stdout, _ = run_cli([*BATCH_ARGS, *scenes, "--out", str(out), "--json"], capsys)
    result = json.loads(stdout)
    assert code == 0 and result["run"] == {"skipped": 2, "done": 0, "failed": 0, "launched": 0}
    assert {p: p.stat().st_mtime_ns for p in out.rglob("batch_entry.json")} == stamps and snapshot(out) == before
    # a changed input (one more file in a scene folder) changes that scene's key: only it runs again
    changed = tmp_path / "scenes" / "scene_00001"
    shutil.copytree(tiny_scenes / "scene_00001", changed)
    (changed / "notes.txt").write_text("captured on a Tuesday\n")
    code, stdout, _ = run_cli([*BATCH_ARGS, scenes[0], str(changed), "--out", str(out), "--json"], capsys)
    result = json.loads(stdout)
    assert code == 0 and result["run"] == {"skipped": 1, "done": 1, "failed": 0, "launched": 1}
    assert read_entry(out / "scene_00001")["scene_dir"] == str(changed.resolve())


def test_joblib_gives_the_serial_outputs(serial_run: Path, tiny_scenes: Path, tmp_path: Path) -> None:
    from layoutmvs.cli.main import main

    out = tmp_path / "out"
    scenes = [str(tiny_scenes / "scene_00000"), str(tiny_scenes / "scene_00001")]
    assert main([*BATCH_ARGS, *scenes, "--out", str(out), "--launcher", "joblib", "--jobs", "2"]) == 0
    a, b = snapshot(serial_run), snapshot(out)
    assert sorted(a) == sorted(b)
    for rel in a:
        assert a[rel] == b[rel], rel


def test_killed_batch_resumes_to_the_same_bytes(serial_run: Path, tiny_scenes: Path, tmp_path: Path) -> None:
    """SIGKILL to the whole batch (command, Hydra app) while the second scene is being written, then a rerun."""
    out = tmp_path / "out"
    scenes = [str(tiny_scenes / "scene_00000"), str(tiny_scenes / "scene_00001")]
    cmd = [sys.executable, "-m", "layoutmvs.cli.main", *BATCH_ARGS, *scenes, "--out", str(out)]
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    proc = subprocess.Popen(cmd, env=env, start_new_session=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 240
    try:
        while time.monotonic() < deadline:
            if (out / "scene_00000").is_dir() and list(out.glob(".scene_00001.tmp-*")):
                break
            assert proc.poll() is None, "the batch ended before it could be killed"
            time.sleep(0.05)
        else:
            pytest.fail("the second scene never started")
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    assert read_entry(out / "scene_00000")["status"] == "done" and not (out / "scene_00001").exists()
    assert list(out.glob(".scene_00001.tmp-*"))  # what SIGKILL leaves
    agg = json.loads((out / "batch.json").read_text())
    assert agg["counts"]["done"] == 1 and agg["counts"]["pending"] == 1
    from layoutmvs.cli.main import main

    assert main([*BATCH_ARGS, *scenes, "--out", str(out)]) == 0
    assert not [p for p in out.iterdir() if ".tmp-" in p.name]
    a, b = snapshot(serial_run), snapshot(out)
    assert sorted(a) == sorted(b)
    for rel in a:
        assert a[rel] == b[rel], rel


def test_a_failed_scene_is_recorded_and_retried_only_when_asked(
    tiny_scenes: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bare = tmp_path / "scenes" / "no_rooms"  # a scene without its true rooms cannot be evaluated
    shutil.copytree(tiny_scenes / "scene_00002", bare)
    meta = json.loads((bare / "scene.json").read_text())
    meta["rooms"] = []
    for p in meta["panoramas"]:
        p.pop("room", None)
    (bare / "scene.json").write_text(json.dumps(meta))
    out = tmp_path / "out"
    args = ["batch", "--method", "mono", "--evaluate", "--no-room-solve", "-q", str(bare), "--out", str(out)]
    code, _, _ = run_cli(args, capsys)
    assert code == 3
    entry = read_entry(out / "no_rooms")
    assert entry["status"] == "failed" and "no ground-truth rooms" in entry["error"] and entry["error_kind"] == "input"
    assert sorted(p.name for p in (out / "no_rooms").iterdir()) == [".layoutmvs-output.json", "batch_entry.json"]
    assert "no ground-truth rooms" in (out / "table.md").read_text()
    code, stdout, _ = run_cli([*args, "--json"], capsys)
    assert code == 3 and json.loads(stdout)["run"]["skipped"] == 1
    code, stdout, _ = run_cli([*args, "--json", "--retry-failed"], capsys)
    assert code == 3 and json.loads(stdout)["run"] == {"skipped": 0, "done": 0, "failed": 1, "launched": 1}
    code, stdout, _ = run_cli(["batch", "--status", str(out)], capsys)
    assert code == 0 and "0 of 1 scene(s) done, 1 failed" in stdout and "no ground-truth rooms" in stdout


def test_status_prints_the_progress(serial_run: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code, stdout, _ = run_cli(["batch", "--status", str(serial_run), "--json"], capsys)
    data = json.loads(stdout)
    assert code == 0 and data["counts"]["done"] == 2 and data["in_progress"] == []
    assert data["panoramas"]["reconstructed"] == 4


# --------------------------------------------------------------------------------------------- bad input


def _refused(args: list[str], capsys: pytest.CaptureFixture[str], out: Path | None = None) -> str:
    code, stdout, stderr = run_cli(args, capsys)
    assert code == 2, stderr
    lines = stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("layoutmvs batch: error: ") and stdout == ""
    if out is not None:
        assert not (out / "batch.json").exists() and not (out / ".batch").exists()
    return lines[0]


def test_an_entry_that_is_not_a_scene_is_refused(
    tiny_scenes: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    (tmp_path / "photos").mkdir()
    out = tmp_path / "out"
    line = _refused(["batch", str(tiny_scenes / "scene_00000"), str(tmp_path / "photos"), "--out", str(out)], capsys)
    assert "not a scene folder" in line and not out.exists()
    line = _refused(["batch", str(tmp_path / "nothing_*"), "--out", str(out)], capsys)
    assert "matches nothing" in line and not out.exists()
    (tmp_path / "list.txt").write_text(f"# scenes\n{tiny_scenes / 'scene_00000'}\nmissing_scene\n")
    line = _refused(["batch", "--list", str(tmp_path / "list.txt"), "--out", str(out)], capsys)
    assert "missing_scene" in line and not out.exists()


def test_two_entries_with_the_same_name_are_refused(
    tiny_scenes: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    other = tmp_path / "elsewhere" / "scene_00000"
    shutil.copytree(tiny_scenes / "scene_00001", other)
    out = tmp_path / "out"
    line = _refused(["batch", str(tiny_scenes / "scene_00000"), str(other), "--out", str(out)], capsys)
    assert "two scenes named 'scene_00000'" in line and not out.exists()


def test_an_unwritable_or_foreign_out_is_refused(
    tiny_scenes: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    scene = str(tiny_scenes / "scene_00000")
    (tmp_path / "a_file").write_text("x")
    line = _refused(["batch", scene, "--out", str(tmp_path / "a_file" / "out")], capsys)
    assert "not a folder" in line
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "thesis.tex").write_text("keep me")
    line = _refused(["batch", scene, "--out", str(mine)], capsys, mine)
    assert "not a layoutmvs batch output" in line and sorted(p.name for p in mine.iterdir()) == ["thesis.tex"]
    line = _refused(["batch", scene, "--out", str(tiny_scenes / "scene_00000" / "out")], capsys)
    assert "the input" in line and not (tiny_scenes / "scene_00000" / "out").exists()
    if os.geteuid() != 0:  # root writes anywhere
        locked = tmp_path / "locked"
        locked.mkdir()
        locked.chmod(0o555)
        try:
            line = _refused(["batch", scene, "--out", str(locked / "out")], capsys)
            assert "not writable" in line
        finally:
            locked.chmod(0o755)


def test_bad_options_are_refused(tiny_scenes: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    scene, out = str(tiny_scenes / "scene_00000"), tmp_path / "out"
    assert "--jobs" in _refused(["batch", scene, "--out", str(out), "--launcher", "joblib", "--jobs", "0"], capsys, out)
    assert "takes no job count" in _refused(["batch", scene, "--out", str(out), "--jobs", "2"], capsys, out)
    assert "needs --fuse" in _refused(["batch", scene, "--out", str(out), "-F", "tol=0.2"], capsys, out)
    assert "unknown setting" in _refused(["batch", scene, "--out", str(out), "--fuse", "-F", "nope=1"], capsys, out)
    assert "--out" in _refused(["batch", scene], capsys)
    assert "not a layoutmvs batch output" in _refused(["batch", "--status", str(tmp_path)], capsys)
    assert not out.exists()


@pytest.mark.slow
def test_submitit_local_runs_three_scenes(serial_run: Path, tiny_scenes: Path, tmp_path: Path) -> None:
    from layoutmvs.cli.main import main

    out = tmp_path / "out"
    scenes = [str(tiny_scenes / f"scene_0000{i}") for i in range(3)]
    assert main([*BATCH_ARGS, *scenes, "--out", str(out), "--launcher", "submitit_local", "--report"]) == 0
    agg = json.loads((out / "batch.json").read_text())
    assert agg["counts"]["done"] == 3 and agg["panoramas"]["reconstructed"] == 6
    assert list((out / ".batch" / "runs").glob("*/.submitit/*"))  # submitit's own job folders
    for i in range(3):
        assert (out / f"scene_0000{i}" / "report" / "index.html").is_file()
    # the two scenes the serial run made are the same (the report aside, which it did not write)
    a, b = snapshot(serial_run), snapshot(out)
    for rel, value in a.items():
        if (
            rel in ("batch.json", "table.md")
            or rel.endswith("batch_entry.json")
            or rel.endswith(".layoutmvs-output.json")
        ):
            continue
        assert b[rel] == value, rel


@pytest.mark.parametrize(
    ("option", "named"),
    [
        (["-L", "partition"], "expected KEY=VALUE"),
        (["-L", "=x"], "expected KEY=VALUE"),
        (["-L", "bad key=1"], "not a launcher setting name"),
        (["-L", "partition=cpu"], "has no setting 'partition'"),  # the basic launcher has none
        (["--launcher", "submitit_local", "-L", "nope=1"], "has no setting 'nope'"),
        (["--launcher", "submitit_local", "-L", "mem_gb=lots"], "refuses it"),
        (["--launcher", "submitit_slurm", "-L", "partition=a'b"], "refuses it"),
        (["--launcher", "submitit_slurm", "-L", "partition=[cpu"], "refuses it"),
    ],
)
def test_a_bad_launcher_option_writes_nothing(
    tiny_scenes: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], option: list[str], named: str
) -> None:
    out = tmp_path / "out"
    args = ["batch", "--method", "mono", str(tiny_scenes / "scene_00000"), "--out", str(out), *option]
    try:
        line = _refused(args, capsys)
    except SystemExit as exc:  # argparse's own refusal (KEY=VALUE read by the option's type)
        assert exc.code == 2
        lines = capsys.readouterr().err.strip().splitlines()
        assert len(lines) == 1
        line = lines[0]
    assert named in line and not out.exists()


def test_a_bad_launcher_option_leaves_an_existing_batch_as_it_was(
    serial_run: Path, tiny_scenes: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "out"
    shutil.copytree(serial_run, out)
    before = {p: p.stat().st_mtime_ns for p in out.rglob("*") if p.is_file() and p.suffix != ".lock"}
    args = [*BATCH_ARGS[:-1], str(tiny_scenes / "scene_00000"), "--out", str(out), "--launcher", "submitit_local"]
    assert "refuses it" in _refused([*args, "-L", "timeout_min=soon"], capsys)
    assert {p: p.stat().st_mtime_ns for p in out.rglob("*") if p.is_file() and p.suffix != ".lock"} == before


# ------------------------------------------------------------------------------ a damaged aggregate


def _damage(out: Path, how: str) -> None:
    agg, table = out / "batch.json", out / "table.md"
    if how == "truncated":
        agg.write_bytes(agg.read_bytes()[: agg.stat().st_size // 2])
        table.write_bytes(table.read_bytes()[:10])
    elif how == "empty":
        agg.write_bytes(b"")
        table.write_bytes(b"")
    elif how == "zeroed":  # a crash that left the tail as NUL bytes
        agg.write_bytes(agg.read_bytes()[:300] + b"\0" * 200)
        table.write_bytes(table.read_bytes()[:40] + b"\xff\0")


@pytest.mark.parametrize("how", ["truncated", "empty", "zeroed"])
def test_a_damaged_aggregate_is_rebuilt_by_a_run_and_by_status(
    serial_run: Path, tiny_scenes: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], how: str
) -> None:
    whole = snapshot(serial_run)
    scenes = [str(tiny_scenes / "scene_00000"), str(tiny_scenes / "scene_00001")]
    for via_status in (False, True):
        out = tmp_path / f"out{int(via_status)}"
        shutil.copytree(serial_run, out)
        _damage(out, how)
        args = ["batch", "--status", str(out)] if via_status else [*BATCH_ARGS, *scenes, "--out", str(out)]
        code, _, stderr = run_cli(args, capsys)
        assert code == 0, stderr
        notes = [line for line in stderr.splitlines() if "rebuilt from the scene folders' entries" in line]
        assert len(notes) == 1 and "batch.json' was" in notes[0], stderr
        assert ("table.md' was" in notes[0]) == (how != "zeroed")  # zeroed below its first line: ours, rewritten
        got = snapshot(out)
        assert got["batch.json"] == whole["batch.json"] and got["table.md"] == whole["table.md"]
        code, _, stderr = run_cli(args, capsys)  # whole again: nothing said
        assert code == 0 and "rebuilt" not in stderr


@pytest.mark.parametrize(
    ("name", "text"),
    [
        ("batch.json", '{"written_by": "someone else", "counts": {}}\n'),
        ("batch.json", '{"results": [1, 2'),  # a foreign JSON, truncated
        ("batch.json", "my notes on the batch\n"),
        ("table.md", "# My own table\n"),
    ],
)
def test_a_foreign_aggregate_file_is_still_refused(
    serial_run: Path, tiny_scenes: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], name: str, text: str
) -> None:
    out = tmp_path / "out"
    shutil.copytree(serial_run, out)
    (out / name).write_text(text)
    plan = (out / ".batch" / "plan.json").read_bytes()
    line = _refused([*BATCH_ARGS, str(tiny_scenes / "scene_00000"), "--out", str(out)], capsys)
    assert name in line and "refusing to replace it" in line
    assert (out / name).read_text() == text and (out / ".batch" / "plan.json").read_bytes() == plan
