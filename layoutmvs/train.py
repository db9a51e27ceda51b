"""Training: the Hydra app and the job it runs.

Entry points (the same app, configs ``conf/train.yaml`` and its groups)::

    python -m layoutmvs.train [-m] [overrides...]     # main(): a plain @hydra.main
    layoutmvs train [-m] [overrides...]               # layoutmvs.cli.train -> run()

e.g. ``experiment=layout_sp trainer.max_epochs=5``, ``debug=fdr``, ``-m model.net.sequence=lstm,conv``,
``-m sweep=ablation``, ``-m hydra/launcher=submitit_local ...``, ``trainer=ddp_cpu``, ``--cfg job``,
``--help``.

**Configs.** They ship in the package as ``layoutmvs.conf`` (the repository's top-level ``conf/``, mapped
by ``package-dir`` in pyproject.toml) and Hydra reads them as ``pkg://layoutmvs.conf``, so an installed
wheel trains from any folder. In a source checkout that is only on ``PYTHONPATH`` (no install, or an
install of another checkout), importing this module registers ``<repository>/conf`` as ``layoutmvs.conf``
(:func:`_ensure_conf_package`). ``$LAYOUTMVS_CONF`` names an extra config folder (``hydra.searchpath`` in
``train.yaml``): it is searched *after* the shipped configs, so it adds configs (your own
``experiment/*.yaml``, ``data/*.yaml``, ...) but cannot replace a shipped one of the same name.

**Why two entry functions, and no ``sys.argv`` rewriting.** :func:`main` is a plain ``@hydra.main``:
Hydra parses ``sys.argv`` itself, so ``python -m layoutmvs.train`` is complete on its own. The
``layoutmvs train`` subcommand calls :func:`run` with the arguments after ``train``; :func:`run` does what
``hydra.main`` does internally in hydra-core 1.3 (pinned ``<1.4`` in pyproject.toml) -- build Hydra's
argument parser and call ``hydra._internal.utils._run_hydra`` with the same task function
(:func:`run_job`), config module and config name -- except that it parses the list it is given instead of
``sys.argv``. So ``sys.argv`` is never swapped: it stays what the user typed (``layoutmvs train ...`` or
``python -m layoutmvs.train ...``), and that matters because Lightning's DDP launcher starts each worker
process by re-running ``sys.argv`` (plus ``hydra.run.dir=<the same folder>``); either command line re-runs
as the same app. (Swapping ``sys.argv`` for the call would need ``argv[0]`` to point at a script that
DDP can re-run, and would leave a global modified while the job runs.) Not supported: DDP inside a
``-m`` sweep on the basic launcher (each worker would re-run the whole sweep; a Lightning limitation),
use one run per command, or the submitit launcher.

**Errors.** Config and user errors (an unknown experiment or key, a bad value such as
``data.batch_size=-3``, a missing or empty ``data.root``, a run that trains no batch) end with one line on
stderr, ``layoutmvs train: error: ...``, and exit code 2, with or without ``HYDRA_FULL_ERROR=1``:
:func:`run_job` turns the job's errors into that line and ``SystemExit(2)``; :func:`run` makes Hydra
re-raise its own composition errors (``HYDRA_FULL_ERROR=1`` for the call), which the CLI wrapper prints
the same way. ``LAYOUTMVS_DEBUG=1`` re-raises instead (a full traceback).

:func:`train` is the job itself (also usable from Python with a composed config, see
:func:`compose_config`): check the config, seed everything, instantiate the data module, the model, the
callbacks (``ModelCheckpoint``: ``last.ckpt`` and the best on ``val/iou_2d``), the loggers (CSV by
default) and the trainer, fit (resuming from ``ckpt_path`` when given) and return the metrics.
"""

from __future__ import annotations

import contextlib
import importlib.util
import inspect
import logging
import math
import os
import sys
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import hydra
from omegaconf import DictConfig

from layoutmvs.errors import DEBUG_ENV, debug_enabled  # the one policy (re-exported: layoutmvs.cli.train)

__all__ = [
    "CONF_ENV",
    "CONF_MODULE",
    "CONFIG_NAME",
    "CONFIG_PATH",
    "DEBUG_ENV",
    "ConfigError",
    "compose_config",
    "conf_dir",
    "debug_enabled",
    "main",
    "one_line",
    "run",
    "run_job",
    "train",
]

log = logging.getLogger(__name__)

#: The package that holds the configs (the repository's ``conf/``).
CONF_MODULE = "layoutmvs.conf"
#: Hydra's name for it (``hydra.main(config_path=...)``).
CONFIG_PATH = f"pkg://{CONF_MODULE}"
#: The primary config.
CONFIG_NAME = "train"
#: Environment variable naming an extra config folder (searched after the shipped configs).
CONF_ENV = "LAYOUTMVS_CONF"
#: The prefix of the one-line error messages.
PROG = "layoutmvs train"


