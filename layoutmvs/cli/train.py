"""``layoutmvs train [-m] [overrides...]``: train a model with Hydra-composed configs (``conf/train.yaml``).

Everything after ``train`` goes to a Hydra app unchanged: overrides (``experiment=layout_sp``,
``trainer.max_epochs=5``, ``+trainer.limit_train_batches=10``), ``-m`` / ``--multirun`` sweeps
(``model.net.sequence=lstm,conv``), ``--cfg job``, ``--help`` (Hydra's, listing the config groups).

The configs are read from the repository's ``conf/`` folder (the package's parent folder holds it),
or from the folder named by the ``LAYOUTMVS_CONF`` environment variable.

:func:`train` is the job itself (also usable from Python with a composed config): seed everything,
instantiate the data module, the model, the callbacks (``ModelCheckpoint``: ``last.ckpt`` and the
best on ``val/iou_2d``), the loggers (CSV by default) and the trainer, fit (resuming from
``ckpt_path`` when given) and return the metrics.

The file also runs as a script, ``python layoutmvs/cli/train.py [overrides...]``: that is how
Lightning's DDP launcher restarts the job in its worker processes (it re-runs ``sys.argv``).
"""

from __future__ import annotations

import argparse
import inspect
import logging
import math
import os
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

__all__ = ["register", "conf_dir", "train", "run"]

log = logging.getLogger(__name__)

#: Environment variable naming another config folder (holding ``train.yaml``).
CONF_ENV = "LAYOUTMVS_CONF"

# argparse's REMAINDER drops a first argument that looks like an option (``-m``, ``--help``), so the
# subcommand parser takes no options at all: a NUL prefix character can never start a command-line
# argument, and every argument, dashed or not, is passed to Hydra as it is.
_NO_OPTIONS = "\0"


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``train`` subcommand."""
    p = sub.add_parser(
        "train",
        help="train a model (Hydra app: layoutmvs train [-m] [overrides...]; Hydra's help: layoutmvs train --help)",
        description="Train with Hydra configs from conf/ (or $LAYOUTMVS_CONF). All arguments go to Hydra.",
        prefix_chars=_NO_OPTIONS,
        add_help=False,
    )
    p.add_argument("overrides", nargs=argparse.REMAINDER, help="Hydra overrides and flags")
    p.set_defaults(func=_run_args)


def _run_args(args: argparse.Namespace) -> int:
    return run(args.overrides)


def conf_dir() -> Path:
    """The config folder: ``$LAYOUTMVS_CONF``, else ``<repository>/conf`` next to the ``layoutmvs`` package.

    Raises:
        FileNotFoundError: the folder has no ``train.yaml``.
    """
    env = os.environ.get(CONF_ENV)
    if env:
        path = Path(env).expanduser()
        where = f"${CONF_ENV}={env!r}"
    else:
        import layoutmvs

        path = Path(layoutmvs.__file__).resolve().parent.parent / "conf"
        where = "the repository (next to the layoutmvs package)"
    if not (path / "train.yaml").is_file():
        raise FileNotFoundError(
            f"no train.yaml in the config folder {str(path)!r} from {where}; "
            f"point ${CONF_ENV} at the repository's conf/ folder"
        )
    return path.resolve()


def _instantiate_all(group: Any, what: str) -> list[Any]:
    """Instantiate every entry of a callbacks / logger config group that has a ``_target_``."""
    from hydra.utils import instantiate
    from omegaconf import DictConfig

    out: list[Any] = []
    if not group:
        return out
    if not isinstance(group, DictConfig):
        raise ValueError(f"{what}: expected a mapping of name -> config, got {type(group).__name__}")
    for name, conf in group.items():
        if conf is None:
            continue
        if not isinstance(conf, DictConfig) or "_target_" not in conf:
            raise ValueError(f"{what}.{name}: expected a config with a _target_")
        out.append(instantiate(conf))
    return out


def train(cfg: Any) -> dict[str, float]:
    """Fit a model from a composed ``train`` config (see ``conf/train.yaml``).

    Args:
        cfg: the composed config (``seed``, ``data``, ``model``, ``trainer``, ``callbacks``, ``logger``,
            ``paths.output_dir``, ``ckpt_path``, ``test``).

    Returns:
        the trainer's callback metrics as floats (``train/loss_step``, ``val/iou_2d``, ...), plus
        ``epoch`` and ``global_step`` of the trainer when it stopped.
    """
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
    loggers = _instantiate_all(cfg.get("logger"), "logger")
    callbacks = _instantiate_all(cfg.get("callbacks"), "callbacks")
    if not loggers:
        callbacks = [c for c in callbacks if not isinstance(c, LearningRateMonitor)]
    trainer = instantiate(cfg.trainer, callbacks=callbacks, logger=loggers if loggers else False)
    for lg in trainer.loggers:
        lg.log_hyperparams(OmegaConf.to_container(cfg, resolve=True))

    ckpt_path = cfg.get("ckpt_path")
    if ckpt_path not in (None, "last", "best") and not Path(ckpt_path).is_file():
        raise FileNotFoundError(f"ckpt_path: no checkpoint file {str(ckpt_path)!r}")
    # A resume file is the user's own run output; still, read it as tensors and plain data only (Lightning
    # leaves the default to torch.load, which unpickles anything before torch 2.6).
    safe = {"weights_only": True} if "weights_only" in inspect.signature(trainer.fit).parameters else {}
    trainer.fit(model=model, datamodule=datamodule, ckpt_path=ckpt_path, **safe)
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


def _hydra_app(config_path: Path) -> Any:
    """The Hydra app (built at call time, so ``$LAYOUTMVS_CONF`` is read when the command runs)."""
    import hydra
    from omegaconf import DictConfig

    @hydra.main(version_base="1.3", config_path=str(config_path), config_name="train")
    def _app(cfg: DictConfig) -> float | None:
        metrics = train(cfg)
        name = cfg.get("optimized_metric")
        if name is None:
            return None
        if name not in metrics:
            raise KeyError(f"optimized_metric: {name!r} is not among the metrics {sorted(metrics)}")
        value = metrics[name]
        return value if math.isfinite(value) else None

    return _app


def run(overrides: Sequence[str]) -> int:
    """Run the Hydra app with ``overrides`` (Hydra's own command line); returns the exit code.

    ``sys.argv`` is set to ``[<this file>, *overrides]`` for the call (Hydra parses it, and Lightning's DDP
    launcher re-runs it in its worker processes) and restored afterwards.
    """
    app = _hydra_app(conf_dir())
    saved = sys.argv
    sys.argv = [str(Path(__file__).resolve()), *overrides]
    try:
        app()
    except SystemExit as exc:  # Hydra exits on errors (after printing them) and after --help
        code = exc.code
        return code if isinstance(code, int) else (0 if code is None else 1)
    finally:
        sys.argv = saved
    return 0


if __name__ == "__main__":
    raise SystemExit(run(sys.argv[1:]))
