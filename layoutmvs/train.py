"""Training: the Hydra app (lightning-hydra-template's ``train.py``).

Entry points (the same app, configs ``conf/train.yaml`` and its groups)::

    python -m layoutmvs.train [-m] [overrides...]     # main(): a plain @hydra.main
    layoutmvs train [-m] [overrides...]               # layoutmvs.cli.train: runs the line above

e.g. ``experiment=layout_sp trainer.max_epochs=5``, ``debug=fdr``, ``-m model.net.sequence=lstm,conv``,
``-m sweep=ablation``, ``-m hydra/launcher=submitit_local ...``, ``trainer=ddp_cpu``, ``--cfg job``,
``--help``.

``layoutmvs train ARGS`` starts ``python -m layoutmvs.train ARGS`` (the same interpreter, the arguments
unchanged) and returns its exit code, so Hydra parses ``sys.argv`` of its own process and Lightning's DDP
launcher re-runs that command line for each worker (plus ``hydra.run.dir=<the same folder>``). Not
supported: DDP inside a ``-m`` sweep on the basic launcher (each worker would re-run the whole sweep; a
Lightning limitation): use one run per command, or the submitit launcher.

**Errors** (:mod:`layoutmvs.errors`' policy). Config and user errors -- Hydra's (an unknown experiment or
key, a malformed override) and the job's (a bad value such as ``data.batch_size=-3``, a missing or empty
``data.root``, a missing ``ckpt_path``, a run that trains no batch, ``$LAYOUTMVS_CONF`` that is not a
folder) -- end with one line on stderr, ``layoutmvs train: error: ...``, and exit code 2; a bug with one
line ``layoutmvs train: internal error: ...`` and exit code 1. ``LAYOUTMVS_DEBUG=1`` (or ``layoutmvs --debug
train``) shows the traceback instead. The process sets ``HYDRA_FULL_ERROR=1`` (Hydra's documented switch)
so that Hydra raises its errors rather than printing them its way. A bad flag of Hydra's (``--cfg
bogus``) is argparse's message (usage and error), exit code 2.

:func:`train` is the job itself (also usable from Python with a composed config, see
:func:`compose_config`): check the config, seed everything, instantiate the data module, the model, the
callbacks (``ModelCheckpoint``: ``last.ckpt`` and the best on ``val/iou_2d``), the loggers (CSV by
default) and the trainer, fit (resuming from ``ckpt_path`` when given) and return the metrics. The
helpers (configs, errors, checks) are in :mod:`layoutmvs.train_utils`.
"""

from __future__ import annotations

import inspect
import logging
from pathlib import Path
from typing import Any

import hydra
from omegaconf import DictConfig

from layoutmvs.train_utils import (
    CONF_ENV,
    CONF_MODULE,
    CONFIG_NAME,
    CONFIG_PATH,
    DEBUG_ENV,
    PROG,
    ConfigError,
    check_config,
    compose_config,
    conf_dir,
    debug_enabled,
    floats,
    hydra_message,
    instantiate_all,
    metric_value,
    one_line_errors,
    prepare_process,
)

__all__ = [
    "CONF_ENV", "CONF_MODULE", "CONFIG_NAME", "CONFIG_PATH", "DEBUG_ENV", "PROG", "ConfigError", "check_config",
    "compose_config", "conf_dir", "debug_enabled", "main", "hydra_message", "run_job", "train",
]  # fmt: skip

log = logging.getLogger("layoutmvs.train")  # also when it runs as __main__


def train(cfg: DictConfig) -> dict[str, float]:
    """Fit a model from a composed ``train`` config (see ``conf/train.yaml``).

    Returns:
        the trainer's callback metrics as floats (``train/loss_step``, ``val/iou_2d``, ...), plus
        ``epoch`` and ``global_step`` of the trainer when it stopped.

    Raises:
        ConfigError: see :func:`check_config`; ``ckpt_path`` is not a file; the fit ran no training
            batch (e.g. no training samples, ``trainer.limit_train_batches=0``, or a resumed run that had
            already reached ``trainer.max_epochs``).
    """
    check_config(cfg)
    ckpt_path = cfg.get("ckpt_path")
    if ckpt_path not in (None, "last", "best") and not Path(ckpt_path).is_file():
        raise ConfigError(f"ckpt_path: no checkpoint file {str(ckpt_path)!r}")

    # Lightning (seconds to import) only once the config has passed its checks: a config error is quick
    import pytorch_lightning as pl
    from hydra.utils import instantiate
    from omegaconf import OmegaConf
    from pytorch_lightning.callbacks import LearningRateMonitor, ModelCheckpoint

    pl.seed_everything(int(cfg.seed), workers=True)
    log.info("data: %s", cfg.data._target_)
    datamodule = instantiate(cfg.data)
    log.info("model: %s", cfg.model._target_)
    model = instantiate(cfg.model)
    if cfg.get("init_from"):
        from layoutmvs.systems.checkpoint import load_weights

        log.info("weights from: %s", cfg.init_from)
        load_weights(model, cfg.init_from)
    loggers = instantiate_all(cfg.get("logger"), "logger")
    callbacks = instantiate_all(cfg.get("callbacks"), "callbacks")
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
            "data.split.fractions, trainer.limit_train_batches, trainer.max_epochs / max_steps and ckpt_path"
        )
    metrics = floats(trainer.callback_metrics)

    if cfg.get("test"):
        best = next((c.best_model_path for c in trainer.checkpoint_callbacks if isinstance(c, ModelCheckpoint)), "")
        trainer.test(model=model, datamodule=datamodule, ckpt_path=best or None, **safe)
        metrics.update(floats(trainer.callback_metrics))
    metrics["epoch"] = float(trainer.current_epoch)
    metrics["global_step"] = float(trainer.global_step)
    for c in trainer.checkpoint_callbacks:
        if isinstance(c, ModelCheckpoint) and c.best_model_path:
            log.info("best checkpoint: %s", c.best_model_path)
    return metrics


def run_job(cfg: DictConfig) -> float | None:
    """Hydra's task function: :func:`train`, then the value of ``optimized_metric`` (for sweepers).

    Config and user errors print one line and raise ``SystemExit(2)`` (unless ``LAYOUTMVS_DEBUG=1``).
    """
    with one_line_errors():
        return metric_value(train(cfg), cfg.get("optimized_metric"))


@hydra.main(version_base="1.3", config_path=CONFIG_PATH, config_name=CONFIG_NAME)
def main(cfg: DictConfig) -> float | None:
    """``python -m layoutmvs.train [-m] [overrides...]``: the Hydra app (Hydra parses ``sys.argv``)."""
    return run_job(cfg)


if __name__ == "__main__":
    with one_line_errors(bugs=True):
        prepare_process()
        main()
