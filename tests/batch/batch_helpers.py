"""Helpers of the batch tests: running the command, comparing output folders."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest

from layoutmvs.cli.main import main

#: Keys whose values are measurements of the run (times, memory), not results.
MEASURED = {"timings", "seconds", "total_s", "setup_s", "s_per_view", "peak_rss_mb", "views_per_second_per_worker"}


def _strip(obj: Any, roots: tuple[str, ...]) -> Any:
    if isinstance(obj, dict):
        return {k: _strip(v, roots) for k, v in obj.items() if k not in MEASURED}
    if isinstance(obj, list):
        return [_strip(v, roots) for v in obj]
    if isinstance(obj, str):
        for r in roots:
            obj = obj.replace(r, "<DIR>")
        return obj
    return obj


def snapshot(out: Path) -> dict[str, Any]:
    """Every file under a batch folder but ``.batch/``: bytes, or JSON without the measured keys (and with the
    folder's own path written ``<DIR>``)."""
    files: dict[str, Any] = {}
    roots = (str(out.resolve()), str(out))
    for p in sorted(out.rglob("*")):
        rel = p.relative_to(out).as_posix()
        if rel.startswith(".batch") or not p.is_file():
            continue
        if p.suffix == ".json":
            files[rel] = _strip(json.loads(p.read_text(encoding="utf-8")), roots)
        else:
            files[rel] = p.read_bytes()
    return files


def run_cli(args: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    code = main(args)
    cap = capsys.readouterr()
    return code, cap.out, cap.err


BATCH_ARGS = ["batch", "--method", "mono", "--fuse", "--evaluate", "-q"]


# The batch tests' fixtures (here, not in a conftest.py: with --doctest-modules a second conftest.py that
# sorts before tests/conftest.py makes pytest import both as the module "conftest")
@pytest.fixture(scope="session")
def tiny_scenes(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Three generated scenes of two 64 x 128 panoramas each (seed 3)."""
    root = tmp_path_factory.mktemp("batch_scenes") / "scenes"
    args = ["generate", "--out", str(root), "--scenes", "3", "--height", "64", "--views-min", "2"]
    args += ["--views-max", "2", "--seed", "3", "--supersample", "1", "--no-progress"]
    assert main(args) == 0
    return root


@pytest.fixture(scope="session")
def serial_run(tiny_scenes: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The first two scenes through the basic (serial) launcher: mono, fused, evaluated."""
    out = tmp_path_factory.mktemp("batch_serial") / "out"
    code = main([*BATCH_ARGS, str(tiny_scenes / "scene_00000"), str(tiny_scenes / "scene_00001"), "--out", str(out)])
    assert code == 0
    return out
