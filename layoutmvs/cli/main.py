"""The ``layoutmvs`` command: one entry point, one subcommand per job.

Each subcommand lives in its own module under :mod:`layoutmvs.cli` and exposes
``register(subparsers)``, which adds its parser and sets ``func`` (called with
the parsed namespace, returning an exit code).

**Exit codes** (the same for every subcommand; README "Safety"):

=====  =====================================================================================
0      success
1      an internal error (a bug, also a ``KeyError`` / ``AttributeError`` of our own code): one line;
       ``--debug`` or ``LAYOUTMVS_DEBUG=1`` shows the traceback (:mod:`layoutmvs.errors`: the one policy)
2      bad input (a file, a folder, an option, a checkpoint, a config): one line naming it
3      partial result: some panoramas could not be reconstructed (``summary.json`` lists them)
129    hung up (SIGHUP); like SIGTERM
130    interrupted (SIGINT, Ctrl-C); staging folders are removed, nothing half-written is left
131    quit (SIGQUIT, Ctrl-\\); like SIGTERM (no core dump)
138    SIGUSR1; like SIGTERM
140    SIGUSR2; like SIGTERM
141    the reader of standard output has gone (a broken pipe, e.g. ``| head -1``); every command prints
       its report only after its files are complete
143    terminated (SIGTERM): one line on stderr; staging folders are removed, nothing half-written is left
=====  =====================================================================================

A signal that ends a run gives ``128 + its number`` (the numbers above are Linux's; SIGUSR1 and
SIGUSR2 are 30 / 31 on macOS, hence 158 / 159 there). A signal that is ignored when the command starts
(``nohup`` ignores SIGHUP; a shell without job control starts background jobs with SIGINT and SIGQUIT
ignored) stays ignored. A **closed** standard output (``>&-``) is not
an error: the command runs, its files are written, what it would print is dropped, and it exits as
usual (0); a closed standard error likewise. A run killed with SIGKILL cannot clean up: the next run
of the same output removes the staging folder it left (``io.outdir.remove_stale_staging``).

Every option or argument that is given as an empty string (``--out ""``) is refused (exit 2) with
one line naming it (``--out: empty path``), before the command starts.
"""

from __future__ import annotations

import argparse
import importlib
import os
import re
import signal
import sys
import threading
import traceback
from collections.abc import Callable, Iterator
from typing import TYPE_CHECKING, Any, NoReturn

if TYPE_CHECKING:
    from types import FrameType

    _Handler = Callable[[int, FrameType | None], Any] | int | signal.Handlers | None  # what signal.signal takes

__all__ = ["main", "build_parser", "EXIT_OK", "EXIT_BUG", "EXIT_INPUT", "EXIT_PARTIAL"]

from layoutmvs.errors import (  # the one error policy (exit codes, bad input or bug, the debug switch)
    EXIT_BUG,
    EXIT_INPUT,
    EXIT_OK,
    EXIT_PARTIAL,
    EXIT_PIPE,
    EXIT_SIGINT,
    debug_enabled,
    is_input_error,
    one_line,
)
from layoutmvs.text import TerminalStream, terminal  # nothing from a file reaches the terminal raw

#: Signals that end a run like SIGTERM (one line, staging folders removed), exit ``128 + number``.
TERMINATING_SIGNALS = tuple(
    getattr(signal, name) for name in ("SIGTERM", "SIGHUP", "SIGQUIT", "SIGUSR1", "SIGUSR2") if hasattr(signal, name)
)

# Modules that provide subcommands, in the order they appear in --help.
_SUBCOMMAND_MODULES = [
    "layoutmvs.cli.bench",
    "layoutmvs.cli.generate",
    "layoutmvs.cli.importer",
    "layoutmvs.cli.register",
    "layoutmvs.cli.train",
    "layoutmvs.cli.ablation",
    "layoutmvs.cli.evaluate_layout",
    "layoutmvs.cli.adapt",
    "layoutmvs.cli.reconstruct",
    "layoutmvs.cli.batch",
    "layoutmvs.cli.fuse",
    "layoutmvs.cli.export",
    "layoutmvs.cli.evaluate",
    "layoutmvs.cli.report",
    "layoutmvs.cli.view",
    "layoutmvs.cli.tour",
    "layoutmvs.cli.demo",
    "layoutmvs.cli.checkpoint",
]


class Terminated(BaseException):
    """Raised in the main thread by the handler of a terminating signal (SIGTERM, SIGHUP, SIGQUIT, SIGUSR1,
    SIGUSR2); unwinds like Ctrl-C, so staging folders go. ``signum`` is the signal."""

    def __init__(self, signum: int = signal.SIGTERM) -> None:
        super().__init__(signum)
        self.signum = int(signum)


