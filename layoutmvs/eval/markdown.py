"""Markdown text of the project's tables (``summarise``, ``demo``'s ``table.md``): every cell escaped.

A name in a cell (a method, a scene, an option value, a file path) is shown as text, whatever it holds:
:func:`md_cell` escapes what would end the cell or the row (``|``, a newline) or start markup (a backtick,
``<``, ``[``, ``]``, a backslash), so no value can add a column, a row, a link or HTML to the table.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from typing import Any

__all__ = ["md_cell", "md_row"]

_CONTROLS = re.compile("[\\x00-\\x08\\x0b-\\x1f\\x7f-\\x9f]")
_SPECIAL = re.compile(r"([\\|`\[\]])")


def md_cell(x: Any) -> str:
    """``str(x)`` as one line of Markdown text (a table cell, a list item): newlines and tabs become
    spaces, ``\\``, ``|``, backticks and brackets are backslash-escaped, ``<`` / ``>`` become entities."""
    s = _CONTROLS.sub(" ", str(x).replace("\r\n", " ").replace("\n", " ").replace("\t", " "))
    return _SPECIAL.sub(r"\\\1", s).replace("<", "&lt;").replace(">", "&gt;")


def md_row(cells: Sequence[Any]) -> str:
    """``| a | b |`` of escaped cells."""
    return "| " + " | ".join(md_cell(c) for c in cells) + " |"
