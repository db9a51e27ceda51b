"""Argument types shared by the subcommands (errors name the value and what is expected)."""

from __future__ import annotations

import argparse

__all__ = ["seed_type"]


def seed_type(text: str) -> int:
    """``--seed``: an integer in ``[0, 2**32)`` (what numpy's and torch's generators take)."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer in [0, 2**32), got {text!r}") from None
    if not 0 <= value < 2**32:
        raise argparse.ArgumentTypeError(f"expected an integer in [0, 2**32), got {value}")
    return value