class _Parser(argparse.ArgumentParser):
    """An argument parser whose errors are one line (``<prog>: error: <message> (see <prog> --help)``, exit 2),
    not argparse's usage block; every subcommand's parser is one too (``add_subparsers`` takes the class)."""

    def error(self, message: str) -> NoReturn:
        import difflib

        m = re.search(r"invalid choice: '([^']*)'", message)
        subs = self._subparsers._group_actions if self._subparsers is not None else []
        names = [c for a in subs if isinstance(a, argparse._SubParsersAction) for c in a.choices]
        close = difflib.get_close_matches(m.group(1), names, n=1, cutoff=0.6) if m else []
        if close:
            message += f"; did you mean {close[0]}?"
        self.exit(2, f"{self.prog}: error: {terminal(message)} (see {self.prog} --help)\n")


def _parser_chain(parser: argparse.ArgumentParser, args: argparse.Namespace) -> list[argparse.ArgumentParser]:
    """The parsers from ``parser`` down to the (sub)command ``args`` chose."""
    chain = [parser]
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            chosen = getattr(args, action.dest, None)
            if isinstance(chosen, str) and chosen in action.choices:
                return chain + _parser_chain(action.choices[chosen], args)
    return chain


def _parse(parser: argparse.ArgumentParser, argv: list[str] | None) -> argparse.Namespace:
    """``parser.parse_args``, but an unknown option is named by the subcommand it was given to, with the
    closest option that subcommand has (``--overwirte``: did you mean ``--overwrite``?)."""
    import difflib

    argv = sys.argv[1:] if argv is None else argv
    args, extras = parser.parse_known_args(argv)
    sub = _parser_chain(parser, args)[-1]
    if getattr(args, "pass_through", False):  # train: every argument after the subcommand is its child's
        at = argv.index(args.command)
        args.passed = argv[at + 1 :]
        _, extras = parser.parse_known_args(argv[: at + 1])  # what is left is an unknown option before it
        sub = parser
    if extras:
        known = [o for a in sub._actions for o in a.option_strings]
        close = difflib.get_close_matches(extras[0], known, n=1) if extras[0].startswith("-") else []
        hint = f"; did you mean {close[0]}?" if close else ""
        hints = getattr(sub, "unknown_option_hints", {})  # e.g. tour: --overwrite (a tour resumes in place)
        hint += "".join(f"; {hints[e]}" for e in dict.fromkeys(extras) if e in hints)
        sub.error(f"unrecognized arguments: {' '.join(extras)}{hint}")
    return args


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="layoutmvs",
        description="Metric 3D room layouts from several calibrated 360-degree panoramas (MVLayoutNet).",
    )
    parser.add_argument("--debug", action="store_true", help="show the traceback of an error (also: LAYOUTMVS_DEBUG=1)")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for name in _SUBCOMMAND_MODULES:
        importlib.import_module(name).register(sub)
    return parser


class _SignalState:
    """What the handler of the terminating signals knows during one :func:`main` call.

    ``armed`` while the subcommand runs: the handler raises :class:`Terminated` then (unless one is
    already unwinding: the clean-up must finish), else it only records the signal, which :func:`main`
    acts on once the subcommand returns. C code may lose an exception raised by a handler (numpy's
    ``Generator.choice(p=...)`` does), so the signal is sent again every second until :func:`main` is done.
    """

    def __init__(self) -> None:
        self.signum: int | None = None
        self.armed = False
        self.done = threading.Event()
        self.sender: threading.Thread | None = None

    def stop(self) -> None:
        """No more signals sent (joined: one it sent has reached the handler before the handler goes)."""
        self.done.set()
        if self.sender is not None:
            self.sender.join(timeout=5.0)


_SIGNALS = _SignalState()


def _send_again(signum: int, done: threading.Event) -> None:
    while not done.wait(1.0):
        try:
            os.kill(os.getpid(), signum)
        except OSError:
            return


def _on_signal(signum: int, frame: object) -> None:
    state = _SIGNALS
    if state.signum is None:
        state.signum = int(signum)
        state.sender = threading.Thread(target=_send_again, args=(state.signum, state.done), daemon=True)
        state.sender.start()
    code = getattr(frame, "f_code", None)
    if code is not None and str(code.co_filename).startswith("<frozen importlib"):
        return  # never raise inside the import machinery (its weakref callbacks print, not propagate, an
        # exception: a traceback on stderr); the sender thread sends the signal again within a second
    if state.armed and not isinstance(sys.exc_info()[1], Terminated):
        raise Terminated(state.signum)


def _signal_name(signum: int) -> str:
    try:
        return signal.Signals(signum).name
    except ValueError:
        return f"signal {signum}"


_PATH_DEST = re.compile(r"(^|_)(out|dir|dirs|ckpt|checkpoint|config|path|file|layouts|update|json|old|new|bench)$")
_PATH_METAVAR = re.compile(r"DIR|FILE|CKPT|PATH|OUT|OLD|NEW|BASE|\.(md|json|yaml|safetensors)")


