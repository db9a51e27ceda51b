"""``layoutmvs train`` / ``python -m layoutmvs.train``: the Hydra app (runs, multirun, resume, configs, errors)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest
import torch
import yaml
from hydra.core.override_parser.overrides_parser import OverridesParser
from support import TRAIN_SMALL

import layoutmvs
from layoutmvs.cli.main import main
from layoutmvs.cli.train import run
from layoutmvs.systems.checkpoint import load_from_run
from layoutmvs.systems.layout import LayoutSystem
from layoutmvs.train import CONF_ENV, DEBUG_ENV, compose_config, conf_dir

REPO = Path(layoutmvs.__file__).resolve().parent.parent
SMALL = TRAIN_SMALL
QUIET = ["callbacks.progress_bar=null", "trainer.enable_progress_bar=false"]
# Resuming into a new run folder (Hydra's default: a new folder per run) makes ModelCheckpoint say that it
# cannot reload its best-k bookkeeping from the old folder; that is expected here and harmless.
DIRPATH_CHANGED = "ignore:The dirpath has changed from:UserWarning"


pytestmark = pytest.mark.usefixtures("restore_global_state", "quiet_children")
#: The training process is a child: pyproject.toml's filterwarnings do not reach it, so it ignores the one
#: warning that they ignore (Lightning's use of torch's LeafSpec), which would be a second line on stderr.
CHILD_WARNINGS = "ignore::FutureWarning:pytorch_lightning.utilities._pytree"


@pytest.fixture()
def quiet_children(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("PYTHONWARNINGS", CHILD_WARNINGS)


@pytest.fixture()
def data_root(tiny_data_root: Path) -> Path:
    """The session's tiny training data (tests/conftest.py)."""
    return tiny_data_root


def _train(*args: str) -> int:
    return main(["train", *args])


def _default_sigint() -> None:
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _env(*paths: Path, **extra: str) -> dict[str, str]:
    """The environment of a subprocess: this checkout (and ``paths``) first on PYTHONPATH."""
    env = {k: v for k, v in os.environ.items() if k not in ("HYDRA_FULL_ERROR", CONF_ENV, DEBUG_ENV)}
    env["PYTHONPATH"] = os.pathsep.join([*map(str, paths), str(REPO), env.get("PYTHONPATH", "")])
    env.update(extra)
    return env


def _run(args: list[str], cwd: Path, timeout: float = 300, env: dict[str, str] | None = None):
    return subprocess.run(
        [sys.executable, *args], cwd=cwd, env=env or _env(), capture_output=True, text=True, timeout=timeout
    )


# ------------------------------------------------------------------------------------------------ runs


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
def test_resume_from_last_checkpoint_continues_the_epochs(data_root: Path, one_epoch_run: Path, tmp_path: Path) -> None:
    common = ["experiment=layout", f"data.root={data_root}", *SMALL]
    # the first run: the session's `trainer.max_epochs=1` of these settings (tests/conftest.py), read-only
    first, second = one_epoch_run, tmp_path / "second"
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


@pytest.mark.filterwarnings(DIRPATH_CHANGED)
def test_last_checkpoint_is_the_last_epoch_not_the_best(data_root: Path, tmp_path: Path) -> None:
    # monitor "step" with mode min: the first epoch is always the best, so a last.ckpt that followed
    # the best (Lightning's save_last) would stay at epoch 0
    run = tmp_path / "run"
    args = ["experiment=layout", f"data.root={data_root}", *SMALL, "trainer.max_epochs=3", f"hydra.run.dir={run}"]
    assert _train(*args, "callbacks.model_checkpoint.monitor=step", "callbacks.model_checkpoint.mode=min") == 0
    last = torch.load(run / "checkpoints" / "last.ckpt", map_location="cpu", weights_only=True)
    best = sorted((run / "checkpoints").glob("best-*.ckpt"))
    assert [p.name for p in best] == ["best-epoch000.ckpt"]
    assert last["epoch"] == 2 and last["global_step"] == 9
    assert sorted(p.name for p in (run / "checkpoints").iterdir()) == ["best-epoch000.ckpt", "last.ckpt"]


