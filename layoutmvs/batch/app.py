"""The Hydra app of ``layoutmvs batch``: ``python -m layoutmvs.batch.app -m plan=... 'job=range(0,K)' launcher=...``.

A plain ``@hydra.main`` app (configs ``conf/batch/app.yaml`` and the group ``conf/batch/launcher/``, shipped
as ``pkg://layoutmvs.conf.batch``) whose task function is :func:`layoutmvs.batch.job.batch_task`: one job
per scene of the plan's ``todo`` list, launched by whichever Hydra launcher the ``launcher`` group picks
(``basic``: serial; ``joblib``; ``submitit_local``; ``submitit_slurm``). ``layoutmvs batch`` writes the
plan and runs this module as a subprocess with that command line (docs/design.md, "Batch output", says
why a subprocess). Hydra's errors are re-raised (``HYDRA_FULL_ERROR=1``) and printed as one line,
``layoutmvs batch: error: ...``, exit 2 for a config or input error, 1 for anything else.
"""

from __future__ import annotations

import os
import sys

import hydra

from layoutmvs.errors import debug_enabled
from layoutmvs.train_utils import CONF_MODULE, hydra_message

from .job import batch_task

__all__ = ["CONFIG_PATH", "main"]

CONFIG_PATH = f"pkg://{CONF_MODULE}.batch"

_app = hydra.main(version_base="1.3", config_path=CONFIG_PATH, config_name="app")(batch_task)


def main() -> int:
    """Run the app on ``sys.argv`` (Hydra's command line); returns the exit code."""
    from hydra.errors import HydraException
    from omegaconf.errors import OmegaConfBaseException

    os.environ["HYDRA_FULL_ERROR"] = "1"
    try:
        _app()
    except SystemExit as exc:
        return exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
    except (HydraException, OmegaConfBaseException, ValueError, OSError) as exc:
        if debug_enabled():
            raise
        print(f"layoutmvs batch: error: {hydra_message(exc)}", file=sys.stderr, flush=True)
        return 2
    except Exception as exc:
        if debug_enabled():
            raise
        print(
            f"layoutmvs batch: internal error: {type(exc).__name__}: {hydra_message(exc)}", file=sys.stderr, flush=True
        )
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
