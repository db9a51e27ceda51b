"""One writer per output (``layoutmvs.io.lock``): a second concurrent writer of the same output -- any command --
is refused in one line (exit 2) and touches nothing; the lock of a killed run is taken over (one stderr line); a
lock file is never a "foreign file"; ``batch --status`` tells a killed run from a running one."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import uuid
from pathlib import Path

import pytest
from support import MonoFused

from layoutmvs.cli.main import main
from layoutmvs.io.lock import OutputBusyError, is_locked, lock_path, output_lock
from layoutmvs.io.outdir import STAGING_MARKER, check_output, staged_output

IO_DIR = Path(__file__).resolve().parents[1] / "layoutmvs" / "io"

# only lock.py and outdir.py, loaded as a package of their own (starts in a fraction of a second)
_HOLDER = """
import importlib, sys, time, types
pkg = types.ModuleType("lmdata")
pkg.__path__ = [sys.argv[1]]
sys.modules["lmdata"] = pkg
lock = importlib.import_module("lmdata.lock")
with lock.output_lock(sys.argv[2], inside=sys.argv[3] == "inside"):
    print("held", flush=True)
    time.sleep(600)
"""


def _holder(out: Path, inside: bool = False) -> subprocess.Popen:
    """A live process that holds the lock of ``out`` (until killed)."""
    argv = [sys.executable, "-c", _HOLDER, str(IO_DIR), str(out), "inside" if inside else "beside"]
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, text=True)
    assert proc.stdout.readline().strip() == "held"
    return proc


def _kill(proc: subprocess.Popen) -> None:
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=60)
    proc.stdout.close()


@pytest.fixture(scope="module")
def made(mono_fused: MonoFused) -> dict[str, Path]:
    """The session's seed-5 room (tests/conftest.py's ``mono_fused``), read-only."""
    scene, rec, fused = mono_fused(5)
    return {"root": scene.parents[1], "scene": scene, "rec": rec, "fused": fused}


def _tree(folder: Path) -> dict[str, bytes | None]:
    if not folder.exists():
        return {}
    return {p.relative_to(folder).as_posix(): (None if p.is_dir() else p.read_bytes()) for p in folder.rglob("*")}


def _commands(made: dict[str, Path], out: Path) -> dict[str, list[str]]:
    scene, rec, fused = made["scene"], made["rec"], made["fused"]
    return {
        "reconstruct": ["reconstruct", str(scene), "--out", str(out), "--method", "mono", "--layouts",
                        str(scene / "layout"), "-q"],
        "fuse": ["fuse", str(rec), "--out", str(out)],
        "export": ["export", str(fused), "--out", str(out)],
        "report": ["report", str(fused), "--out", str(out)],
        "view": ["view", str(fused), "--out", str(out)],
        "adapt": ["adapt", str(scene), "--out", str(out), "--steps", "1"],
        "tour": ["tour", str(scene), str(scene), "--out", str(out), "--method", "mono-sp", "-q"],
    }  # fmt: skip


@pytest.mark.parametrize("command", ["reconstruct", "fuse", "export", "report", "view", "adapt", "tour"])
def test_a_second_writer_of_the_same_output_is_refused(made, tmp_path: Path, capsys, command: str) -> None:
    name = {"export": "plan.geojson", "adapt": "layout.safetensors"}.get(command, "out")
    out = tmp_path / name
    proc = _holder(out, inside=command == "tour")
    try:
        capsys.readouterr()
        assert main(_commands(made, out)[command]) == 2
        err = capsys.readouterr().err
        lines = err.strip().splitlines()
        assert len(lines) == 1 and "Traceback" not in err, err
        assert f"another layoutmvs run (pid {proc.pid}) is writing it" in lines[0] and str(out) in lines[0]
        assert not os.path.lexists(out)  # nothing written
        assert sorted(p.name for p in tmp_path.iterdir()) == [lock_path(out).name]  # only the holder's lock
    finally:
        _kill(proc)


def test_a_second_tour_into_a_tour_folder_leaves_it_as_it_was(made, tmp_path: Path, capsys) -> None:
    """The reported race: a second tour (another method) while the first runs must not mix their outputs."""
    out = tmp_path / "tour"
    scene = made["scene"]
    assert main(["tour", str(scene), str(scene), "--out", str(out), "--method", "mono", "-q", "--no-report"]) == 0
    before = _tree(out)
    proc = _holder(out, inside=True)
    try:
        capsys.readouterr()
        assert main(["tour", str(scene), str(scene), "--out", str(out), "--method", "mono-sp", "-q"]) == 2
        assert "another layoutmvs run" in capsys.readouterr().err
        assert _tree(out) == before
    finally:
        _kill(proc)
    assert main(["tour", str(scene), str(scene), "--out", str(out), "--method", "mono", "-q", "--no-report"]) == 0
    err = capsys.readouterr().err
    assert f"took over the lock left by a killed run (pid {proc.pid})" in err
    assert _tree(out) == before and not lock_path(out).exists()  # up to date, and the lock is gone


@pytest.mark.parametrize("command", ["fuse", "export", "view"])
def test_the_lock_of_a_killed_run_is_taken_over_saying_so(made, tmp_path: Path, capsys, command: str) -> None:
    out = tmp_path / ("plan.geojson" if command == "export" else "out")
    proc = _holder(out)
    _kill(proc)
    lock = lock_path(out)
    assert lock.is_file() and json.loads(lock.read_text())["pid"] == proc.pid and not is_locked(lock)
    capsys.readouterr()
    assert main(_commands(made, out)[command]) == 0
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln.startswith("layoutmvs:")]
    assert err == [f"layoutmvs: took over the lock left by a killed run (pid {proc.pid}): {lock}"]
    assert out.exists() and not lock.exists()


def test_the_lock_is_exclusive_reentrant_and_removed(tmp_path: Path) -> None:
    out = tmp_path / "o"
    with output_lock(out) as lock:
        assert lock == tmp_path / ".o.layoutmvs.lock" and is_locked(lock)
        with output_lock(out):  # the same process: re-entrant (a tour writes tour.json under its own lock)
            pass
        assert lock.is_file()
        code = "import sys; sys.path.insert(0, sys.argv[1]); from layoutmvs.io.lock import is_locked; " \
               "print(is_locked(sys.argv[2]))"  # fmt: skip
        seen = subprocess.run([sys.executable, "-c", code, str(IO_DIR.parents[1]), str(lock)], capture_output=True,
                              text=True, timeout=120)  # fmt: skip
        assert seen.stdout.strip() == "True", seen.stderr
    assert not lock.exists() and not is_locked(lock)
    with pytest.raises(OutputBusyError):
        proc = _holder(out)
        try:
            with output_lock(out):
                pass
        finally:
            _kill(proc)


def test_a_lock_file_is_never_a_foreign_file(made, tmp_path: Path, capsys) -> None:
    out = tmp_path / "fused"
    assert main(["fuse", str(made["rec"]), "--out", str(out)]) == 0
    (out / ".views.layoutmvs.lock").write_text('{"pid": 1}')  # left inside by a killed nested writer
    check_output(out, "fusion", True)  # not "in the way"
    assert main(["fuse", str(made["rec"]), "--out", str(out), "--overwrite"]) == 0
    # a killed adapt leaves its lock in the tour's adapt folder: the tour still accepts the folder
    tour = tmp_path / "tour"
    scene = made["scene"]
    assert main(["tour", str(scene), str(scene), "--out", str(tour), "--method", "mono", "-q", "--no-report"]) == 0
    (tour / "adapt").mkdir(exist_ok=True)
    (tour / "adapt" / ".layout.safetensors.layoutmvs.lock").write_text('{"pid": 1}')
    (tour / ".tour.json.layoutmvs.lock").write_text('{"pid": 1}')
    capsys.readouterr()
    assert main(["tour", str(scene), str(scene), "--out", str(tour), "--method", "mono", "-q", "--no-report"]) == 0


def test_staged_output_holds_the_lock_for_the_whole_write(tmp_path: Path) -> None:
    out = tmp_path / "o"
    with staged_output(out, "demo") as tmp:
        assert is_locked(lock_path(out)) and (tmp / STAGING_MARKER).is_file()
        (tmp / "a.txt").write_text("a")
    assert not is_locked(lock_path(out)) and not lock_path(out).exists() and (out / "a.txt").is_file()


def test_batch_status_tells_a_killed_run_from_a_running_one(tmp_path: Path, capsys) -> None:
    from layoutmvs.batch.plan import BATCH_FOLDER

    out = tmp_path / "b"
    (out / BATCH_FOLDER).mkdir(parents=True)
    plan = {"written_by": "layoutmvs batch", "version": 1, "settings": {}, "settings_hash": "0", "todo": [0],
            "scenes": [{"name": "s0", "path": str(tmp_path / "s0"), "scene_hash": "0", "key": "0"}]}  # fmt: skip
    (out / BATCH_FOLDER / "plan.json").write_text(json.dumps(plan))
    staging = out / f".s0.tmp-{os.getpid() + 1}-{uuid.uuid4().hex[:12]}"
    staging.mkdir()

    def status() -> dict:
        capsys.readouterr()
        assert main(["batch", "--status", str(out), "--json"]) == 0
        return json.loads(capsys.readouterr().out)

    data = status()  # nobody holds the run lock nor the scene's lock: killed
    assert data["killed"] == ["s0"] and data["in_progress"] == [] and data["running"] is False
    capsys.readouterr()
    assert main(["batch", "--status", str(out)]) == 0
    line = capsys.readouterr().out
    assert "no batch running; 1 left half-written by a killed run" in line and "in progress" not in line
    run, job = _holder(out / BATCH_FOLDER / "run.lock"), _holder(out / "s0")  # a live run and its job
    try:
        lock = out / BATCH_FOLDER / ".run.lock.layoutmvs.lock"
        shutil.move(lock, out / BATCH_FOLDER / "run.lock")  # the runner's own lock file name (same inode: held)
        data = status()
        assert data["in_progress"] == ["s0"] and data["killed"] == [] and data["running"] is True
    finally:
        _kill(run)
        _kill(job)