class ConfigError(ValueError):
    """A config value or a command line that cannot work; the message names the option."""


# ----------------------------------------------------------------------------------------------- configs


def _ensure_conf_package() -> None:
    """Make ``layoutmvs.conf`` importable in a source checkout that is not installed.

    An installed wheel (or an editable install of this checkout) has it through ``package-dir``. When
    ``layoutmvs`` is imported from a checkout on ``PYTHONPATH`` instead, ``<repository>/conf`` (next to the
    package) is registered as ``layoutmvs.conf``, so ``pkg://layoutmvs.conf`` means the same there.
    """
    if CONF_MODULE in sys.modules:
        return
    import layoutmvs

    if importlib.util.find_spec(CONF_MODULE) is not None:
        return
    folder = Path(layoutmvs.__file__).resolve().parent.parent / "conf"
    init = folder / "__init__.py"
    if not init.is_file():
        return  # Hydra then says that pkg://layoutmvs.conf is not available
    spec = importlib.util.spec_from_file_location(CONF_MODULE, init, submodule_search_locations=[str(folder)])
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[CONF_MODULE] = module
    spec.loader.exec_module(module)
    layoutmvs.conf = module


_ensure_conf_package()


def conf_dir() -> Path:
    """The folder of the shipped configs (``layoutmvs.conf``: ``train.yaml`` and the config groups)."""
    from importlib.resources import files

    path = Path(str(files(CONF_MODULE)))
    if not (path / f"{CONFIG_NAME}.yaml").is_file():
        raise FileNotFoundError(f"no {CONFIG_NAME}.yaml in the config package {CONF_MODULE} ({str(path)!r})")
    return path


def compose_config(overrides: Sequence[str] = (), *, return_hydra_config: bool = False) -> DictConfig:
    """Compose ``train.yaml`` with ``overrides`` (Hydra's compose API, outside of a run).

    ``paths.output_dir`` interpolates Hydra's run folder: give ``paths.output_dir=...`` (or
    ``return_hydra_config=True``) when the composed config is resolved or trained.
    """
    from hydra import compose, initialize_config_module

    with initialize_config_module(config_module=CONF_MODULE, version_base="1.3"):
        return compose(CONFIG_NAME, overrides=list(overrides), return_hydra_config=return_hydra_config)


# ------------------------------------------------------------------------------------------------ errors


def one_line(exc: BaseException) -> str:
    """A one-line message for a config / user error (Hydra's messages span several lines)."""
    from hydra.errors import ConfigCompositionException, MissingConfigException, OverrideParseException
    from omegaconf.errors import OmegaConfBaseException

    lines = [ln.strip() for ln in str(exc).splitlines()]
    lines = [ln for ln in lines if ln and not ln.startswith("See https://hydra.cc")]
    if isinstance(exc, MissingConfigException) and exc.options:
        # "In 'train': Could not find 'experiment/nope'" + "Available options in 'experiment':" + options
        head = lines[0] if lines else "missing config"
        return f"{head} (available: {', '.join(exc.options)})"
    text = " ".join(lines) or type(exc).__name__
    cause = exc.__cause__
    if isinstance(exc, ConfigCompositionException) and isinstance(cause, OmegaConfBaseException):
        first = str(cause).strip().splitlines()
        if first and first[0] not in text:
            text = f"{text} ({first[0].strip()})"
    if isinstance(exc, OverrideParseException) and exc.override and exc.override not in text:
        text = f"override {exc.override!r}: {text}"
    if isinstance(exc, KeyError) and len(exc.args) == 1 and isinstance(exc.args[0], str):
        text = exc.args[0]  # str(KeyError) quotes its message
    return text


def _fail(exc: BaseException) -> SystemExit:
    print(f"{PROG}: error: {one_line(exc)}", file=sys.stderr, flush=True)
    return SystemExit(2)


# The job's errors that are the user's (a config value, a path, a command line) rather than a bug.
def _user_errors() -> tuple[type[BaseException], ...]:
    from hydra.errors import HydraException
    from omegaconf.errors import OmegaConfBaseException

    # layoutmvs.errors' bad input (ValueError, OSError, MemoryError) and Hydra's / OmegaConf's config errors;
    # a KeyError or AttributeError of our own code is a bug and keeps its traceback
    return (ConfigError, ValueError, OSError, MemoryError, HydraException, OmegaConfBaseException)


# --------------------------------------------------------------------------------------------- the job


