"""What the training app (:mod:`layoutmvs.train`) uses besides its entry point: the configs, the errors,
the config checks and the instantiation of callbacks and loggers (lightning-hydra-template's ``utils``).

**Configs.** They ship in the package as ``layoutmvs.conf`` (the repository's top-level ``conf/``, mapped
by ``package-dir`` in pyproject.toml) and Hydra reads them as ``pkg://layoutmvs.conf``, so an installed
wheel trains from any folder. ``layoutmvs.conf`` exists only in an installed package (a wheel, or
``pip install -e .`` of the checkout): a checkout that is merely on ``PYTHONPATH`` has no ``conf``
folder inside ``layoutmvs/``, and then uses the configs of whatever ``layoutmvs`` is installed (none:
Hydra says that ``pkg://layoutmvs.conf`` is not available). ``$LAYOUTMVS_CONF`` names an extra config
folder (``hydra.searchpath`` in ``train.yaml``): it is searched *after* the shipped configs, so it adds
configs (your own ``experiment/*.yaml``, ...) but cannot replace a shipped one of the same name.

**Errors.** A job's config and user errors end with one line on stderr, ``layoutmvs train: error: ...``,
and exit code 2 (:func:`one_line_errors`); ``LAYOUTMVS_DEBUG=1`` re-raises them (a full traceback).
"""

from __future__ import annotations

import contextlib
import math
import os
import sys
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

from omegaconf import DictConfig

from layoutmvs.errors import DEBUG_ENV, debug_enabled  # the one policy (re-exported: layoutmvs.train)

__all__ = [
    "CONF_ENV",
    "CONF_MODULE",
    "CONFIG_NAME",
    "CONFIG_PATH",
    "DEBUG_ENV",
    "PROG",
    "ConfigError",
    "check_config",
    "compose_config",
    "conf_dir",
    "debug_enabled",
    "instantiate_all",
    "metric_value",
    "hydra_message",
    "one_line_errors",
    "prepare_process",
]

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
        from layoutmvs.data.scene_folders import find_scene_folders  # no torch: a config error stays quick

        if not find_scene_folders(path):
            raise ConfigError(f"data.{key}: no scene folders (folders with a scene.json) under {str(path)!r}")


def instantiate_all(group: Any, what: str) -> list[Any]:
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
            raise ConfigError(f"{what}.{name!s}: expected a config with a _target_")
        out.append(instantiate(conf))
    return out


def floats(metrics: dict[str, Any]) -> dict[str, float]:
    """The metrics that are numbers, as floats (a trainer's ``callback_metrics`` hold tensors)."""
    out: dict[str, float] = {}
    for k, v in metrics.items():
        try:
            out[k] = float(v)
        except (TypeError, ValueError):
            continue
    return out


def metric_value(metrics: dict[str, float], name: str | None) -> float | None:
    """The value of ``optimized_metric`` that the app returns to a sweeper (``None``: none asked, or NaN)."""
    if name is None:
        return None
    if name not in metrics:
        raise ConfigError(f"optimized_metric: {name!r} is not among the metrics {sorted(metrics)}")
    value = metrics[name]
    return value if math.isfinite(value) else None


# ------------------------------------------------------------------------------------------------ errors


def hydra_message(exc: BaseException) -> str:
    """A one-line message for a config / user error that knows Hydra's and OmegaConf's errors (their messages
    span several lines; the missing config's options, the override, the cause); others as
    :func:`layoutmvs.errors.one_line`."""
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


def _user_errors() -> tuple[type[BaseException], ...]:
    """The job's errors that are the user's (a config value, a path, a command line) rather than a bug."""
    from hydra.errors import HydraException
    from omegaconf.errors import OmegaConfBaseException

    # layoutmvs.errors' bad input (ValueError, OSError, MemoryError) and Hydra's / OmegaConf's config errors;
    # a KeyError or AttributeError of our own code is a bug and keeps its traceback
    return (ConfigError, ValueError, OSError, MemoryError, HydraException, OmegaConfBaseException)


@contextlib.contextmanager
def one_line_errors(*, bugs: bool = False) -> Iterator[None]:
    """Config and user errors print ``layoutmvs train: error: <one line>`` and raise ``SystemExit(2)``
    (Hydra does not catch it: no traceback, with or without ``HYDRA_FULL_ERROR``); ``bugs``: any other
    exception prints ``layoutmvs train: internal error: ...`` and raises ``SystemExit(1)``. With
    ``LAYOUTMVS_DEBUG=1`` they are raised as they are (a traceback)."""
    try:
        yield
    except Exception as exc:
        user = isinstance(exc, _user_errors())
        try:
            debug = debug_enabled()
        except ValueError:  # a typo in $LAYOUTMVS_DEBUG (the error being printed, or another one)
            debug = False
        if debug or not (user or bugs):
            raise
        from layoutmvs.text import terminal

        if user:
            print(f"{PROG}: error: {terminal(hydra_message(exc))}", file=sys.stderr, flush=True)
            raise SystemExit(2) from None
        print(
            f"{PROG}: internal error: {type(exc).__name__}: {terminal(hydra_message(exc))} "
            f"(run with {DEBUG_ENV}=1 for the traceback, and please report it)",
            file=sys.stderr,
            flush=True,
        )
        raise SystemExit(1) from None


def prepare_process() -> None:
    """Before Hydra parses the command line: ``$LAYOUTMVS_CONF`` must be a folder; ``HYDRA_FULL_ERROR=1``
    (Hydra's documented switch), so that Hydra raises its composition errors (an unknown config or key, a
    malformed override) instead of printing them its way, and :func:`one_line_errors` prints them.

    Raises:
        ConfigError: ``$LAYOUTMVS_CONF`` is not a folder.
    """
    extra = os.environ.get(CONF_ENV)
    if extra and not Path(extra).expanduser().is_dir():
        raise ConfigError(f"${CONF_ENV}={extra!r}: not a folder (an extra config folder, e.g. with experiment/)")
    os.environ["HYDRA_FULL_ERROR"] = "1"
