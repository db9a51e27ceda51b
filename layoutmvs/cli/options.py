"""Argument types shared by the subcommands (errors name the value and what is expected), and the one output style.

Every command prints a short human summary on stdout (what it wrote, the headline figures with their
units) and its progress on stderr; ``--json`` prints one JSON object on stdout instead of the summary
(for scripts), ``-q/--quiet`` silences the progress. Benchmarks print JSON always.
"""

from __future__ import annotations

import argparse
import json
import re
import sys
import time
from collections.abc import Callable, Iterable, Mapping
from typing import Any

from layoutmvs.pipeline.config import resolve_device

__all__ = [
    "seed_type",
    "key_value",
    "add_method_options",
    "add_output_options",
    "device_type",
    "add_device_option",
    "device_from_args",
    "emit",
    "progress_logger",
]


def seed_type(text: str) -> int:
    """``--seed``: an integer in ``[0, 2**32)`` (what numpy's and torch's generators take)."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer in [0, 2**32), got {text!r}") from None
    if not 0 <= value < 2**32:
        raise argparse.ArgumentTypeError(f"expected an integer in [0, 2**32), got {value}")
    return value


def key_value(text: str) -> tuple[str, Any]:
    """``-o KEY=VALUE`` -> ``(key, value)``: the key an identifier (``-`` read as ``_``), the value parsed as
    JSON when it can be (``3``, ``0.5``, ``null``, ``[0.5, 3]``), else kept as a string."""
    key, sep, value = text.partition("=")
    key = key.strip().replace("-", "_")
    if not sep or not key.isidentifier():
        raise argparse.ArgumentTypeError(f"expected KEY=VALUE (e.g. height=128), got {text!r}")
    if any(c in value for c in "\n\r\0"):
        raise argparse.ArgumentTypeError(f"option {key}: the value holds a control character")
    try:
        return key, json.loads(value)
    except json.JSONDecodeError:
        return key, value


def add_method_options(parser: argparse.ArgumentParser, example: str) -> None:
    """``-o/--option KEY=VALUE`` (repeatable) for a method's options, collected in ``args.option``."""
    parser.add_argument(
        "-o",
        "--option",
        action="append",
        type=key_value,
        default=[],
        metavar="KEY=VALUE",
        help=f"a method option, e.g. {example} (repeatable; values parsed as JSON)",
    )


def device_type(text: str) -> str:
    """``--device``: ``cpu``, ``cuda``, ``auto`` or ``cuda:N`` (whether the machine has the GPU is checked when the
    command runs: :func:`device_from_args`)."""
    value = text.strip().lower()
    if value in ("cpu", "cuda", "auto") or re.fullmatch(r"cuda:[0-9]{1,3}", value):
        return value
    raise argparse.ArgumentTypeError(f"expected cpu, cuda or auto (or cuda:N), got {text!r}")


def add_device_option(parser: argparse.ArgumentParser, what: str = "the networks and the cost volumes") -> None:
    """``--device cpu|cuda|auto`` (default ``cpu``), in ``args.device``; :func:`device_from_args` resolves it."""
    parser.add_argument(
        "--device",
        type=device_type,
        default="cpu",
        metavar="cpu|cuda|auto",
        help=f"where {what} run: cpu (default), cuda (a GPU; refused when torch sees none) or auto (cuda when "
        "torch sees a GPU, else cpu); cuda:N picks one GPU",
    )


def device_from_args(args: argparse.Namespace) -> str:
    """The torch device of ``--device`` (``auto`` resolved); ``ValueError`` (exit 2, one line) for a GPU that
    torch does not see (:func:`~layoutmvs.pipeline.config.resolve_device`)."""

    return resolve_device(args.device)


def add_output_options(parser: argparse.ArgumentParser, quiet: bool = True) -> None:
    """``--json`` (the result as one JSON object on stdout) and, with ``quiet``, ``-q/--quiet`` (no progress)."""
    parser.add_argument(
        "--json", action="store_true", help="print the result as one JSON object on stdout instead of the summary"
    )
    if quiet:
        parser.add_argument("-q", "--quiet", action="store_true", help="no progress on stderr")


def emit(args: argparse.Namespace, lines: Iterable[str], data: Mapping[str, Any]) -> None:
    """The command's result on stdout: ``lines`` (the human summary), or ``data`` as JSON with ``--json``."""
    if getattr(args, "json", False):
        print(json.dumps(dict(data), sort_keys=True, allow_nan=False, default=str))
    else:
        for line in lines:
            print(line)


def progress_logger(prefix: str, quiet: bool, after_s: float = 2.0) -> Callable[[str], None] | None:
    """A ``log(line)`` that prints ``"<prefix>: <line>"`` on stderr once the command has run ``after_s``
    seconds (a step that quick needs no progress, and a refused input stays one line); ``None`` if ``quiet``."""
    if quiet:
        return None
    start = time.perf_counter()

    def log(line: str) -> None:
        if time.perf_counter() - start >= after_s:
            print(f"{prefix}: {line}", file=sys.stderr, flush=True)

    return log
