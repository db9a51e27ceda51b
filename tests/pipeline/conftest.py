"""Fixtures of the pipeline tests: one tiny generated scene (3 panoramas of one room, 64 x 128), in memory and
as a scene folder, built once per module."""

from __future__ import annotations

from pathlib import Path

import pytest

from layoutmvs.formats.folder import write_scene
from layoutmvs.formats.scene import Scene
from layoutmvs.synthetic.generate import GeneratorConfig, generate_scene

TINY = GeneratorConfig(preset="textured", height=64, views_min=3, views_max=3)


@pytest.fixture(scope="module")
def scene_mem() -> Scene:
    return generate_scene(0, 0, TINY)


@pytest.fixture(scope="module")
def scene_dir(scene_mem: Scene, tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_scene(scene_mem, tmp_path_factory.mktemp("scene") / "s0")
