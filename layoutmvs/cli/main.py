"""The ``layoutmvs`` command: one entry point, one subcommand per job.

Each subcommand lives in its own module under :mod:`layoutmvs.cli` and exposes
``register(subparsers)``, which adds its parser and sets ``func`` (called with
the parsed namespace, returning an exit code).
"""

from __future__ import annotations

import argparse
import importlib
import sys

# Modules that provide subcommands, in the order they appear in --help.
_SUBCOMMAND_MODULES = [
    "layoutmvs.cli.bench",
    "layoutmvs.cli.generate",
    "layoutmvs.cli.train",
    "layoutmvs.cli.evaluate_layout",
    "layoutmvs.cli.reconstruct",
    "layoutmvs.cli.fuse",
    "layoutmvs.cli.evaluate",
    "layoutmvs.cli.demo",
    "layoutmvs.cli.checkpoint",
]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="layoutmvs",
        description="Metric 3D room layouts from several calibrated 360-degree panoramas (MVLayoutNet).",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for name in _SUBCOMMAND_MODULES:
        importlib.import_module(name).register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(sys.argv[1:] if argv is None else argv)
    try:
        return int(args.func(args) or 0)
    except (ValueError, FileNotFoundError, FileExistsError, KeyError) as exc:
        # Bad input: a clear one-line message, no traceback.
        print(f"layoutmvs {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
