"""No step follows a link out of its folder, no output lands in an input (named or found), and no reader blocks on
a FIFO or device: each refusal is one line naming the path and what it is, exit 2, nothing written."""

from __future__ import annotations

import json
import os
import shutil
import signal
from pathlib import Path

import pytest
from support import MonoFused

from layoutmvs.cli.main import main
from layoutmvs.io.filekind import NotRegularFileError, check_file, open_regular
from layoutmvs.io.hashing import file_sha256
from layoutmvs.io.jsonfile import read_json_file


@pytest.fixture(scope="module")
def made(mono_fused: MonoFused) -> dict[str, Path]:
    """The session's seed-6 room (tests/conftest.py's ``mono_fused``), read-only: ``root / "gen"`` holds the scene."""
    scene, rec, fused = mono_fused(6)
    return {"root": scene.parents[1], "scene": scene, "rec": rec, "fused": fused}


@pytest.fixture(autouse=True)
def _no_hang():
    """A reader that blocks on a FIFO fails the test instead of hanging it."""

    def boom(*_):
        raise TimeoutError("blocked for 30 s")

    old = signal.signal(signal.SIGALRM, boom)
    signal.alarm(30)
    yield
    signal.alarm(0)
    signal.signal(signal.SIGALRM, old)


def _refused(capsys, argv: list[str], *words: str) -> str:
    capsys.readouterr()
    assert main(argv) == 2
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    for w in words:
        assert w in lines[0], lines[0]
    return lines[0]


def _fifo(path: Path) -> Path:
    os.mkfifo(path)
    return path


# ------------------------------------------------------------------------------------------ links


def _tour_folder(root: Path) -> Path:
    out = root / "tour"
    out.mkdir()
    (out / "tour.json").write_text(json.dumps({"written_by": "layoutmvs tour", "version": 1, "steps": {}}))
    return out


@pytest.mark.parametrize("step", ["scene", "adapt", "reconstruction", "fused", "report"])
@pytest.mark.parametrize("target", ["folder", "dangling"])
def test_a_tour_step_folder_that_is_a_link_is_refused(made, tmp_path: Path, capsys, step: str, target: str) -> None:
    out = _tour_folder(tmp_path)
    elsewhere = tmp_path / "elsewhere"
    if target == "folder":
        elsewhere.mkdir()
        (elsewhere / "layout.safetensors").write_bytes(b"someone's")
    (out / step).symlink_to(elsewhere)
    scene = made["scene"]
    line = _refused(capsys, ["tour", str(scene), str(scene), "--out", str(out), "--method", "mono", "-q"])
    assert "symbolic link" in line and str(out / step) in line
    if target == "folder":
        assert [p.name for p in elsewhere.iterdir()] == ["layout.safetensors"]
        assert (elsewhere / "layout.safetensors").read_bytes() == b"someone's"
    assert sorted(p.name for p in out.iterdir()) == sorted([step, "tour.json"])


@pytest.mark.parametrize("command", ["fuse", "view", "report", "reconstruct"])
def test_an_output_folder_that_is_a_link_is_named_as_one(made, tmp_path: Path, capsys, command: str) -> None:
    target = tmp_path / "target"
    target.mkdir()
    link = tmp_path / "link"
    link.symlink_to(target)
    src = {"fuse": made["rec"], "reconstruct": made["scene"]}.get(command, made["fused"])
    argv = [command, str(src), "--out", str(link)] + (["--method", "mono"] if command == "reconstruct" else [])
    _refused(capsys, argv, "is a symbolic link, not a folder", str(link))
    assert list(target.iterdir()) == []


@pytest.mark.parametrize("where", ["scene/plan.geojson", "scene/layout/plan.geojson", "scene/rgb/x.json"])
def test_export_never_writes_into_the_scene_its_summary_names(made, capsys, where: str) -> None:
    out = made["root"] / "gen" / where.replace("scene", made["scene"].name, 1)
    before = sorted(p.relative_to(made["scene"]) for p in made["scene"].rglob("*"))
    argv = ["export", str(made["fused"]), "--out", str(out), "--format", "geojson"]
    _refused(capsys, argv, "input", str(made["scene"]))
    assert sorted(p.relative_to(made["scene"]) for p in made["scene"].rglob("*")) == before


def test_view_never_writes_into_the_scene_its_summary_names(made, capsys) -> None:
    out = made["scene"] / "page"
    _refused(capsys, ["view", str(made["fused"]), "--out", str(out)], "input", str(made["scene"]))
    assert not out.exists()
    out = made["scene"] / "layout" / "page"
    _refused(capsys, ["view", str(made["fused"]), "--out", str(out)], "lies inside the input", str(made["scene"]))
    assert not out.exists()


