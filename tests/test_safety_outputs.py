"""No command writes over an input or a user's file; leftovers of killed runs; signals (issue 20, parts 2-3).

Every case reproduces a failure found on main 7356a96: exit 2 (bad input), one stderr line, and the
victim byte for byte unchanged.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import stat
import subprocess
import sys
import time
import uuid
from pathlib import Path

import pytest
import yaml

from layoutmvs.cli.main import main
from layoutmvs.formats.reconstruction_io import record_path
from layoutmvs.io.outdir import MANIFEST, STAGING_MARKER

IO_DIR = Path(__file__).resolve().parents[1] / "layoutmvs" / "io"


# scene_mem, scene_dir (read-only), scene_layouts, mono_rec: the tiny scene of tests/conftest.py, made once per run


@pytest.fixture()
def layouts(scene_layouts: Path) -> Path:
    return scene_layouts


@pytest.fixture()
def rec(mono_rec: Path) -> Path:
    """``reconstruct SCENE --out REC --layouts LAYOUTS --method mono --no-progress`` (read-only)."""
    return mono_rec


def _recon_argv(scene: Path, out: Path, layouts: Path) -> list[str]:
    args = ["reconstruct", str(scene), "--out", str(out), "--layouts", str(layouts), "--method", "mono"]
    return [*args, "--no-progress"]


def _recon(scene: Path, out: Path, layouts: Path, *extra: str) -> int:
    return main([*_recon_argv(scene, out, layouts), *extra])


def _one_error_line(err: str) -> str:
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1, err
    assert "Traceback" not in err
    return lines[0]


def _tree(folder: Path) -> dict[str, bytes | None]:
    """Every path under ``folder`` with its bytes (``None`` for a folder)."""
    return {p.relative_to(folder).as_posix(): None if p.is_dir() else p.read_bytes() for p in folder.rglob("*")}


def _refused(capsys: pytest.CaptureFixture[str], argv: list[str], needle: str) -> str:
    capsys.readouterr()
    assert main(argv) == 2, argv
    line = _one_error_line(capsys.readouterr().err)
    assert needle in line, line
    return line


def _reaped() -> int:
    """The pid of a process that has exited (and been reaped)."""
    proc = subprocess.Popen([sys.executable, "-S", "-c", "pass"])
    proc.wait(timeout=60)
    return proc.pid


# ------------------------------------------------------------------------------------------- evaluate --out


@pytest.mark.parametrize("victim", ["scene.json", "summary.json", "view record"])
@pytest.mark.parametrize("overwrite", [False, True])
def test_evaluate_out_never_replaces_an_input(victim, overwrite, scene_dir, rec, capsys):
    path = {"scene.json": scene_dir / "scene.json", "summary.json": rec / "summary.json"}.get(victim)
    path = path or record_path(rec, "p0")
    before = path.read_bytes()
    argv = ["evaluate", str(rec), str(scene_dir), "--out", str(path)] + (["--overwrite"] if overwrite else [])
    _refused(capsys, argv, "lies inside the input")
    assert path.read_bytes() == before


def test_evaluate_out_replaces_only_its_own_file(scene_dir, rec, tmp_path, capsys):
    user = tmp_path / "metrics.json"
    user.write_text('{"mine": true}\n')
    argv = ["evaluate", str(rec), str(scene_dir), "--out", str(user)]
    _refused(capsys, argv, "exists (pass --overwrite to replace it)")
    _refused(capsys, [*argv, "--overwrite"], "is not a layoutmvs evaluate output")
    assert user.read_text() == '{"mine": true}\n'
    own = tmp_path / "own.json"
    assert main(["evaluate", str(rec), str(scene_dir), "--out", str(own)]) == 0
    assert json.loads(own.read_text())["written_by"] == "layoutmvs evaluate"
    _refused(capsys, ["evaluate", str(rec), str(scene_dir), "--out", str(own)], "pass --overwrite")
    assert main(["evaluate", str(rec), str(scene_dir), "--out", str(own), "--overwrite"]) == 0
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []


@pytest.mark.parametrize("kind", ["fifo", "/dev/null", "symlink", "folder"])
def test_evaluate_out_never_replaces_a_special_file(kind, scene_dir, rec, tmp_path, capsys):
    user = tmp_path / "user.txt"
    user.write_text("mine")
    if kind == "fifo":
        out = tmp_path / "pipe"
        os.mkfifo(out)
    elif kind == "/dev/null":
        out = Path("/dev/null")
    elif kind == "symlink":
        out = tmp_path / "link.json"
        out.symlink_to(user)
    else:
        out = tmp_path / "folder"
        out.mkdir()
    mode = out.lstat().st_mode
    _refused(capsys, ["evaluate", str(rec), str(scene_dir), "--out", str(out), "--overwrite"], "not a plain file")
    assert out.lstat().st_mode == mode and user.read_text() == "mine"
    if kind == "symlink":
        assert os.readlink(out) == str(user)


# ------------------------------------------------------------------------------------------- ablation-table


def _run_folder(root: Path, task: str, seed: int = 0) -> Path:
    folder = root / f"seed_{seed}"
    (folder / ".hydra").mkdir(parents=True)
    cfg = {"task_name": task, "seed": seed, "model": {"semantic": "user", "mvs": {"sweep": "layout"}}}
    (folder / ".hydra" / "config.yaml").write_text(yaml.safe_dump(cfg))
    (folder / "csv" / "version_0").mkdir(parents=True)
    rows = "epoch,step,val/depth_rmse,val/element_l1,val/scale_error\n0,9,0.5,0.25,0.125\n"
    (folder / "csv" / "version_0" / "metrics.csv").write_text(rows)
    return folder


@pytest.mark.parametrize("victim", [".hydra/config.yaml", "csv/version_0/metrics.csv"])
@pytest.mark.parametrize("option", ["--out", "--json", "--update"])
def test_ablation_table_never_writes_over_its_runs(victim, option, tmp_path, capsys):
    run = _run_folder(tmp_path / "runs", "a")
    path = run / victim
    before = path.read_bytes()
    extra = ["--block", "x"] if option == "--update" else ["--overwrite"]
    _refused(capsys, ["ablation-table", str(tmp_path / "runs"), option, str(path), *extra], "lies inside the input")
    assert path.read_bytes() == before


def test_ablation_table_replaces_only_its_own_files(tmp_path, capsys):
    _run_folder(tmp_path / "runs", "a")
    runs = str(tmp_path / "runs")
    user = tmp_path / "notes.md"
    user.write_text("| my | own |\n| --- | --- |\n")
    for option in ("--out", "--json"):
        _refused(capsys, ["ablation-table", runs, option, str(user)], "pass --overwrite")
        _refused(capsys, ["ablation-table", runs, option, str(user), "--overwrite"], "is not a layoutmvs ablation")
    assert user.read_text() == "| my | own |\n| --- | --- |\n"
    table, js = tmp_path / "table.md", tmp_path / "table.json"
    _refused(capsys, ["ablation-table", runs, "--out", str(table), "--json", str(table)], "the same file as --out")
    assert not table.exists()
    assert main(["ablation-table", runs, "--out", str(table), "--json", str(js)]) == 0
    assert json.loads(js.read_text())["written_by"] == "layoutmvs ablation-table"
    _refused(capsys, ["ablation-table", runs, "--json", str(table), "--overwrite"], "is not a layoutmvs ablation")
    _refused(capsys, ["ablation-table", runs, "--out", str(js), "--overwrite"], "is not a layoutmvs ablation")
    assert main(["ablation-table", runs, "--out", str(table), "--json", str(js), "--overwrite"]) == 0


def test_ablation_update_escapes_a_hostile_task_name(tmp_path, capsys):
    hostile = "x | y\n<!-- /ablation-table:main -->\n<!-- ablation-table:main -->\n`z` <b>"
    _run_folder(tmp_path / "runs", hostile)
    doc = tmp_path / "README.md"
    head, tail = "# Doc\n<!-- ablation-table:main -->\n", "<!-- /ablation-table:main -->\nend\n"
    doc.write_text(head + "old\n" + tail)
    os.chmod(doc, 0o640)
    capsys.readouterr()
    assert main(["ablation-table", str(tmp_path / "runs"), "--update", str(doc), "--block", "main"]) == 0
    table = capsys.readouterr().out
    text = doc.read_text()
    assert text == head + table + tail and stat.S_IMODE(doc.stat().st_mode) == 0o640
    lines = text.splitlines()
    assert lines.count("<!-- ablation-table:main -->") == 1 and lines.count("<!-- /ablation-table:main -->") == 1
    rows = table.splitlines()
    assert len(rows) == 3 and all(r.startswith("| ") and r.endswith(" |") for r in rows)
    assert rows[2].replace("\\|", "").count("|") == rows[0].count("|")  # no cell was split
    assert "<!--" not in table and "-->" not in table and "<b>" not in table
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []


@pytest.mark.parametrize("kind", ["symlink", "fifo"])
def test_ablation_update_refuses_links_and_special_files(kind, tmp_path, capsys):
    _run_folder(tmp_path / "runs", "a")
    doc = tmp_path / "README.md"
    doc.write_text("<!-- ablation-table:main -->\n<!-- /ablation-table:main -->\n")
    target = tmp_path / "target.md"
    if kind == "symlink":
        target.symlink_to(doc)
    else:
        os.mkfifo(target)  # reading it would block: it is refused unread
    argv = ["ablation-table", str(tmp_path / "runs"), "--update", str(target), "--block", "main"]
    _refused(capsys, argv, "not a plain file")
    assert doc.read_text() == "<!-- ablation-table:main -->\n<!-- /ablation-table:main -->\n"


# ------------------------------------------------------------------------------------------- checkpoints


@pytest.mark.parametrize("overwrite", [False, True])
def test_checkpoint_commands_never_replace_a_file_that_is_not_a_checkpoint(overwrite, tmp_path, capsys):
    victim = tmp_path / "notes.safetensors"
    victim.write_bytes(b"my notes, not a checkpoint")
    old = tmp_path / "old.pt"
    old.write_bytes(b"never read")
    needle = "is not a layoutmvs checkpoint" if overwrite else "pass --overwrite"
    flag = ["--overwrite"] if overwrite else []
    _refused(capsys, ["export-checkpoint", str(tmp_path / "run.ckpt"), str(victim), *flag], needle)
    _refused(capsys, ["convert-checkpoint", str(old), str(victim), *flag], needle)
    assert victim.read_bytes() == b"my notes, not a checkpoint"
    run = tmp_path / "run.safetensors"
    run.write_bytes(b"x")
    _refused(capsys, ["export-checkpoint", str(run), str(run), "--overwrite"], "is the input")
    assert run.read_bytes() == b"x"


def test_convert_checkpoint_overwrite_replaces_a_checkpoint(tmp_path, capsys):
    import torch

    from layoutmvs.systems.checkpoint import PICKLE_FORMAT, read_checkpoint, shipped_checkpoint

    cfg, meta, state = read_checkpoint(shipped_checkpoint())
    old = tmp_path / "old.pt"
    torch.save({"format": PICKLE_FORMAT, "model": cfg, "state_dict": state, "meta": {"new": 1}}, old)
    new = tmp_path / "new.safetensors"
    shutil.copyfile(shipped_checkpoint(), new)
    _refused(capsys, ["convert-checkpoint", str(old), str(new)], "pass --overwrite")
    assert main(["convert-checkpoint", str(old), str(new), "--overwrite"]) == 0
    assert read_checkpoint(new)[1] == {"new": 1}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["new.safetensors", "old.pt"]


# ------------------------------------------------------------------------------------------- folders


@pytest.mark.parametrize("manifest_version", [2, 1])
def test_overwrite_refuses_an_empty_user_folder_inside_the_old_output(
    manifest_version, scene_dir, layouts, tmp_path, capsys
):
    out = tmp_path / "out"
    assert _recon(scene_dir, out, layouts) == 0
    if manifest_version == 1:  # written by an older layoutmvs: files only
        manifest = json.loads((out / MANIFEST).read_text())
        manifest.pop("dirs")
        manifest["version"] = 1
        (out / MANIFEST).write_text(json.dumps(manifest))
        assert _recon(scene_dir, out, layouts, "--overwrite") == 0  # its folders hold listed files: fine
        (out / MANIFEST).write_text(json.dumps(manifest))
    for mine in (out / "mine", out / "views" / "drafts" / "empty"):
        mine.mkdir(parents=True)
        before = _tree(out)
        _refused(capsys, [*_recon_argv(scene_dir, out, layouts), "--overwrite"], "did not write")
        assert _tree(out) == before
        shutil.rmtree(mine)
    shutil.rmtree(out / "views" / "drafts")
    assert _recon(scene_dir, out, layouts, "--overwrite") == 0


_STAGING_CHILD = """
import importlib, sys, time, types
pkg = types.ModuleType("lmdata")  # only outdir.py and lock.py, as a package of their own: starts fast
pkg.__path__ = [sys.argv[1]]
sys.modules["lmdata"] = pkg
outdir = importlib.import_module("lmdata.outdir")
with outdir.staged_output(sys.argv[2], "reconstruction", overwrite=len(sys.argv) > 3) as tmp:
    (tmp / "views").mkdir()
    (tmp / "views" / "half.json").write_text("{")
    print(tmp, flush=True)
    time.sleep(600)