def test_python_dash_m_layoutmvs_train_is_the_same_app(tmp_path: Path) -> None:
    """``python -m layoutmvs.train`` (a plain @hydra.main reading sys.argv), from outside the repository."""
    out = _run(["-m", "layoutmvs.train", "experiment=layout_sp", "--cfg", "job"], cwd=tmp_path, timeout=120)
    assert out.returncode == 0, out.stderr
    cfg = yaml.safe_load(out.stdout)
    assert cfg["task_name"] == "layout_sp" and cfg["model"]["scale_head"] is not None


def test_help_lists_the_subcommand_and_the_config_groups(capfd: pytest.CaptureFixture) -> None:
    with pytest.raises(SystemExit):
        main(["--help"])
    assert "train" in capfd.readouterr().out
    assert _train("--help") == 0  # Hydra's app help: the config groups
    out = capfd.readouterr().out
    for group in ("experiment:", "debug:", "sweep:", "trainer:"):
        assert group in out, group
    assert "ddp_cpu" in out and "ablation" in out and "fdr" in out


# --------------------------------------------------------------------------------------------- configs


def test_configs_are_the_package_layoutmvs_conf() -> None:
    import layoutmvs.conf

    assert conf_dir() == Path(layoutmvs.conf.__file__).parent
    assert (conf_dir() / "train.yaml").is_file()
    assert compose_config(["experiment=mvlayout"]).task_name == "mvlayout"


def test_config_folder_from_the_environment(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capfd: pytest.CaptureFixture
) -> None:
    extra = tmp_path / "conf"
    (extra / "experiment").mkdir(parents=True)
    (extra / "experiment" / "mine.yaml").write_text(
        "# @package _global_\ndefaults:\n  - layout\n  - _self_\ntask_name: mine\n"
    )
    monkeypatch.setenv(CONF_ENV, str(extra))
    capfd.readouterr()
    assert _train("experiment=mine", "--cfg", "job") == 0
    out = yaml.safe_load(capfd.readouterr().out)
    assert out["task_name"] == "mine" and out["data"]["num_sources"] == 0  # built on the shipped layout.yaml
    monkeypatch.setenv(CONF_ENV, str(tmp_path / "nowhere"))
    assert _train("experiment=layout", "--cfg", "job") == 2
    err = capfd.readouterr().err.strip()
    assert CONF_ENV in err and "nowhere" in err and len(err.splitlines()) == 1


def test_debug_configs(tmp_path: Path) -> None:
    base = ["experiment=layout", f"paths.output_dir={tmp_path}"]
    default = compose_config([*base, "debug=default"])
    assert default.task_name == "debug" and default.logger is None
    assert default.trainer.max_epochs == 1 and default.trainer.accelerator == "cpu" and default.trainer.devices == 1
    assert default.trainer.deterministic is True and default.data.num_workers == 0
    fdr = compose_config([*base, "debug=fdr", "trainer=ddp"])  # the debug setup wins over the trainer
    assert fdr.trainer.fast_dev_run is True and fdr.trainer.accelerator == "cpu" and fdr.trainer.devices == 1
    assert fdr.trainer.strategy == "auto" and fdr.trainer.precision == "32-true"
    overfit = compose_config([*base, "debug=overfit"])
    assert overfit.trainer.overfit_batches == 3 and overfit.callbacks.model_checkpoint is None
    limit = compose_config([*base, "debug=limit"])
    assert limit.trainer.limit_train_batches == 4 and limit.trainer.limit_val_batches == 2


def test_debug_fdr_runs(data_root: Path, tmp_path: Path) -> None:
    run = tmp_path / "run"
    assert _train("experiment=layout", "debug=fdr", f"data.root={data_root}", f"hydra.run.dir={run}", *SMALL) == 0
    assert (run / "debug.log").is_file() and not (run / "csv").exists()  # no loggers


