"""``layoutmvs train [-m] [overrides...]``: runs the training app, ``python -m layoutmvs.train``.

Everything after ``train`` is Hydra's command line, passed on unchanged to a child process
``<this interpreter> -m layoutmvs.train ...`` (:func:`run`), whose exit code is the command's: overrides
(``experiment=layout_sp``, ``trainer.max_epochs=5``, ``debug=fdr``), ``-m`` / ``--multirun`` sweeps
(``model.net.sequence=lstm,conv``, ``sweep=ablation``, ``hydra/launcher=submitit_local``), ``--cfg job``,
``--help`` (Hydra's, listing the config groups). Hydra then parses the ``sys.argv`` of its own process,
and Lightning's DDP launcher re-runs that command line for each worker. The errors are the app's
(:mod:`layoutmvs.train`): Hydra's own messages, or one line ``layoutmvs train: error: ...`` and exit 2.

Signals: Ctrl-C / Ctrl-\\ at a terminal reach the child too (the same process group); any other
terminating signal (SIGTERM, SIGHUP, SIGUSR1, SIGUSR2, or a SIGINT / SIGQUIT sent to this process alone)
is passed on to it. The command waits for the child to end (:data:`STOP_GRACE_S`, then SIGKILL) and exits
``128 + the signal's number``, as every ``layoutmvs`` command does.
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
from collections.abc import Sequence

from layoutmvs.errors import DEBUG_ENV

__all__ = ["STOP_GRACE_S", "register", "run"]

#: Seconds a signalled child has to end (Lightning stops after the current batch) before it is killed.
STOP_GRACE_S = 30.0


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add the ``train`` subcommand: no options of its own (``pass_through``: ``cli.main`` hands it every
    argument after ``train``, dashed or not, as ``args.passed``)."""
    p = sub.add_parser(
        "train",
        help="train a model (Hydra app: layoutmvs train [-m] [overrides...]; Hydra's help: layoutmvs train --help)",
        description="Train with the Hydra configs shipped as layoutmvs.conf. All arguments go to Hydra.",
        add_help=False,
    )
    p.set_defaults(func=_run_args, pass_through=True)


def _run_args(args: argparse.Namespace) -> int:
    passed = list(args.passed)
    if "" in passed:
        raise ValueError("overrides: empty value ''")
    return run(passed, debug=bool(args.debug))


def run(args: Sequence[str], *, debug: bool = False) -> int:
    """Run ``python -m layoutmvs.train *args`` with this interpreter and return its exit code
    (``128 + n`` if signal ``n`` ended it). ``debug``: ``LAYOUTMVS_DEBUG=1`` for it (tracebacks).

    A ``KeyboardInterrupt`` or the CLI's ``Terminated`` while it runs is passed on to the child (see the
    module docstring), which has :data:`STOP_GRACE_S` to end; then it is raised again.
    """
    env = {**os.environ, DEBUG_ENV: "1"} if debug else None
    proc = subprocess.Popen([sys.executable, "-m", "layoutmvs.train", *args], env=env)
    try:
        code = proc.wait()
    except BaseException as exc:
        default = signal.SIGINT if isinstance(exc, KeyboardInterrupt) else signal.SIGTERM
        _stop(proc, int(getattr(exc, "signum", default)))
        raise
    return 128 - code if code < 0 else code


def _stop(proc: subprocess.Popen[bytes], signum: int) -> None:
    """Pass ``signum`` on (unless the terminal already sent it to the child), wait, kill at the end."""
    try:
        for attempt in range(2):
            if attempt or not _sent_by_the_terminal(signum):
                proc.send_signal(signum)
            try:
                proc.wait(timeout=STOP_GRACE_S)
                return
            except subprocess.TimeoutExpired:
                continue
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def _sent_by_the_terminal(signum: int) -> bool:
    """Whether ``signum`` is a terminal's key (Ctrl-C, Ctrl-\\) and this process group is in the terminal's
    foreground: the terminal then signalled the child as well (one signal each, not two for the child)."""
    if signum not in (signal.SIGINT, getattr(signal, "SIGQUIT", signal.SIGINT)):
        return False
    try:
        fd = os.open("/dev/tty", os.O_RDONLY | os.O_NOCTTY)
    except OSError:  # no controlling terminal
        return False
    try:
        return os.tcgetpgrp(fd) == os.getpgrp()
    except OSError:
        return False
    finally:
        os.close(fd)
