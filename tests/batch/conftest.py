"""Fixtures of the batch tests: tiny generated scenes and one serial batch of two of them."""

from __future__ import annotations

from pathlib import Path

import pytest
from batch_helpers import BATCH_ARGS

from layoutmvs.cli.main import main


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