def test_trainer_precision_and_ddp_cpu(tmp_path: Path) -> None:
    base = ["experiment=layout", f"paths.output_dir={tmp_path}"]
    assert compose_config([*base, "trainer=gpu"]).trainer.precision == "bf16-mixed"
    assert compose_config([*base, "trainer=ddp"]).trainer.precision == "bf16-mixed"
    ddp = compose_config([*base, "trainer=ddp_cpu"]).trainer
    assert ddp.accelerator == "cpu" and ddp.devices == 2 and ddp.precision == "32-true"
    assert ddp.strategy.process_group_backend == "gloo"


def test_launcher_configs_for_clusters() -> None:
    """hydra/launcher=submitit_slurm | submitit_local (the plugin's) and slurm_gpu (the project's preset)."""
    base = ["sweep=ablation", "trainer=gpu"]
    slurm = compose_config([*base, "hydra/launcher=submitit_slurm", "hydra.launcher.partition=gpu",
                            "hydra.launcher.gpus_per_node=1", "hydra.launcher.timeout_min=120"],
                           return_hydra_config=True)  # fmt: skip
    launcher = slurm.hydra.launcher
    assert launcher._target_.endswith("submitit_launcher.SlurmLauncher")
    assert launcher.partition == "gpu" and launcher.gpus_per_node == 1 and launcher.timeout_min == 120
    assert launcher.submitit_folder == "./outputs/ablation/.submitit/%j"  # inside the sweep's folder
    assert slurm.trainer.precision == "bf16-mixed"
    local = compose_config(["hydra/launcher=submitit_local"], return_hydra_config=True).hydra.launcher
    assert local._target_.endswith("submitit_launcher.LocalLauncher")
    preset = compose_config([*base, "hydra/launcher=slurm_gpu", "hydra.launcher.gpus_per_node=4",
                             "hydra.launcher.tasks_per_node=4", "trainer=ddp", "trainer.devices=4"],
                            return_hydra_config=True)  # fmt: skip
    assert preset.hydra.launcher._target_.endswith("submitit_launcher.SlurmLauncher")
    assert preset.hydra.launcher.gpus_per_node == 4 and preset.hydra.launcher.tasks_per_node == 4
    assert preset.hydra.launcher.cpus_per_task == 8 and preset.hydra.launcher.timeout_min == 180
    assert preset.trainer.devices == 4 and preset.trainer.strategy == "ddp" and preset.trainer.precision == "bf16-mixed"


def test_ablation_sweep_config() -> None:
    from hydra._internal.core_plugins.basic_sweeper import BasicSweeper

    cfg = compose_config(["sweep=ablation"], return_hydra_config=True)
    assert cfg.data.height == 128 and cfg.data.batch_size == 4 and cfg.data.num_workers == 0
    assert cfg.trainer.max_epochs == 5 and cfg.trainer.limit_train_batches == 150
    assert cfg.hydra.sweep.dir == "./outputs/ablation" and cfg.hydra.sweep.subdir == "train/seed_0"
    params = dict(cfg.hydra.sweeper.params)
    experiments = params["experiment"].split(",")
    assert experiments == [
        "mvlayout", "mvlayout_nosem", "mvlayout_learned_sem", "mvlayout_user_sem",
        "mvlayout_attention", "mvlayout_sphere", "mvlayout_e2e", "mvlayout_frozen",
        "mvlayout_scale", "mvlayout_scale_cascade", "mvlayout_scale_noise",
    ]  # fmt: skip
    assert all((conf_dir() / "experiment" / f"{e}.yaml").is_file() for e in experiments)
    overrides = OverridesParser.create().parse_overrides([f"{k}={v}" for k, v in params.items()])
    (jobs,) = BasicSweeper.split_arguments(overrides, max_batch_size=None)
    assert len(jobs) == 11 * 3
    assert params["seed"] == "0,1,2"
    # the budget wins over the experiments: it comes after them in the defaults list
    assert compose_config(["sweep=ablation", "experiment=mvlayout"]).data.height == 128


