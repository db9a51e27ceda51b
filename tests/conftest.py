"""Shared pytest fixtures."""

from __future__ import annotations

import os
from collections.abc import Iterator
from pathlib import Path

import pytest
import torch


def pytest_addoption(parser: pytest.Parser) -> None:
    """``--device`` / ``--dtype``: what the device- and dtype-parametrised tests run on (tests/geometry).

    They must be registered here, in the root conftest, for pytest to accept them on any command line.
    """
    group = parser.getgroup("layoutmvs")
    group.addoption(
        "--device",
        default="cpu",
        help="comma-separated torch devices for tests taking a `device` argument (tests/geometry), e.g. "
        "'cpu', 'cuda', 'cuda:1', 'cpu,cuda', or 'all' (cpu plus cuda/mps where available); "
        "unavailable devices are skipped. Default: cpu.",
    )
    group.addoption(
        "--dtype",
        default="float32,float64",
        help="comma-separated floating dtypes for the `dtype` argument of tests/geometry: float16, bfloat16, "
        "float32, float64 or 'all'. Default: float32,float64 (the other folders keep their own dtype fixture).",
    )


@pytest.fixture(params=[torch.float32, torch.float64], ids=["float32", "float64"])
def dtype(request: pytest.FixtureRequest) -> torch.dtype:
    return request.param


@pytest.fixture(autouse=True)
def _seed() -> None:
    torch.manual_seed(0)


@pytest.fixture(scope="session")
def tiny_data_root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Two training scenes (seed 0) and one validation scene (seed 9: the val split) at 64 x 128, 3 views each.

    Shared read-only by the training tests (generated once per session).
    """
    from layoutmvs.synthetic.generate import GeneratorConfig, generate_scenes

    tiny = GeneratorConfig(height=64, supersample=1, views_min=3, views_max=3)
    root = tmp_path_factory.mktemp("tiny")
    generate_scenes(root / "a", 2, seed=0, config=tiny, progress=False)
    generate_scenes(root / "b", 1, seed=9, config=tiny, progress=False)
    return root


@pytest.fixture()
def restore_global_state() -> Iterator[None]:
    """seed_everything / Trainer(deterministic=True) set process-wide state: put it back."""
    env = dict(os.environ)
    det = torch.are_deterministic_algorithms_enabled()
    yield
    torch.use_deterministic_algorithms(det)
    os.environ.clear()
    os.environ.update(env)
