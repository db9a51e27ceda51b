"""Markdown text of the project's tables (``summarise``, ``demo``'s ``table.md``): every cell escaped.

A name in a cell (a method, a scene, an option value, a file path) is shown as text, whatever it holds:
:func:`md_cell` escapes what would end the cell or the row (``|``, a newline) or start markup (a backtick,
``<``, ``[``, ``]``, a backslash), so no value can add a column, a row, a link or HTML to the table.
"""

from __future__ import annotations

import re
import unicodedata
from collections.abc import Sequence
from typing import Any

__all__ = ["md_cell", "md_row"]

#: Characters that end a cell or start a code span, a link or an escape; backslash-escaped in a cell (``*`` or
#: ``_`` can only make emphasis, and ``mvsnet_pf`` stays readable in the raw table).
_SPECIAL = frozenset("\\`[]|")
#: ``<`` / ``>`` as entities: no HTML, and never a ``<!--`` or ``-->`` in a cell, not even escaped.
_ENTITIES = {"<": "&lt;", ">": "&gt;"}
_CODE_SAFE = re.compile(r"[A-Za-z0-9_.+=,:/@ -]+")


def md_cell(x: Any, code: bool = False) -> str:
    """``str(x)`` as one line of Markdown text (a table cell, a list item): control, format and line-break
    characters become spaces, ``\\``, ``|``, backticks and brackets are backslash-escaped, ``<`` / ``>``
    become entities. ``code=True``: a code span when the text is plain
    (letters, digits, ``_.+=,:/@-``), else the escaped text."""
    text = "".join(" " if unicodedata.category(c) in ("Cc", "Cf", "Zl", "Zp") else c for c in str(x))
    if code and _CODE_SAFE.fullmatch(text) and text.strip() == text:
        return f"`{text}`"
    return "".join(_ENTITIES.get(c) or ("\\" + c if c in _SPECIAL else c) for c in text)


def md_row(cells: Sequence[Any]) -> str:
    """``| a | b |`` of escaped cells."""
    return "| " + " | ".join(md_cell(c) for c in cells) + " |"