def test_ablation_sweep_runs_with_the_swept_keys_replaced(data_root: Path, tmp_path: Path) -> None:
    """``-m sweep=ablation``: the sweep folder layout; command-line values replace the swept lists."""
    code = _train(
        "-m",
        "sweep=ablation",
        "experiment=layout",  # instead of the 8 mvlayout rows
        "seed=0,1",
        "trainer.fast_dev_run=true",
        f"data.root={data_root}",
        f"paths.log_dir={tmp_path}",
        *SMALL,
    )
    assert code == 0
    for seed in (0, 1):
        config = yaml.safe_load(
            (tmp_path / "ablation" / "layout" / f"seed_{seed}" / ".hydra" / "config.yaml").read_text()
        )
        assert config["seed"] == seed and config["trainer"]["limit_train_batches"] == 150


# ---------------------------------------------------------------------------------------------- errors


@pytest.mark.parametrize("full_error", [False, True], ids=["plain", "HYDRA_FULL_ERROR"])
@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["experiment=nope"], "experiment/nope"),
        (["trainer.no_such_key=1"], "trainer.no_such_key"),
        (["+trainer.no_such_arg=1"], "no_such_arg"),  # composes, but the Trainer has no such argument
        (["data.batch_size=-3"], "data.batch_size"),
        (["data.root={tmp}/nowhere"], "data.root"),
        (["data.root={tmp}"], "data.root"),  # an empty folder: no scenes
        (["data.val_root={tmp}/nowhere"], "data.val_root"),
        (["data.x=["], "data.x=["),
        (["ckpt_path={tmp}/missing.ckpt"], "missing.ckpt"),
        (["optimized_metric=val/nope", "trainer.fast_dev_run=true"], "optimized_metric"),
    ],
    ids=lambda v: v if isinstance(v, str) else None,
)
def test_config_errors_are_one_line_and_exit_2(
    args: list[str],
    needle: str,
    full_error: bool,
    data_root: Path,
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    capfd: pytest.CaptureFixture,
) -> None:
    if full_error:
        monkeypatch.setenv("HYDRA_FULL_ERROR", "1")
    empty = tmp_path / "empty"
    empty.mkdir()
    args = [a.replace("{tmp}", str(empty)) for a in args]
    common = ["experiment=layout", f"data.root={data_root}", f"hydra.run.dir={tmp_path / 'run'}", *SMALL, *QUIET]
    capfd.readouterr()
    assert _train(*common, *args) == 2
    err = capfd.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    assert err.startswith("layoutmvs train: error: ") and needle in err and "Traceback" not in err
    assert os.environ.get("HYDRA_FULL_ERROR") == ("1" if full_error else None)  # put back after the run


def test_a_bad_hydra_flag_is_argparse_s_message(capfd: pytest.CaptureFixture) -> None:
    """Hydra's own flags are parsed by Hydra's argparse parser: its usage and error, exit code 2."""
    capfd.readouterr()
    assert _train("experiment=layout", "--cfg", "bogus") == 2
    err = capfd.readouterr().err
    assert "--cfg" in err and "invalid choice: 'bogus'" in err and "Traceback" not in err


@pytest.mark.filterwarnings("ignore:Total length of `DataLoader` across ranks is zero:UserWarning")
def test_a_run_that_trains_no_batch_fails(data_root: Path, tmp_path: Path, capfd: pytest.CaptureFixture) -> None:
    run = tmp_path / "run"
    common = ["experiment=layout", f"data.root={data_root}", f"hydra.run.dir={run}", *SMALL, *QUIET]
    capfd.readouterr()
    assert _train(*common, "trainer.limit_train_batches=0") == 2
    err = capfd.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "no training batch ran" in err and "limit_train_batches=0" in err