def _instantiate_all(group: Any, what: str) -> list[Any]:
    """Instantiate every entry of a callbacks / logger config group that has a ``_target_``."""
    from hydra.utils import instantiate

    out: list[Any] = []
    if not group:
        return out
    if not isinstance(group, DictConfig):
        raise ConfigError(f"{what}: expected a mapping of name -> config, got {type(group).__name__}")
    for name, conf in group.items():
        if conf is None:
            continue
        if not isinstance(conf, DictConfig) or "_target_" not in conf:
            raise ConfigError(f"{what}.{name}: expected a config with a _target_")
        out.append(instantiate(conf))
    return out


def check_config(cfg: DictConfig) -> None:
    """Fail early, naming the option, on data settings that cannot train (before anything is built).

    Raises:
        ConfigError: ``data.batch_size`` / ``data.num_workers`` out of range, ``data.root`` (or
            ``data.val_root`` / ``data.test_root``) not a folder, or ``data.root`` without scene folders.
    """
    data = cfg.get("data")
    if not isinstance(data, DictConfig):
        raise ConfigError("data: no data module config (conf/data/*.yaml)")
    for key, low in (("batch_size", 1), ("num_workers", 0)):
        if key in data:
            value = data.get(key)
            if isinstance(value, bool) or not isinstance(value, int) or value < low:
                raise ConfigError(f"data.{key}: must be an integer >= {low}, got {value!r}")
    for key in ("root", "val_root", "test_root"):
        value = data.get(key)
        if value is None:
            continue
        path = Path(str(value)).expanduser()
        if not path.is_dir():
            raise ConfigError(f"data.{key}: no such folder {str(path)!r}")
        from layoutmvs.data.multiview import find_scene_folders

        if not find_scene_folders(path):
            raise ConfigError(f"data.{key}: no scene folders (folders with a scene.json) under {str(path)!r}")


def train(cfg: DictConfig) -> dict[str, float]:
    """Fit a model from a composed ``train`` config (see ``conf/train.yaml``).

    Args:
        cfg: the composed config (``seed``, ``data``, ``model``, ``trainer``, ``callbacks``, ``logger``,
            ``paths.output_dir``, ``ckpt_path``, ``init_from``, ``test``).

    Returns:
        the trainer's callback metrics as floats (``train/loss_step``, ``val/iou_2d``, ...), plus
        ``epoch`` and ``global_step`` of the trainer when it stopped.

    Raises:
        ConfigError: see :func:`check_config`; ``ckpt_path`` is not a file; the fit ran no training
            batch (e.g. no training samples, ``trainer.limit_train_batches=0``, or a resumed run that had
            already reached ``trainer.max_epochs``).
    """
    import pytorch_lightning as pl
    from hydra.utils import instantiate
    from omegaconf import OmegaConf
    from pytorch_lightning.callbacks import LearningRateMonitor, ModelCheckpoint

    check_config(cfg)
    ckpt_path = cfg.get("ckpt_path")
    if ckpt_path not in (None, "last", "best") and not Path(ckpt_path).is_file():
        raise ConfigError(f"ckpt_path: no checkpoint file {str(ckpt_path)!r}")

    pl.seed_everything(int(cfg.seed), workers=True)
    log.info("data: %s", cfg.data._target_)
    datamodule = instantiate(cfg.data)
    log.info("model: %s", cfg.model._target_)
    model = instantiate(cfg.model)
    if cfg.get("init_from"):
        from layoutmvs.systems.checkpoint import load_weights

        log.info("weights from: %s", cfg.init_from)
        load_weights(model, cfg.init_from)
    loggers = _instantiate_all(cfg.get("logger"), "logger")
    callbacks = _instantiate_all(cfg.get("callbacks"), "callbacks")
    if not loggers:
        callbacks = [c for c in callbacks if not isinstance(c, LearningRateMonitor)]

    class TrainingBatches(pl.Callback):
        """Counts the training batches this process runs (a fit that runs none is an error)."""

        batches = 0

        def on_train_batch_end(self, *args: Any, **kwargs: Any) -> None:
            self.batches += 1

    counter = TrainingBatches()
    trainer = instantiate(cfg.trainer, callbacks=[*callbacks, counter], logger=loggers if loggers else False)
    for lg in trainer.loggers:
        lg.log_hyperparams(OmegaConf.to_container(cfg, resolve=True))

    # A resume file is the user's own run output; still, read it as tensors and plain data only (Lightning
    # leaves the default to torch.load, which unpickles anything before torch 2.6).
    safe = {"weights_only": True} if "weights_only" in inspect.signature(trainer.fit).parameters else {}
    trainer.fit(model=model, datamodule=datamodule, ckpt_path=ckpt_path, **safe)
    if counter.batches == 0 and not trainer.interrupted:
        samples = getattr(datamodule, "datasets", {}).get("train")
        found = f"{len(samples)} training samples" if samples is not None else "training samples"
        raise ConfigError(
            f"no training batch ran ({found} from data.root={str(cfg.data.get('root'))!r}; "
            f"trainer.limit_train_batches={cfg.trainer.get('limit_train_batches')}, "
            f"trainer.max_epochs={cfg.trainer.get('max_epochs')}, ckpt_path={ckpt_path}): check data.root, "
            "data.splits, trainer.limit_train_batches, trainer.max_epochs / max_steps and ckpt_path"
        )
    metrics = _floats(trainer.callback_metrics)

    if cfg.get("test"):
        best = next((c.best_model_path for c in trainer.checkpoint_callbacks if isinstance(c, ModelCheckpoint)), "")
        trainer.test(model=model, datamodule=datamodule, ckpt_path=best or None, **safe)
        metrics.update(_floats(trainer.callback_metrics))
    metrics["epoch"] = float(trainer.current_epoch)
    metrics["global_step"] = float(trainer.global_step)
    for c in trainer.checkpoint_callbacks:
        if isinstance(c, ModelCheckpoint) and c.best_model_path:
            log.info("best checkpoint: %s", c.best_model_path)
    return metrics