def _copy_scene(made, tmp_path: Path) -> tuple[Path, str]:
    scene = tmp_path / "scene"
    shutil.copytree(made["scene"], scene)
    pid = json.loads((scene / "scene.json").read_text())["panoramas"][0]["id"]
    return scene, pid


@pytest.mark.parametrize("kind", ["file-link", "folder-link", "fifo", "layout-link"])
def test_a_scene_file_that_is_a_link_or_fifo_is_refused(made, tmp_path: Path, capsys, kind: str) -> None:
    scene, pid = _copy_scene(made, tmp_path)
    outside = tmp_path / "outside"
    outside.mkdir()
    if kind == "file-link":
        shutil.move(scene / "rgb" / f"{pid}.png", outside / "x.png")
        (scene / "rgb" / f"{pid}.png").symlink_to(outside / "x.png")
        words = [f"rgb/{pid}.png", "is a symbolic link"]
    elif kind == "folder-link":
        shutil.move(scene / "rgb", outside / "rgb")
        (scene / "rgb").symlink_to(outside / "rgb")
        words = ["rgb: is a symbolic link"]
    elif kind == "fifo":
        (scene / "rgb" / f"{pid}.png").unlink()
        _fifo(scene / "rgb" / f"{pid}.png")
        words = [f"rgb/{pid}.png", "FIFO", "not a regular file"]
    else:
        shutil.move(scene / "layout" / f"{pid}.json", outside / "l.json")
        (scene / "layout" / f"{pid}.json").symlink_to(outside / "l.json")
        words = [f"layout/{pid}.json", "is a symbolic link"]
    out = tmp_path / "rec"
    _refused(capsys, ["reconstruct", str(scene), "--out", str(out), "--method", "mono"], *words)
    assert not out.exists()


# ------------------------------------------------------------------------------------------ special files


@pytest.mark.parametrize("special", ["fifo", "/dev/zero", "/dev/null"])
@pytest.mark.parametrize("flag", ["--layout-ckpt", "--ckpt", "POSES", "--layouts"])
def test_a_tour_never_reads_a_fifo_or_device(made, tmp_path: Path, capsys, special: str, flag: str) -> None:
    path = _fifo(tmp_path / "pipe") if special == "fifo" else Path(special)
    scene, out = made["scene"], tmp_path / "t"
    poses = str(path) if flag == "POSES" else str(scene)
    argv = ["tour", str(scene), poses, "--out", str(out), "--method", "mono", "-q"]
    if flag != "POSES":
        argv += [flag, str(path)]
    what = "FIFO (named pipe)" if special == "fifo" else "character device"
    noun = "folder" if flag == "--layouts" else "regular file"
    _refused(capsys, argv, flag, str(path), f"is a {what}, not a {noun}")
    assert not out.exists()


@pytest.mark.parametrize("special", ["fifo", "/dev/zero"])
def test_other_commands_never_read_a_fifo_or_device(made, tmp_path: Path, capsys, special: str) -> None:
    path = _fifo(tmp_path / "pipe") if special == "fifo" else Path(special)
    scene = made["scene"]
    recon = ["reconstruct", str(scene), "--out", str(tmp_path / "r"), "--method", "mono"]
    _refused(capsys, [*recon, "--layout-ckpt", str(path)], str(path), "not a regular file")
    _refused(capsys, ["adapt", str(scene), "--out", str(tmp_path / "a.safetensors"), "--ckpt", str(path)], str(path))
    _refused(capsys, ["import", "poses", str(scene), str(path), "--out", str(tmp_path / "s")], "not a regular file")
    assert not (tmp_path / "r").exists() and not (tmp_path / "s").exists()


def test_the_shared_readers_refuse_special_files(tmp_path: Path) -> None:
    pipe = _fifo(tmp_path / "pipe.json")
    for read in (lambda p: file_sha256(p, "x"), lambda p: read_json_file(p, "x"), lambda p: open_regular(p, "x")):
        for p in (pipe, Path("/dev/zero")):
            with pytest.raises(NotRegularFileError, match="not a regular file"):
                read(p)
    with pytest.raises(NotRegularFileError, match="is a folder, not a regular file"):
        check_file(tmp_path, "x")
    (tmp_path / "dangling").symlink_to(tmp_path / "none")
    with pytest.raises(NotRegularFileError, match="symbolic link to a missing file"):
        check_file(tmp_path / "dangling", "x")
    with pytest.raises(FileNotFoundError, match="not found"):
        check_file(tmp_path / "none", "x")
    assert file_sha256(_ok(tmp_path)) == ("2cf24dba5fb0a30e26e83b2ac5b9e29e1b161e5c1fa7425e73043362938b9824")


def _ok(tmp_path: Path) -> Path:
    (tmp_path / "ok").write_bytes(b"hello")
    return tmp_path / "ok"