def test_debug_env_shows_the_exception(
    data_root: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capfd: pytest.CaptureFixture
) -> None:
    """``LAYOUTMVS_DEBUG=1`` (or ``layoutmvs --debug train``): the errors are raised in the training process,
    not turned into one line (its traceback, exit code 1)."""
    bad = ["experiment=layout", f"data.root={data_root}", "data.batch_size=0", f"hydra.run.dir={tmp_path}"]
    monkeypatch.setenv(DEBUG_ENV, "1")
    capfd.readouterr()
    assert run(["experiment=nope"]) == 1
    err = capfd.readouterr().err
    assert "Traceback" in err and "MissingConfigException" in err and "experiment/nope" in err
    assert run(bad) == 1
    err = capfd.readouterr().err
    assert "Traceback" in err and "ConfigError: data.batch_size" in err
    monkeypatch.delenv(DEBUG_ENV)
    assert main(["--debug", "train", *bad]) == 1
    assert "Traceback" in capfd.readouterr().err


def test_errors_in_a_real_process(tmp_path: Path) -> None:
    """The command as a user runs it: exit code 2, one line on stderr, no traceback."""
    for args in (["experiment=nope"], ["experiment=layout", f"data.root={tmp_path / 'nowhere'}"]):
        out = _run(
            ["-m", "layoutmvs.cli.main", "train", *args, f"hydra.run.dir={tmp_path / 'run'}"],
            cwd=tmp_path,
            timeout=120,
            env=_env(HYDRA_FULL_ERROR="1"),
        )
        assert out.returncode == 2, out.stderr
        assert "Traceback" not in out.stderr and len(out.stderr.strip().splitlines()) == 1, out.stderr


def _children(pid: int) -> list[int]:
    path = Path(f"/proc/{pid}/task/{pid}/children")
    return [int(c) for c in path.read_text().split()] if path.is_file() else []


@pytest.mark.skipif(not Path("/proc/self/task").is_dir(), reason="reads the child's pid from /proc")
@pytest.mark.parametrize(
    ("sig", "code", "said"), [(signal.SIGTERM, 143, "terminated (SIGTERM)"), (signal.SIGINT, 130, "interrupted")]
)
def test_a_signal_to_layoutmvs_train_ends_its_training_process(
    sig: int, code: int, said: str, data_root: Path, tmp_path: Path
) -> None:
    """``layoutmvs train`` runs ``python -m layoutmvs.train`` in a child process: a signal sent to the command
    alone (no terminal: a new session) is passed on, the child ends, and the command exits ``128 + n``."""
    run = tmp_path / "run"
    args = ["experiment=layout", f"data.root={data_root}", "trainer.max_epochs=10000", f"hydra.run.dir={run}"]
    proc = subprocess.Popen(
        [sys.executable, "-m", "layoutmvs.cli.main", "train", *args, *SMALL, *QUIET],
        cwd=tmp_path,
        env=_env(),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
        # as a terminal starts it: a suite started in the background runs with SIGINT ignored, which the command
        # would inherit and keep ("ignored stays ignored", cli.main), and the signal would then do nothing
        preexec_fn=_default_sigint,
    )
    try:
        for _ in range(600):  # the CSV logger's folder: the fit has started
            if (run / "csv").is_dir() or proc.poll() is not None:
                break
            time.sleep(0.2)
        assert proc.poll() is None, proc.communicate()[1][-3000:]
        (child,) = _children(proc.pid)
        proc.send_signal(sig)
        _, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == code, err[-3000:]
    assert err.strip().splitlines()[-1].startswith(f"layoutmvs train: {said}"), err[-3000:]
    assert not Path(f"/proc/{child}").exists()  # ended (and reaped by the command)


# ------------------------------------------------------------------------------------- launchers, DDP