def _option_names(parser: argparse.ArgumentParser, args: argparse.Namespace) -> Iterator[tuple[str, bool, object]]:
    """``(name, is_path, value)`` of every option and argument of the chosen (sub)command."""
    actions = [a for p in _parser_chain(parser, args) for a in p._actions]
    for action in actions:
        if isinstance(action, argparse._SubParsersAction):
            continue
        if action.dest in (argparse.SUPPRESS, "help") or not hasattr(args, action.dest):
            continue
        if action.option_strings:
            name = max(action.option_strings, key=len)
        else:
            name = action.metavar if isinstance(action.metavar, str) else action.dest.upper()
        metavar = " ".join(action.metavar) if isinstance(action.metavar, tuple) else str(action.metavar or "")
        is_path = action.type is None and bool(_PATH_DEST.search(action.dest) or _PATH_METAVAR.search(metavar))
        yield name, is_path, getattr(args, action.dest)


def _refuse_empty(parser: argparse.ArgumentParser, args: argparse.Namespace) -> None:
    """An option or argument given as ``""`` is refused, naming it (a path ``""`` would mean the current
    folder, and other values have no empty meaning)."""
    for name, is_path, value in _option_names(parser, args):
        values = value if isinstance(value, list | tuple) else [value]
        if any(isinstance(v, str) and v == "" for v in values):
            raise ValueError(f"{name}: empty {'path' if is_path else 'value'} ''")


def _standard_streams() -> list[tuple[str, object]]:
    """Give a closed stdin / stdout / stderr (``>&-``) ``/dev/null``, so that no file this run opens becomes
    fd 1 and printing is a no-op; returns what to restore."""
    for fd in (0, 1, 2):
        try:
            os.fstat(fd)
        except OSError:
            try:
                new = os.open(os.devnull, os.O_RDWR)
                if new != fd:
                    os.dup2(new, fd)
                    os.close(new)
            except OSError:
                pass
    saved: list[tuple[str, object]] = []
    for name in ("stdout", "stderr"):
        if getattr(sys, name) is None:
            saved.append((name, None))
            setattr(sys, name, open(os.devnull, "w", encoding="utf-8"))  # noqa: SIM115 (closed on restore)
    return saved


def _install_handlers() -> dict[int, _Handler]:
    previous: dict[int, _Handler] = {}
    for sig in TERMINATING_SIGNALS:
        try:
            if signal.getsignal(sig) != signal.SIG_IGN:  # ignored stays ignored (nohup, background jobs)
                previous[sig] = signal.signal(sig, _on_signal)
        except ValueError:  # not the main thread (e.g. called from a test runner's worker thread)
            break
    return previous


def _terminated(command: str, signum: int) -> int:
    print(f"{command}: terminated ({_signal_name(signum)}); nothing half-written was left", file=sys.stderr)
    return 128 + signum


def main(argv: list[str] | None = None) -> int:
    global _SIGNALS
    argv = sys.argv[1:] if argv is None else list(argv)
    command = "layoutmvs"
    try:
        debug = debug_enabled() or "--debug" in argv[:1]
    except ValueError as exc:  # a LAYOUTMVS_DEBUG typo: bad input, before anything runs
        print(f"{command}: error: {exc}", file=sys.stderr)
        return EXIT_INPUT
    state = _SIGNALS = _SignalState()
    streams = _standard_streams()
    raw = [(name, getattr(sys, name)) for name in ("stdout", "stderr")]
    for name, stream in raw:  # every message escaped (layoutmvs.text): a name from a file cannot drive the terminal
        setattr(sys, name, TerminalStream(stream))
    previous = _install_handlers()
    try:
        parser = build_parser()
        args = _parse(parser, argv)
        debug = debug or bool(args.debug)
        command = f"layoutmvs {args.command}"
        _refuse_empty(parser, args)
        state.armed = True
        try:
            if state.signum is not None:  # it came while the command started
                raise Terminated(state.signum)
            code = int(args.func(args) or 0)
        finally:
            state.armed = False
        if state.signum is not None:  # its exception was lost in C code: the run went on to the end
            raise Terminated(state.signum)
        sys.stdout.flush()
        return code
    except KeyboardInterrupt:
        print(f"{command}: interrupted; nothing half-written was left", file=sys.stderr)
        return EXIT_SIGINT
    except Terminated as exc:
        return _terminated(command, exc.signum)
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
        if state.signum is not None:  # an error on the way out of a terminated run
            return _terminated(command, state.signum)
        if debug:
            traceback.print_exc()
        if is_input_error(exc):
            print(f"{command}: error: {terminal(one_line(exc))}", file=sys.stderr)
            return EXIT_INPUT
        print(
            f"{command}: internal error: {type(exc).__name__}: {terminal(one_line(exc))} "
            "(run with --debug for the traceback, and please report it)",
            file=sys.stderr,
        )
        return EXIT_BUG
    finally:
        state.stop()
        for name, stream in raw:
            setattr(sys, name, stream)
        for sig, handler in previous.items():
            try:
                signal.signal(sig, handler)
            except (ValueError, TypeError, OSError):
                pass
        for name, value in streams:
            try:
                getattr(sys, name).close()
            except (OSError, ValueError):
                pass
            setattr(sys, name, value)


if __name__ == "__main__":
    raise SystemExit(main())
