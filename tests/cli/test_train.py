"""``layoutmvs train``: the Hydra app behind the subcommand (runs, multirun, resume, config folder)."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest
import torch
import yaml

from layoutmvs.cli.main import main
from layoutmvs.cli.train import CONF_ENV, conf_dir
from layoutmvs.systems.layout import LayoutSystem, load_from_run

SMALL = [
    "data.height=64",
    "data.num_workers=0",
    "data.batch_size=2",
    "model.net.channels=[8,8,16,16]",
    "model.net.hidden=16",
    "model.net.sequence=conv",
    "trainer.log_every_n_steps=1",
]
# Resuming into a new run folder (Hydra's default: a new folder per run) makes ModelCheckpoint say that it
# cannot reload its best-k bookkeeping from the old folder; that is expected here and harmless.
DIRPATH_CHANGED = "ignore:The dirpath has changed from:UserWarning"


pytestmark = pytest.mark.usefixtures("restore_global_state")


@pytest.fixture()
def data_root(tiny_data_root: Path) -> Path:
    """The session's tiny training data (tests/conftest.py)."""
    return tiny_data_root


def _train(*args: str) -> int:
    return main(["train", *args])


def test_train_fast_dev_run_writes_the_run_folder(data_root: Path, tmp_path: Path) -> None:
    run = tmp_path / "run"
    code = _train(
        "experiment=layout", "trainer.fast_dev_run=true", f"data.root={data_root}", f"hydra.run.dir={run}", *SMALL
    )
    assert code == 0
    config = yaml.safe_load((run / ".hydra" / "config.yaml").read_text())
    assert config["task_name"] == "layout" and config["data"]["root"] == str(data_root)
    assert (run / "layout.log").is_file()


def test_train_multirun_sweeps_two_values(data_root: Path, tmp_path: Path) -> None:
    code = _train(
        "-m",
        "experiment=layout",
        "model.net.sequence=lstm,conv",
        "trainer.fast_dev_run=true",
        f"data.root={data_root}",
        f"paths.log_dir={tmp_path}",  # the default sweep folder: <log_dir>/<task_name>/multiruns/<time>/<job>
        *[o for o in SMALL if not o.startswith("model.net.sequence")],
    )
    assert code == 0
    (sweep,) = (tmp_path / "layout" / "multiruns").iterdir()
    assert (sweep / "multirun.yaml").is_file()
    seqs = [
        yaml.safe_load((sweep / str(i) / ".hydra" / "config.yaml").read_text())["model"]["net"]["sequence"]
        for i in (0, 1)
    ]
    assert seqs == ["lstm", "conv"]


@pytest.mark.filterwarnings(DIRPATH_CHANGED)
def test_resume_from_last_checkpoint_continues_the_epochs(data_root: Path, tmp_path: Path) -> None:
    common = ["experiment=layout", f"data.root={data_root}", *SMALL]
    first, second = tmp_path / "first", tmp_path / "second"
    assert _train(*common, "trainer.max_epochs=1", f"hydra.run.dir={first}") == 0
    last = first / "checkpoints" / "last.ckpt"
    ckpt1 = torch.load(last, map_location="cpu", weights_only=True)
    assert ckpt1["epoch"] == 0 and ckpt1["global_step"] == 3  # 6 training panoramas, batches of 2
    assert list((first / "checkpoints").glob("best-*.ckpt")), "the best checkpoint on val/iou_2d"
    metrics = (first / "csv" / "version_0" / "metrics.csv").read_text()
    assert "val/iou_2d" in metrics and "train/loss_step" in metrics

    system = load_from_run(last)
    assert isinstance(system, LayoutSystem) and not system.training
    for name, value in system.state_dict().items():
        torch.testing.assert_close(value, ckpt1["state_dict"][name])

    assert _train(*common, "trainer.max_epochs=2", f"ckpt_path={last}", f"hydra.run.dir={second}") == 0
    ckpt2 = torch.load(second / "checkpoints" / "last.ckpt", map_location="cpu", weights_only=True)
    assert ckpt2["epoch"] == 1 and ckpt2["global_step"] == 2 * ckpt1["global_step"]
    log = (second / "csv" / "version_0" / "metrics.csv").read_text().splitlines()
    epochs = {row.split(",")[0] for row in log[1:]} - {""}
    assert epochs == {"1"}  # only the resumed epoch ran


def test_bad_override_and_missing_checkpoint_fail(
    data_root: Path, tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    assert _train("experiment=no_such_experiment", f"hydra.run.dir={tmp_path / 'a'}") != 0
    code = _train(
        "experiment=layout",
        f"data.root={data_root}",
        f"ckpt_path={tmp_path / 'missing.ckpt'}",
        f"hydra.run.dir={tmp_path / 'b'}",
        *SMALL,
    )
    assert code != 0
    assert "missing.ckpt" in capsys.readouterr().err


def test_config_folder_from_the_environment(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture
) -> None:
    repo_conf = conf_dir()
    assert repo_conf == (Path(__file__).resolve().parents[2] / "conf")
    copy = tmp_path / "conf"
    shutil.copytree(repo_conf, copy)
    (copy / "experiment" / "mine.yaml").write_text("# @package _global_\ntask_name: mine\n")
    monkeypatch.setenv(CONF_ENV, str(copy))
    assert conf_dir() == copy.resolve()
    capsys.readouterr()
    assert _train("experiment=mine", "--cfg", "job") == 0
    assert "task_name: mine" in capsys.readouterr().out
    monkeypatch.setenv(CONF_ENV, str(tmp_path / "nowhere"))
    assert main(["train"]) == 2  # FileNotFoundError: a one-line message from `layoutmvs`
    assert CONF_ENV in capsys.readouterr().err


def test_help_lists_the_subcommand(capsys: pytest.CaptureFixture) -> None:
    with pytest.raises(SystemExit):
        main(["--help"])
    assert "train" in capsys.readouterr().out
