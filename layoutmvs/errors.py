"""The one error policy of every entry point (``layoutmvs ...``, ``layoutmvs train``, ``python -m layoutmvs.train``).

* **Exit codes** (docs/design.md, "Exit codes"): :data:`EXIT_OK` 0, :data:`EXIT_BUG` 1 (a bug),
  :data:`EXIT_INPUT` 2 (bad input: one line naming it), :data:`EXIT_PARTIAL` 3 (some panoramas failed),
  ``128 + n`` for a terminating signal ``n`` (:data:`EXIT_SIGINT` 130, :data:`EXIT_SIGTERM` 143, ...),
  :data:`EXIT_PIPE` 141 (the reader of standard output has gone).
* **Bad input or bug** (:func:`is_input_error`): :class:`InputError` (and :class:`SceneFormatError`), a
  JSON or Unicode decoding error, ``OSError`` (a missing file, a permission, a full disk;
  ``FileExistsError`` and the output-folder refusals) and ``MemoryError`` are the user's input. A plain
  ``ValueError`` is the user's input when a check of ours (or a reader such as Pillow's or the standard
  library's) raised it, and a bug when it came out of numpy, torch, scipy or kornia code our code called
  (:data:`BUG_PACKAGES`; a frame of theirs below ours, or an exception class of theirs): a value we handed
  them that no check of ours refused. (A check of ours on the user's data that calls numpy's C code
  directly, ``arr.reshape``, leaves no frame of numpy's: raise :class:`InputError` before it.) Everything
  else -- ``KeyError``, ``AttributeError``, ``TypeError``, ``IndexError`` -- is a bug, exit 1, never read
  as "bad input". Code that validates a user's file raises :class:`InputError` (or ``ValueError``) naming
  the file and the field.
* **The debug switch** (:func:`debug_enabled`): ``--debug`` or ``LAYOUTMVS_DEBUG`` set to ``1``,
  ``true``, ``yes`` or ``on`` (any case) shows the traceback; unset, empty, ``0``, ``false``, ``no`` or
  ``off`` does not; any other value is refused as bad input (a typo must not silently change the output).

This module imports only the standard library, so every layer may use it.
"""

from __future__ import annotations

import json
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
    "BUG_PACKAGES",
    "InputError",
    "SceneFormatError",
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
#: Where a ``ValueError`` is a bug, not bad input: raised inside these packages' own code.
BUG_PACKAGES = frozenset({"numpy", "torch", "scipy", "kornia"})


class InputError(ValueError):
    """Bad input: a file, an option or a value the user gave breaks the rules (exit 2, one line naming it)."""


class SceneFormatError(InputError):
    """A scene folder (or an in-memory scene being written) breaks the format.

    The message starts with the file and the field, e.g.
    ``scene.json: panoramas[2].T_world_cam: not an SE(3) pose ...``.
    """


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


def _raised_in_bug_package(exc: BaseException) -> bool:
    """Whether ``exc`` came out of numpy, torch, scipy or kornia code that our code called: its class is
    theirs (``numpy.linalg.LinAlgError``), or a frame of theirs lies below the innermost frame of ours."""
    if type(exc).__module__.partition(".")[0] in BUG_PACKAGES:
        return True
    frames, tb = [], exc.__traceback__
    while tb is not None:
        frames.append(str(tb.tb_frame.f_globals.get("__name__", "")).partition(".")[0])
        tb = tb.tb_next
    ours = [i for i, name in enumerate(frames) if name == "layoutmvs"]
    below = frames[ours[-1] + 1 :] if ours else frames
    return any(name in BUG_PACKAGES for name in below)


def is_input_error(exc: BaseException) -> bool:
    """Whether ``exc`` is the user's input (exit 2) rather than a bug (exit 1); see the module docstring."""
    if isinstance(exc, InputError | json.JSONDecodeError | UnicodeError | OSError | MemoryError):
        return True
    return isinstance(exc, ValueError) and not _raised_in_bug_package(exc)


def one_line(exc: BaseException) -> str:
    """``exc``'s message on one line (whitespace runs collapsed; the class name when it has none)."""
    return " ".join(str(exc).split()) or type(exc).__name__
