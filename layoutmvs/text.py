"""Every string that came from a file, shown to a person: on a terminal, in a page, with its lengths' units.

Two rules, one place each (docs/design.md, "Showing file-derived text"):

* **Escaping.** A name read from a file (a panorama or room id, a scene name, ``units``, metadata, a path)
  may hold control characters: an ESC that starts an OSC title or a CSI screen clear, a BEL, a NUL, C1
  controls, bidi overrides (U+202E turns the rest of a line around), line / paragraph separators.
  :func:`terminal` shows each such character as a visible escape (``\\x1b``, ``\\x07``, ``\\u009b``, ``\\u202e``),
  so the text is read, never obeyed; :func:`html_text` does the same and then escapes ``& < > " '`` for
  HTML text and quoted attributes (the report, the 3D page and plotly's labels, which read HTML).
  :class:`TerminalStream` is the command's standard output and error (``layoutmvs.cli.main``): whatever a
  command prints goes through it, so no message can put a raw control character on a terminal (newline and
  tab pass; every other control is escaped).
* **Lengths.** :func:`length` writes every length with the scene's unit: ``1.58 m`` in metres,
  ``1.58 camera heights`` (or short, ``1.58 ch``, where a legend says what ``ch`` is) for a capture scaled
  to its camera height, ``1.58 (unknown units)`` for an SfM model of unknown scale. A scene's unit is
  ``Scene.units`` (``formats.scene``: scene.json's one ``units`` field, version 1's ``metadata.units`` mapped).

The standard library only, so every layer may use it.
"""

from __future__ import annotations

import html
import math
import re
from typing import Any, TextIO

__all__ = [
    "CAMERA_HEIGHTS",
    "SHORT_UNIT_LEGEND",
    "TerminalStream",
    "area",
    "html_text",
    "length",
    "terminal",
    "unit_name",
]

#: The unit of a capture whose lengths are multiples of its camera height.
CAMERA_HEIGHTS = "camera-heights"

# C0 and C1 controls, DEL; bidi embeddings / overrides / isolates and marks; line and paragraph separators;
# lone surrogates; the non-characters U+FFFE / U+FFFF.
_OTHER = "\x7f-\x9f\u061c\u200e\u200f\u2028\u2029\u202a-\u202e\u2066-\u2069\ud800-\udfff\ufffe\uffff"
_UNSAFE_RE = re.compile(f"[\x00-\x1f{_OTHER}]")
_STREAM_RE = re.compile(f"[\x00-\x08\x0b-\x1f{_OTHER}]")  # newline and tab pass


def _visible(m: re.Match[str]) -> str:
    c = ord(m.group())  # C0 as \\x1b; DEL, C1 and the rest as \\u009b (also a valid escape inside a JSON string)
    return f"\\x{c:02x}" if c < 0x20 else f"\\u{c:04x}"


def terminal(x: Any) -> str:
    """``str(x)`` safe to print: every control character (newline and tab too), bidi control, separator and lone
    surrogate shown as a visible escape (``\\x1b``, ``\\n``-as-``\\x0a``, ``\\u202e``); other text as is."""
    return _UNSAFE_RE.sub(_visible, str(x))


def html_text(x: Any) -> str:
    """``str(x)`` for HTML text or a quoted attribute value: :func:`terminal`'s escapes, then ``& < > " '``."""
    return html.escape(terminal(x), quote=True)


class TerminalStream:
    """A text stream that writes to ``stream`` with every control character but newline and tab escaped
    (:func:`terminal`'s escapes); the rest (``flush``, ``isatty``, ``fileno``, ``encoding``) is ``stream``'s."""

    def __init__(self, stream: TextIO) -> None:
        self._stream = stream

    def write(self, s: str) -> int:
        self._stream.write(_STREAM_RE.sub(_visible, s))
        return len(s)

    def writelines(self, lines: Any) -> None:
        for line in lines:
            self.write(line)

    def __getattr__(self, name: str) -> Any:
        return getattr(self._stream, name)


def unit_name(units: str | None, short: bool = False) -> str:
    """The unit as words: ``m``, ``camera heights`` (``ch`` when ``short``), ``unknown units``, or the
    (escaped) name of any other unit."""
    if units in (None, "", "m"):
        return "m"
    if units == CAMERA_HEIGHTS:
        return "ch" if short else "camera heights"
    if units == "unknown":
        return "unknown units"
    return terminal(units).replace("-", " ")


#: The legend of the short unit ``ch`` (floor-plan labels).
SHORT_UNIT_LEGEND = "ch = camera heights (lengths in multiples of the camera's height above the floor)"


def _number(x: Any, digits: int) -> str:
    try:
        v = float(x)
    except (TypeError, ValueError):
        return "-"
    return f"{v:.{digits}f}" if math.isfinite(v) else "-"


def length(x: Any, units: str | None = "m", digits: int = 2, short: bool = False) -> str:
    """A length with its unit: ``1.58 m``, ``1.58 camera heights`` (``1.58 ch`` when ``short``),
    ``1.58 (unknown units)``; ``-`` for ``None`` / NaN."""
    n = _number(x, digits)
    if n == "-":
        return n
    name = unit_name(units, short)
    return f"{n} ({name})" if units == "unknown" else f"{n} {name}"


def area(x: Any, units: str | None = "m", digits: int = 2, short: bool = False) -> str:
    """An area: ``12.30 m\u00b2``, ``12.30 ch\u00b2`` / ``12.30 square camera heights``, ``12.30 (unknown units
    squared)``."""
    n = _number(x, digits)
    if n == "-":
        return n
    if units in (None, "", "m"):
        return f"{n} m\u00b2"
    if units == "unknown":
        return f"{n} (unknown units squared)"
    if units == CAMERA_HEIGHTS and short:
        return f"{n} ch\u00b2"
    return f"{n} square {unit_name(units)}"
