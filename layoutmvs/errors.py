"""The one error policy of every entry point (``layoutmvs ...``, ``layoutmvs train``, ``python -m layoutmvs.train``).

* **Exit codes** (docs/design.md, "Exit codes"): :data:`EXIT_OK` 0, :data:`EXIT_BUG` 1 (a bug),
  :data:`EXIT_INPUT` 2 (bad input: one line naming it), :data:`EXIT_PARTIAL` 3 (some panoramas failed),
  ``128 + n`` for a terminating signal ``n`` (:data:`EXIT_SIGINT` 130, :data:`EXIT_SIGTERM` 143, ...),
  :data:`EXIT_PIPE` 141 (the reader of standard output has gone).
* **Bad input or bug** (:func:`is_input_error`): ``ValueError`` (and its subclasses, e.g. a JSON or
  Unicode error), ``OSError`` (a missing file, a permission, a full disk; ``FileExistsError`` and the
  output-folder refusals), ``MemoryError`` are the user's input; everything else -- ``KeyError``,
  ``AttributeError``, ``TypeError``, ``IndexError`` from our own code -- is a bug, exit 1, never read as
  "bad input". Code that validates a user's file raises ``ValueError`` naming the file and the field.
* **The debug switch** (:func:`debug_enabled`): ``--debug`` or ``LAYOUTMVS_DEBUG`` set to ``1``,
  ``true``, ``yes`` or ``on`` (any case) shows the traceback; unset, empty, ``0``, ``false``, ``no`` or
  ``off`` does not; any other value is refused as bad input (a typo must not silently change the output).

This module imports only the standard library, so every layer may use it.
"""

from __future__ import annotations

import os
from collections.abc import Mapping

__all__ = [
    "DEBUG_ENV",
    "EXIT_BUG",
    "EXIT_INPUT",
    "EXIT_OK",
    "EXIT_PARTIAL",
    "EXIT_PIPE",
    "EXIT_SIGINT",
    "EXIT_SIGTERM",
    "debug_enabled",
    "is_input_error",
    "one_line",
]

EXIT_OK, EXIT_BUG, EXIT_INPUT, EXIT_PARTIAL = 0, 1, 2, 3
EXIT_SIGINT, EXIT_PIPE, EXIT_SIGTERM = 130, 141, 143

#: The environment variable of the debug switch.
DEBUG_ENV = "LAYOUTMVS_DEBUG"
_ON = ("1", "true", "yes", "on")
_OFF = ("", "0", "false", "no", "off")


def debug_enabled(environ: Mapping[str, str] | None = None) -> bool:
    """Whether ``LAYOUTMVS_DEBUG`` asks for tracebacks (see the module docstring).

    Raises:
        ValueError: a value that is neither on nor off, naming the variable and the accepted values.
    """
    value = (os.environ if environ is None else environ).get(DEBUG_ENV, "").strip().lower()
    if value in _ON:
        return True
    if value in _OFF:
        return False
    raise ValueError(f"{DEBUG_ENV}={value!r}: expected one of {', '.join(_ON)} (on) or 0, false, no, off (off)")


def is_input_error(exc: BaseException) -> bool:
    """Whether ``exc`` is the user's input (exit 2) rather than a bug (exit 1); see the module docstring."""
    return isinstance(exc, ValueError | OSError | MemoryError)


def one_line(exc: BaseException) -> str:
    """``exc``'s message on one line (whitespace runs collapsed; the class name when it has none)."""
    return " ".join(str(exc).split()) or type(exc).__name__
