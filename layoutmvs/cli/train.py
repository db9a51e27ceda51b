"""``layoutmvs train [-m] [overrides...]``: the CLI side of the training app in :mod:`layoutmvs.train`.

Everything after ``train`` is Hydra's command line, passed on unchanged to :func:`layoutmvs.train.run`
(the same app as ``python -m layoutmvs.train``, parsing the given list instead of ``sys.argv``, so that
``sys.argv`` stays the ``layoutmvs train ...`` that Lightning's DDP workers re-run): overrides
(``experiment=layout_sp``, ``trainer.max_epochs=5``, ``debug=fdr``), ``-m`` / ``--multirun`` sweeps
(``model.net.sequence=lstm,conv``, ``sweep=ablation``, ``hydra/launcher=submitit_local``), ``--cfg job``,
``--help`` (Hydra's, listing the config groups).

Config errors -- Hydra's (an unknown experiment or key, a malformed override) and the job's (a bad value,
a missing or empty ``data.root``, a run that trains no batch) -- print one line on stderr and return 2;
``LAYOUTMVS_DEBUG=1`` re-raises them with their traceback.
"""

from __future__ import annotations

import argparse
import sys

__all__ = ["register"]

# argparse's REMAINDER drops a first argument that looks like an option (``-m``, ``--help``), so the
# subcommand parser takes no options at all: a NUL prefix character can never start a command-line
# argument, and every argument, dashed or not, is passed to Hydra as it is.
_NO_OPTIONS = "\0"


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add the ``train`` subcommand."""
    p = sub.add_parser(
        "train",
        help="train a model (Hydra app: layoutmvs train [-m] [overrides...]; Hydra's help: layoutmvs train --help)",
        description="Train with the Hydra configs shipped as layoutmvs.conf. All arguments go to Hydra.",
        prefix_chars=_NO_OPTIONS,
        add_help=False,
    )
    p.add_argument("overrides", nargs=argparse.REMAINDER, help="Hydra overrides and flags")
    p.set_defaults(func=_run_args)


def _run_args(args: argparse.Namespace) -> int:
    from hydra.errors import HydraException
    from omegaconf.errors import OmegaConfBaseException

    from layoutmvs.train import PROG, ConfigError, debug_enabled, one_line, run

    try:
        return run(args.overrides)
    except (ConfigError, HydraException, OmegaConfBaseException) as exc:
        if debug_enabled():
            raise
        print(f"{PROG}: error: {one_line(exc)}", file=sys.stderr)
        return 2