"""


def _staging_child(out: Path, *overwrite: str) -> tuple[subprocess.Popen, Path]:
    """A process inside ``staged_output(out)`` (only outdir.py is loaded: it starts fast) and its folder."""
    proc = subprocess.Popen(
        [sys.executable, "-c", _STAGING_CHILD, str(IO_DIR), str(out), *overwrite], stdout=subprocess.PIPE, text=True
    )
    return proc, Path(proc.stdout.readline().strip())


def test_a_staging_folder_of_a_killed_run_is_removed_by_the_next_run(scene_dir, layouts, tmp_path, capsys):
    out = tmp_path / "out"
    killed, stale = _staging_child(out)
    killed.send_signal(signal.SIGKILL)
    killed.wait(timeout=60)
    killed.stdout.close()
    lock = tmp_path / ".out.layoutmvs.lock"
    assert stale.is_dir() and (stale / STAGING_MARKER).is_file() and lock.is_file()  # the killed run's lock stays
    # not ours: a folder of the same name pattern without a marker, and one holding a link
    dead = _reaped()
    foreign = tmp_path / f".out.tmp-{dead}-{uuid.uuid4().hex[:12]}"
    foreign.mkdir()
    (foreign / "thesis.tex").write_text("mine")
    linked = tmp_path / f".out.tmp-{dead}-{uuid.uuid4().hex[:12]}"
    shutil.copytree(stale, linked)
    json_marker = json.loads((linked / STAGING_MARKER).read_text())
    (linked / STAGING_MARKER).write_text(json.dumps({**json_marker, "pid": dead}))
    (linked / "link").symlink_to(tmp_path / "thesis")
    capsys.readouterr()
    assert _recon(scene_dir, out, layouts) == 0
    err = capsys.readouterr().err
    assert err.splitlines() == [
        f"layoutmvs: took over the lock left by a killed run (pid {killed.pid}): {lock}",
        f"layoutmvs: removed a staging folder left by a killed run (pid {killed.pid}): {stale}",
    ], err
    assert not stale.exists() and (foreign / "thesis.tex").read_text() == "mine"
    assert linked.is_dir() and not (out / STAGING_MARKER).exists() and not lock.exists()

    alive, live = _staging_child(
        out, "--overwrite"
    )  # a live writer: a second run is refused and leaves its folder alone
    try:
        before = _tree(out)
        assert _recon(scene_dir, out, layouts, "--overwrite") == 2
        line = _one_error_line(capsys.readouterr().err)
        assert f"another layoutmvs run (pid {alive.pid}) is writing it" in line and str(out) in line
        assert live.is_dir() and _tree(out) == before and lock.is_file()
    finally:
        alive.kill()
        alive.wait(timeout=60)
        alive.stdout.close()
    assert _recon(scene_dir, out, layouts, "--overwrite") == 0
    lines = capsys.readouterr().err.splitlines()
    assert len(lines) == 2 and all(f"(pid {alive.pid})" in ln for ln in lines) and not live.exists()


def test_a_previous_output_left_aside_by_a_killed_swap_is_put_back(scene_dir, layouts, tmp_path, capsys):
    out = tmp_path / "out"
    assert _recon(scene_dir, out, layouts) == 0
    before = _tree(out)
    old = tmp_path / f".out.old-{_reaped()}-{uuid.uuid4().hex[:12]}"
    os.replace(out, old)  # killed between the two renames of replace_folder
    capsys.readouterr()
    assert _recon(scene_dir, out, layouts) == 2
    put_back, refused = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
    assert "put back the previous output" in put_back and "exists and is not empty" in refused
    assert _tree(out) == before and not old.exists()
    shutil.copytree(out, old)  # killed after the swap, before the old one was deleted
    assert _recon(scene_dir, out, layouts, "--overwrite") == 0
    assert "removed a previous output left aside" in _one_error_line(capsys.readouterr().err)
    assert not old.exists()


# ------------------------------------------------------------------------------------------- small messages


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["reconstruct", "S", "--out", ""], "--out: empty path"),
        (["reconstruct", "S", "--out", "o", "--layout-ckpt", ""], "--layout-ckpt: empty path"),
        (["evaluate", "R", "", "--out", "m.json"], "SCENE_DIR: empty path"),
        (["export-checkpoint", "run.ckpt", ""], "OUT: empty path"),
        (["demo", "--rooms", "0"], "--rooms: expected an integer >= 1, got 0"),
        (["demo", "--views", "3", "2"], "--views: expected MIN MAX"),
    ],
)
def test_empty_paths_and_counts_name_the_option(argv, needle, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    _refused(capsys, argv, needle)
    assert list(tmp_path.iterdir()) == []


# ------------------------------------------------------------------------------------------- signals, stdout


def _default_signals() -> None:
    for sig in (signal.SIGINT, signal.SIGQUIT, signal.SIGHUP, signal.SIGTERM, signal.SIGUSR1, signal.SIGUSR2):
        signal.signal(sig, signal.SIG_DFL)


def _cli(*args: str, preexec=_default_signals, **kw) -> subprocess.Popen:  # noqa: ANN001
    """The CLI as a terminal starts it (every signal with its default disposition)."""
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    code = "from layoutmvs.cli.main import main; raise SystemExit(main())"
    return subprocess.Popen([sys.executable, "-c", code, *args], env=env, text=True, preexec_fn=preexec, **kw)


def _close_stdout() -> None:
    _default_signals()
    os.close(1)


def test_terminating_signals_exit_cleanly_and_remove_staging_folders(rec, tmp_path):
    """SIGHUP, SIGQUIT, SIGUSR1, SIGUSR2 (one demo each, in parallel) end like SIGTERM: 128 + the signal's
    number, one line, no staging folder; and `fuse` with a closed stdout exits 0 with its output whole."""
    sigs = [signal.SIGHUP, signal.SIGQUIT, signal.SIGUSR1, signal.SIGUSR2]
    procs: dict[signal.Signals, subprocess.Popen] = {}
    fused = tmp_path / "fused"
    fuse = _cli("fuse", str(rec), "--out", str(fused), stderr=subprocess.PIPE, preexec=_close_stdout)
    try:
        for sig in sigs:
            d = tmp_path / sig.name
            d.mkdir()
            argv = ["demo", "--out", str(d / "demo"), "--rooms", "3", "--height", "64", "--methods", "mono"]
            procs[sig] = _cli(*argv, "photometric", "--no-progress", stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        pending, deadline = set(sigs), time.time() + 600  # the children start slowly on a loaded machine
        while pending and time.time() < deadline:
            for sig in list(pending):
                if procs[sig].poll() is not None:
                    pytest.fail(f"{sig.name}: the demo ended before the signal: {procs[sig].communicate()}")
                if any(p.name.startswith(".demo.tmp") for p in (tmp_path / sig.name).iterdir()):
                    time.sleep(0.5)
                    procs[sig].send_signal(sig)
                    pending.discard(sig)
            time.sleep(0.05)
        assert not pending, f"no staging folder appeared for {pending}"
        for sig, proc in procs.items():
            out, err = proc.communicate(timeout=300)
            assert proc.returncode == 128 + sig, (sig.name, err, out[-300:])
            assert f"terminated ({sig.name}); nothing half-written was left" in _one_error_line(err)
            assert list((tmp_path / sig.name).iterdir()) == [], sig.name
        _, err = fuse.communicate(timeout=300)
        assert fuse.returncode == 0 and err == "", err
        assert (fused / "scene_layout.json").is_file() and (fused / MANIFEST).is_file()
    finally:
        for proc in [fuse, *procs.values()]:
            if proc.poll() is None:
                proc.kill()
            proc.communicate()
