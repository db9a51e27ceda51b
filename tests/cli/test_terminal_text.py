"""Nothing from a file reaches the terminal raw (issue 30 C.1): every command's output goes through
layoutmvs.text's escaping, whatever the command prints (its lines, its JSON, its error), and the hints of the
command line (a misspelt subcommand, ``tour --overwrite``)."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
from support import MonoFused

import layoutmvs.cli.view as view_cli
from layoutmvs.cli.main import main

HOSTILE = ["\x1b]0;owned\x07", "\x1b[2J\x1b[H", "\x07", "a\x00b", "\x9b2J\x9d0;t\x9c", "abc\u202edcba", "\x7f"]
UNSAFE = set(map(chr, [*range(0x09), *range(0x0B, 0x20), *range(0x7F, 0xA0), *range(0x202A, 0x202F), 0x2066, 0x2069]))


def _raw(text: str) -> set[str]:
    return set(text) & UNSAFE


@pytest.fixture(scope="module")
def fused(mono_fused: MonoFused) -> dict[str, Path]:
    """The session's seed-5 room (tests/conftest.py's ``mono_fused``), read-only."""
    scene, rec, out = mono_fused(5)
    return {"root": scene.parents[1], "scene": scene, "rec": rec, "fused": out}


@pytest.mark.parametrize("evil", HOSTILE)
def test_whatever_a_command_prints_is_escaped(evil: str, monkeypatch, capsys) -> None:
    def run(args):
        print(f"stdout {evil} line")
        print(json.dumps({"x": evil}, ensure_ascii=False))
        raise ValueError(f"a file that names {evil}")

    monkeypatch.setattr(view_cli, "_run", run)
    code = main(["view", "somewhere", "--out", "nowhere"])
    got = capsys.readouterr()
    assert code == 2
    assert not _raw(got.out) and not _raw(got.err), (got.out, got.err)
    assert "\\x" in got.out + got.err or "\\u" in got.out + got.err
    assert json.loads(got.out.splitlines()[1])["x"] not in ("",)  # the JSON line stays JSON
    assert got.err.startswith("layoutmvs view: error: a file that names ")


def _hostile_copy(fused: dict[str, Path], where: Path, evil: str) -> tuple[Path, Path]:
    """The fused folder with a room named ``evil``, and its scene with ``evil`` as name and units."""
    scene, out = where / "scene", where / "fused"
    shutil.copytree(fused["scene"], scene)
    shutil.copytree(fused["fused"], out)
    meta = json.loads((scene / "scene.json").read_text())
    meta["metadata"]["units"] = f"u{evil}"
    (scene / "scene.json").write_text(json.dumps(meta))
    layout = json.loads((out / "scene_layout.json").read_text())
    layout["rooms"][0]["id"] = f"room{evil}"
    (out / "scene_layout.json").write_text(json.dumps(layout))
    return scene, out


@pytest.mark.parametrize("evil", ["\x1b]0;owned\x07\x1b[2J", "\x9b2J\u202e\x00"])
def test_names_and_units_from_files_never_reach_the_terminal_raw(fused, tmp_path: Path, capsys, evil: str) -> None:
    scene, out = _hostile_copy(fused, tmp_path, evil)
    runs = [
        ["export", str(out), "--scene", str(scene), "--format", "geojson", "--out", str(tmp_path / "a.geojson")],
        ["export", str(out), "--scene", str(scene), "--format", "svg", "--out", str(tmp_path / "a.svg"), "--json"],
        ["view", str(out), "--scene", str(scene), "--out", str(tmp_path / "v")],
        ["view", str(out), "--scene", str(scene), "--out", str(tmp_path / "v2"), "--json"],
    ]
    for argv in runs:
        code = main(argv)
        got = capsys.readouterr()
        assert code in (0, 2), (argv, got.err)  # 2: a validation of the units refusing it, in one line
        assert not _raw(got.out) and not _raw(got.err), (argv, got.out, got.err)
    page = tmp_path / "v" / "index.html"
    if page.is_file():  # the 3D page: hover texts, legend, table escaped for HTML too
        text = page.read_text(encoding="utf-8")
        body = text[text.index("<body>") :]
        scripts_free = body.split("<script>")[0] + body.split("</script>")[-1]
        assert not _raw(scripts_free)


def test_a_misspelt_subcommand_gets_a_suggestion(capsys) -> None:
    for typo, meant in (("tuor", "tour"), ("reconstuct", "reconstruct"), ("exprot", "export"), ("veiw", "view")):
        with pytest.raises(SystemExit) as exc:
            main([typo])
        err = capsys.readouterr().err
        assert exc.value.code == 2 and f"did you mean {meant}?" in err and len(err.strip().splitlines()) == 1


def test_tour_overwrite_says_a_tour_resumes_in_place(capsys) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["tour", "panos", "poses.json", "--out", "t", "--overwrite"])
    err = capsys.readouterr().err
    assert exc.value.code == 2 and "unrecognized arguments: --overwrite" in err and "resumes in place" in err
