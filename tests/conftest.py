"""Shared pytest fixtures."""

from __future__ import annotations

import os
import shutil
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import TYPE_CHECKING

import pytest
import torch

if TYPE_CHECKING:
    from layoutmvs.formats.scene import Scene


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


def pytest_configure(config: pytest.Config) -> None:
    """Under pytest-xdist (``-n N``, as scripts/test.sh runs the suite) each worker process keeps to one
    thread, and so do the processes its tests start: N workers of the machine's thread count each would
    oversubscribe the cores (OpenMP's threads then spin against each other)."""
    if os.environ.get("PYTEST_XDIST_WORKER"):
        for name in ("OMP_NUM_THREADS", "MKL_NUM_THREADS"):
            os.environ[name] = "1"
        torch.set_num_threads(1)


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


@pytest.fixture(scope="session")
def one_epoch_run(tiny_data_root: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """``layoutmvs train experiment=layout trainer.max_epochs=1`` of the small network (``support.TRAIN_SMALL``)
    on ``tiny_data_root``: its run folder (``checkpoints/last.ckpt``, ``best-*.ckpt``, ``csv/``), made once per
    run and shared READ-ONLY (tests/cli/test_train.py's resume test, tests/cli/test_checkpoint_cli.py)."""
    from support import TRAIN_SMALL

    from layoutmvs.cli.main import main

    run = tmp_path_factory.mktemp("one_epoch_run") / "run"
    with pytest.MonkeyPatch.context() as mp:  # the child ignores the warning pyproject's filterwarnings ignore
        mp.setenv("PYTHONWARNINGS", "ignore::FutureWarning:pytorch_lightning.utilities._pytree")
        args = ["experiment=layout", f"data.root={tiny_data_root}", *TRAIN_SMALL, "trainer.max_epochs=1"]
        assert main(["train", *args, f"hydra.run.dir={run}"]) == 0
    return run


@pytest.fixture()
def restore_global_state() -> Iterator[None]:
    """seed_everything / Trainer(deterministic=True) set process-wide state: put it back."""
    env = dict(os.environ)
    det = torch.are_deterministic_algorithms_enabled()
    yield
    torch.use_deterministic_algorithms(det)
    os.environ.clear()
    os.environ.update(env)


# ------------------------------------------------------------------------------ the tiny scene, once per run
#
# Most pipeline, report and safety tests run on one tiny generated scene: seed 0, scene 0 of
# GeneratorConfig(preset="textured", height=64, views_min=3, views_max=3) (3 panoramas of one room, 64 x 128).
# It is generated, written and reconstructed once per test run. These folders are shared READ-ONLY: a test that
# changes a file copies it first (``scene_copy``, or shutil.copytree into its tmp_path).


@pytest.fixture(scope="session")
def scene_mem() -> Scene:
    """The tiny scene in memory (seed 0, scene 0 of ``support.tiny_config()``)."""
    from support import tiny_config

    from layoutmvs.synthetic.generate import generate_scene

    return generate_scene(0, 0, tiny_config())


@pytest.fixture(scope="session")
def scene_dir(scene_mem: Scene, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The tiny scene as a scene folder (``<tmp>/scene<N>/s0``); read-only, see ``scene_copy``."""
    from layoutmvs.formats.folder import write_scene

    return write_scene(scene_mem, tmp_path_factory.mktemp("scene") / "s0")


@pytest.fixture()
def scene_copy(scene_dir: Path, tmp_path: Path) -> Path:
    """A copy of the tiny scene folder that the test may change (``tmp_path / "scene"``)."""
    return Path(shutil.copytree(scene_dir, tmp_path / "scene", copy_function=shutil.copy2))


@pytest.fixture(scope="session")
def scene_layouts(scene_mem: Scene, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The tiny scene's true 2D layouts as HorizonNet JSON files (``--layouts``: what a user's layout tool gives)."""
    from layoutmvs.formats.layout_io import write_horizonnet_json

    d = tmp_path_factory.mktemp("layouts")
    for p in scene_mem.panoramas:
        write_horizonnet_json(p.layout, d / f"{p.id}.json")
    return d


@pytest.fixture(scope="session")
def mono_rec(scene_dir: Path, scene_layouts: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """``layoutmvs reconstruct SCENE --out REC --layouts LAYOUTS --method mono --no-progress`` of the tiny scene;
    read-only (a test that changes it copies it)."""
    from layoutmvs.cli.main import main

    out = tmp_path_factory.mktemp("mono_rec") / "rec"
    argv = ["reconstruct", str(scene_dir), "--out", str(out), "--layouts", str(scene_layouts), "--method", "mono"]
    assert main([*argv, "--no-progress"]) == 0
    return out


@pytest.fixture(scope="session")
def scene_seed1(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """Another tiny scene folder (seed 1, scene 0 of ``support.tiny_config(supersample=1)``) and a folder of its
    true 2D layouts (HorizonNet JSON); read-only (tests/cli/test_reconstruct_cli.py, test_checkpoint_cli.py)."""
    from support import tiny_config

    from layoutmvs.formats.folder import write_scene
    from layoutmvs.formats.layout_io import write_horizonnet_json
    from layoutmvs.synthetic.generate import generate_scene

    root = tmp_path_factory.mktemp("seed1")
    s = generate_scene(1, 0, tiny_config(supersample=1))
    layouts = root / "layouts"
    layouts.mkdir()
    for p in s.panoramas:
        write_horizonnet_json(p.layout, layouts / f"{p.id}.json")
    return write_scene(s, root / "scene"), layouts


@pytest.fixture()
def mono_rec_copy(mono_rec: Path, tmp_path: Path) -> Path:
    """A copy of ``mono_rec`` that the test may change (``tmp_path / "out"``)."""
    return Path(shutil.copytree(mono_rec, tmp_path / "out", copy_function=shutil.copy2))


@pytest.fixture(scope="session")
def mono_fused(tmp_path_factory: pytest.TempPathFactory) -> Callable[..., tuple[Path, Path, Path]]:
    """``mono_fused(seed, *fuse_args)``: ``support.mono_fused_scene`` made once per run for each ``(seed,
    fuse_args)`` (``<tmp>/mono_fusedN/{gen/scene_00000,rec,fused}``): the ``(scene, reconstruction, fused)``
    folders are shared READ-ONLY by the modules that ask for the same seed (copy them to change them)."""
    from support import mono_fused_scene

    made: dict[tuple[int, tuple[str, ...]], tuple[Path, Path, Path]] = {}

    def get(seed: int, *fuse_args: str) -> tuple[Path, Path, Path]:
        key = (seed, fuse_args)
        if key not in made:
            made[key] = mono_fused_scene(tmp_path_factory.mktemp(f"mono_fused{seed}"), seed, *fuse_args)
        return made[key]

    return get