@pytest.mark.slow
def test_submitit_local_launcher_runs_two_jobs(data_root: Path, tmp_path: Path) -> None:
    """``hydra/launcher=submitit_local``: each job in its own process (the launcher Slurm clusters use)."""
    sweep = tmp_path / "sweep"
    out = _run(
        [
            "-m",
            "layoutmvs.cli.main",
            "train",
            "-m",
            "hydra/launcher=submitit_local",
            "hydra.launcher.timeout_min=10",
            "experiment=layout",
            "model.net.sequence=lstm,conv",
            "trainer.fast_dev_run=true",
            f"data.root={data_root}",
            f"hydra.sweep.dir={sweep}",
            *[o for o in SMALL if not o.startswith("model.net.sequence")],
            *QUIET,
        ],  # fmt: skip
        cwd=tmp_path,
    )
    assert out.returncode == 0, out.stderr[-3000:]
    for job, seq in ((0, "lstm"), (1, "conv")):
        config = yaml.safe_load((sweep / str(job) / ".hydra" / "config.yaml").read_text())
        assert config["model"]["net"]["sequence"] == seq
        log = (sweep / str(job) / "layout.log").read_text()
        assert "model: layoutmvs.systems.layout.LayoutSystem" in log, log
    assert len(list((sweep / ".submitit").glob("*/*_result.pkl"))) == 2  # one result per submitted job


RANK_WEIGHTS = '''
    """A test callback: each DDP rank writes a hash of its weights at the start and the end of training."""
    import hashlib
    import json
    from pathlib import Path

    import pytorch_lightning as pl


    def _digest(module):
        h = hashlib.sha256()
        for name, value in sorted(module.state_dict().items()):
            h.update(name.encode())
            h.update(value.detach().cpu().contiguous().numpy().tobytes())
        return h.hexdigest()


    class RankWeights(pl.Callback):
        def __init__(self, out):
            self.out = Path(out)
            self.start = None

        def on_train_start(self, trainer, pl_module):
            self.start = _digest(pl_module)

        def on_train_end(self, trainer, pl_module):
            record = {"start": self.start, "end": _digest(pl_module), "world_size": trainer.world_size,
                      "global_step": trainer.global_step}
            (self.out / f"rank{trainer.global_rank}.json").write_text(json.dumps(record))
'''


@pytest.mark.slow
@pytest.mark.parametrize("entry", ["layoutmvs.cli.main train", "layoutmvs.train"])
def test_ddp_cpu_two_processes_keep_the_same_weights(entry: str, data_root: Path, tmp_path: Path) -> None:
    """``trainer=ddp_cpu``: Lightning re-runs the command line in a second process (gloo); after the
    optimizer steps both ranks hold the same weights, and they changed."""
    helper = tmp_path / "helper"
    helper.mkdir()
    (helper / "rank_weights.py").write_text(textwrap.dedent(RANK_WEIGHTS))
    run = tmp_path / "run"
    run.mkdir()
    out = _run(
        [
            "-m",
            *entry.split(),
            "experiment=layout",
            "trainer=ddp_cpu",
            f"data.root={data_root}",
            "trainer.max_epochs=1",
            "trainer.limit_train_batches=2",
            "trainer.limit_val_batches=1",
            "+callbacks.rank_weights._target_=rank_weights.RankWeights",
            f"+callbacks.rank_weights.out={run}",
            f"hydra.run.dir={run}",
            *SMALL,
            *QUIET,
        ],  # fmt: skip
        cwd=tmp_path,
        env=_env(helper, OMP_NUM_THREADS="1"),
    )
    assert out.returncode == 0, out.stderr[-3000:]
    ranks = [json.loads((run / f"rank{r}.json").read_text()) for r in (0, 1)]
    assert all(r["world_size"] == 2 and r["global_step"] == 2 for r in ranks), ranks
    assert ranks[0]["start"] == ranks[1]["start"]  # rank 0's initial weights broadcast
    assert ranks[0]["end"] == ranks[1]["end"]  # the same averaged gradients on both
    assert ranks[0]["end"] != ranks[0]["start"]  # and the steps changed them
    assert (run / "checkpoints" / "last.ckpt").is_file()  # written by rank 0