def _floats(metrics: dict[str, Any]) -> dict[str, float]:
    out: dict[str, float] = {}
    for k, v in metrics.items():
        try:
            out[k] = float(v)
        except (TypeError, ValueError):
            continue
    return out


def run_job(cfg: DictConfig) -> float | None:
    """Hydra's task function: :func:`train`, then the value of ``optimized_metric`` (for sweepers).

    Config and user errors print one line (``layoutmvs train: error: ...``) and raise ``SystemExit(2)``
    (Hydra does not catch it, so no traceback is printed, with or without ``HYDRA_FULL_ERROR``), unless
    ``LAYOUTMVS_DEBUG=1``.
    """
    try:
        metrics = train(cfg)
        name = cfg.get("optimized_metric")
        if name is None:
            return None
        if name not in metrics:
            raise ConfigError(f"optimized_metric: {name!r} is not among the metrics {sorted(metrics)}")
    except _user_errors() as exc:
        if debug_enabled():
            raise
        raise _fail(exc) from None
    value = metrics[name]
    return value if math.isfinite(value) else None


@hydra.main(version_base="1.3", config_path=CONFIG_PATH, config_name=CONFIG_NAME)
def main(cfg: DictConfig) -> float | None:
    """``python -m layoutmvs.train [-m] [overrides...]``: the Hydra app (Hydra parses ``sys.argv``)."""
    return run_job(cfg)


# ------------------------------------------------------------------------------- the CLI's entry point


@contextlib.contextmanager
def _hydra_raises() -> Iterator[None]:
    """``HYDRA_FULL_ERROR=1`` for the call: Hydra re-raises its errors instead of printing them its way."""
    saved = os.environ.get("HYDRA_FULL_ERROR")
    os.environ["HYDRA_FULL_ERROR"] = "1"
    try:
        yield
    finally:
        if saved is None:
            os.environ.pop("HYDRA_FULL_ERROR", None)
        else:
            os.environ["HYDRA_FULL_ERROR"] = saved


def run(args: Sequence[str]) -> int:
    """Run the Hydra app with Hydra's command line ``args`` (overrides, ``-m``, ``--cfg job``, ``--help``).

    The same app as :func:`main`, parsing ``args`` instead of ``sys.argv`` (see the module docstring).

    Returns:
        the exit code (0; Hydra's own code after ``--help``; 2 after a job's one-line error).

    Raises:
        ConfigError: a bad command line (Hydra's flags) or ``$LAYOUTMVS_CONF`` that is not a folder.
        hydra.errors.HydraException, omegaconf.errors.OmegaConfBaseException: the config does not
            compose (unknown config or key, a malformed override); the caller prints :func:`one_line`.
    """
    from hydra._internal.utils import _run_hydra, get_args_parser

    extra = os.environ.get(CONF_ENV)
    if extra and not Path(extra).expanduser().is_dir():
        raise ConfigError(f"${CONF_ENV}={extra!r}: not a folder (an extra config folder, e.g. with experiment/)")
    parser = get_args_parser()

    def usage_error(message: str) -> None:
        raise ConfigError(f"{message} (see layoutmvs train --help)")

    parser.error = usage_error  # type: ignore[method-assign]  # one line instead of argparse's usage + exit
    parsed = parser.parse_args(list(args))
    try:
        with _hydra_raises():
            _run_hydra(
                args=parsed,
                args_parser=parser,
                task_function=run_job,
                config_path=CONFIG_PATH,
                config_name=CONFIG_NAME,
            )
    except SystemExit as exc:  # --help, --hydra-help; a job's one-line error (SystemExit(2))
        code = exc.code
        return code if isinstance(code, int) else (0 if code is None else 1)
    return 0


if __name__ == "__main__":
    main()
