"""One output style (issue 21.6): a human summary on stdout, JSON only with --json, progress on stderr."""

from __future__ import annotations

import argparse
import json

import pytest

from layoutmvs.cli.options import add_output_options, emit, progress_logger


def test_emit_prints_the_summary_or_one_json_object(capsys) -> None:
    p = argparse.ArgumentParser()
    add_output_options(p)
    emit(p.parse_args([]), ["wrote x", "2 rooms"], {"out": "x", "rooms": 2})
    assert capsys.readouterr().out == "wrote x\n2 rooms\n"
    emit(p.parse_args(["--json"]), ["wrote x"], {"out": "x", "rooms": 2})
    out = capsys.readouterr().out
    assert json.loads(out) == {"out": "x", "rooms": 2} and out.count("\n") == 1
    assert p.parse_args(["-q"]).quiet and p.parse_args(["--quiet"]).quiet


def test_progress_goes_to_stderr_only_after_the_first_seconds(capsys) -> None:
    assert progress_logger("layoutmvs x", quiet=True) is None
    quick = progress_logger("layoutmvs x", quiet=False, after_s=60.0)
    quick("1/3 a")  # a command that quick prints no progress (a refused input stays one line)
    slow = progress_logger("layoutmvs x", quiet=False, after_s=0.0)
    slow("2/3 b")
    captured = capsys.readouterr()
    assert captured.out == "" and captured.err == "layoutmvs x: 2/3 b\n"


@pytest.mark.parametrize(
    ("argv", "expect"),
    [
        (["reconstruct", "s", "--out", "o", "--overwirte"], "layoutmvs reconstruct: error: unrecognized arguments: "
         "--overwirte; did you mean --overwrite? (see layoutmvs reconstruct --help)"),
        (["fuse", "r", "--out", "o", "--mode", "rooms"], "layoutmvs fuse: error: argument --mode: invalid choice"),
        (["import", "poses"], "layoutmvs import poses: error: the following arguments are required"),
        (["tour", "a", "b", "--out", "c", "--overwrite"], "layoutmvs tour: error: unrecognized arguments: --overwrite"),
    ],
)  # fmt: skip
def test_a_bad_command_line_is_one_line_naming_the_subcommand(argv, expect, capsys, tmp_path, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)
    from layoutmvs.cli.main import main

    with pytest.raises(SystemExit) as exited:  # argparse exits (the console script's exit status)
        main(argv)
    assert exited.value.code == 2
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(expect), captured.err
    assert captured.out == "" and list(tmp_path.iterdir()) == []
