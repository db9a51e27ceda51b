"""The ``layoutmvs`` command: one entry point, one subcommand per job.

Each subcommand lives in its own module under :mod:`layoutmvs.cli` and exposes
``register(subparsers)``, which adds its parser and sets ``func`` (called with
the parsed namespace, returning an exit code).

**Exit codes** (the same for every subcommand; README "Safety"):

=====  =====================================================================================
0      success
1      an internal error (a bug): one line; ``--debug`` or ``LAYOUTMVS_DEBUG=1`` shows the traceback
2      bad input (a file, a folder, an option, a checkpoint, a config): one line naming it
3      partial result: some panoramas could not be reconstructed (``summary.json`` lists them)
130    interrupted (SIGINT, Ctrl-C); staging folders are removed, nothing half-written is left
141    standard output was closed (e.g. ``| head -1``)
143    terminated (SIGTERM); staging folders are removed
=====  =====================================================================================
"""

from __future__ import annotations

import argparse
import importlib
import os
import signal
import sys
import traceback

__all__ = ["main", "build_parser", "EXIT_OK", "EXIT_BUG", "EXIT_INPUT", "EXIT_PARTIAL"]

EXIT_OK, EXIT_BUG, EXIT_INPUT, EXIT_PARTIAL = 0, 1, 2, 3
EXIT_SIGINT, EXIT_PIPE, EXIT_SIGTERM = 130, 141, 143

# Modules that provide subcommands, in the order they appear in --help.
_SUBCOMMAND_MODULES = [
    "layoutmvs.cli.bench",
    "layoutmvs.cli.generate",
    "layoutmvs.cli.importer",
    "layoutmvs.cli.train",
    "layoutmvs.cli.ablation",
    "layoutmvs.cli.evaluate_layout",
    "layoutmvs.cli.adapt",
    "layoutmvs.cli.reconstruct",
    "layoutmvs.cli.fuse",
    "layoutmvs.cli.evaluate",
    "layoutmvs.cli.report",
    "layoutmvs.cli.demo",
    "layoutmvs.cli.checkpoint",
]


class Terminated(BaseException):
    """Raised in the main thread by the SIGTERM handler (unwinds like Ctrl-C, so staging folders go)."""


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="layoutmvs",
        description="Metric 3D room layouts from several calibrated 360-degree panoramas (MVLayoutNet).",
    )
    parser.add_argument("--debug", action="store_true", help="show the traceback of an error (also: LAYOUTMVS_DEBUG=1)")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for name in _SUBCOMMAND_MODULES:
        importlib.import_module(name).register(sub)
    return parser


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split()) or type(exc).__name__
    if isinstance(exc, KeyError) and text.startswith(("'", '"')) and text.endswith(("'", '"')):
        text = text[1:-1]
    return text


def _input_error(exc: BaseException) -> bool:
    """Errors a user's input causes (exit 2); everything else is a bug (exit 1)."""
    from layoutmvs.data.outdir import OutputFolderError

    if isinstance(exc, OutputFolderError | ValueError | FileNotFoundError | FileExistsError | KeyError):
        return True
    if isinstance(exc, OSError):  # permissions, a full disk, a path that is a folder...
        return True
    if isinstance(exc, MemoryError):
        return True
    return False


def _on_sigterm(signum: int, frame: object) -> None:
    raise Terminated()


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    debug = os.environ.get("LAYOUTMVS_DEBUG", "") not in ("", "0") or "--debug" in argv[:1]
    command = "layoutmvs"
    previous = None
    try:
        try:
            previous = signal.signal(signal.SIGTERM, _on_sigterm)
        except ValueError:  # not the main thread (e.g. called from a test runner's worker thread)
            previous = None
        parser = build_parser()
        args = parser.parse_args(argv)
        debug = debug or bool(args.debug)
        command = f"layoutmvs {args.command}"
        code = int(args.func(args) or 0)
        sys.stdout.flush()
        return code
    except KeyboardInterrupt:
        print(f"{command}: interrupted; nothing half-written was left", file=sys.stderr)
        return EXIT_SIGINT
    except Terminated:
        print(f"{command}: terminated; nothing half-written was left", file=sys.stderr)
        return EXIT_SIGTERM
    except BrokenPipeError:
        try:  # Python would complain again when it flushes stdout at exit
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, sys.stdout.fileno())
        except (OSError, ValueError):
            pass
        return EXIT_PIPE
    except SystemExit:
        raise
    except Exception as exc:
        if debug:
            traceback.print_exc()
        if _input_error(exc):
            print(f"{command}: error: {_one_line(exc)}", file=sys.stderr)
            return EXIT_INPUT
        print(
            f"{command}: internal error: {type(exc).__name__}: {_one_line(exc)} "
            "(run with --debug for the traceback, and please report it)",
            file=sys.stderr,
        )
        return EXIT_BUG
    finally:
        if previous is not None:
            try:
                signal.signal(signal.SIGTERM, previous)
            except (ValueError, TypeError):
                pass


if __name__ == "__main__":
    raise SystemExit(main())
