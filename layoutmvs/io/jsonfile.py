"""Reading JSON with errors that name the file, bounded depth and size, and JSON-ready values.

Every JSON file a user passes in (a pose file, ``scene.json``, a record, a layout, a summary) is read
through :func:`read_json_file` or :func:`parse_json_text`: the text must be UTF-8, at most
:data:`MAX_JSON_BYTES` long, nested at most :data:`MAX_JSON_DEPTH` containers deep (checked on the text
before Python's recursive parser sees it, so no ``RecursionError``), and hold only finite numbers
(``NaN`` / ``Infinity`` are refused). Each failure is one ``ValueError`` naming the file.
"""

from __future__ import annotations

import io
import json
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from layoutmvs.io.filekind import describe, open_regular

__all__ = [
    "MAX_JSON_BYTES",
    "MAX_JSON_DEPTH",
    "json_depth",
    "parse_json_text",
    "read_json_file",
    "read_text_file",
    "plain_json",
]

#: The deepest nesting of objects / lists accepted in any JSON input (the formats need at most 6).
MAX_JSON_DEPTH = 64
#: The largest JSON input accepted, in bytes (a 10,000-view scene.json is about 5 MB).
MAX_JSON_BYTES = 256 * 1024 * 1024


def json_depth(text: str) -> int:
    """The deepest nesting of ``[`` / ``{`` in JSON ``text``, ignoring brackets inside strings (linear time)."""
    depth = best = 0
    in_string = escaped = False
    for ch in text:
        if in_string:
            if escaped:
                escaped = False
            elif ch == "\\":
                escaped = True
            elif ch == '"':
                in_string = False
        elif ch == '"':
            in_string = True
        elif ch in "[{":
            depth += 1
            best = max(best, depth)
        elif ch in "]}":
            depth -= 1
    return best


def _refuse_constant(name: str) -> Any:
    raise ValueError(f"{name} is not a finite number")


def parse_json_text(text: str, where: str, expect: type | None = None, finite: bool = True) -> Any:
    """Parse JSON ``text`` (bounded depth, finite numbers only).

    Args:
        text: the JSON text.
        where: what it came from (a file name), the start of every message.
        expect: if given, the type the top-level value must have (``dict`` or ``list``).
        finite: refuse ``NaN`` / ``Infinity`` (``False`` only for files of ours that may hold them,
            e.g. a demo's ``metrics.json``).

    Raises:
        ValueError: ``"<where>: ..."``: not valid JSON, nested deeper than :data:`MAX_JSON_DEPTH`, a
            ``NaN`` / ``Infinity``, or a top level that is not ``expect``.
    """
    # Cheap first: only a text with that many brackets can be that deep.
    if text.count("[") + text.count("{") > MAX_JSON_DEPTH and json_depth(text) > MAX_JSON_DEPTH:
        raise ValueError(f"{where}: JSON nested deeper than {MAX_JSON_DEPTH} levels; refusing to read it")
    try:
        data = json.loads(text, parse_constant=_refuse_constant) if finite else json.loads(text)
    except json.JSONDecodeError as err:
        raise ValueError(f"{where}: not valid JSON ({err})") from None
    except ValueError as err:
        raise ValueError(f"{where}: not valid JSON ({err})") from None
    except RecursionError:  # cannot happen below MAX_JSON_DEPTH; kept so no traceback can escape
        raise ValueError(f"{where}: JSON nested too deeply; refusing to read it") from None
    if expect is not None and not isinstance(data, expect):
        kinds: dict[type, str] = {dict: "a JSON object", list: "a JSON list"}
        kind = kinds.get(expect, expect.__name__)
        raise ValueError(f"{where}: expected {kind}, got {type(data).__name__}")
    return data


def read_json_file(path: str | os.PathLike[str], what: str, expect: type | None = None, finite: bool = True) -> Any:
    """Parse the JSON file at ``path`` (see :func:`parse_json_text` for the bounds).

    Args:
        path: the file.
        what: a few words for the error message, e.g. ``"2D-3D-S pose file"``.
        expect: if given, the type the top-level value must have (``dict`` or ``list``).

    Raises:
        FileNotFoundError: the file does not exist (message names ``what`` and the path).
        ValueError: the file is larger than :data:`MAX_JSON_BYTES`, not valid UTF-8 JSON, too deep, or
            its top level is not ``expect``.
    """
    text = read_text_file(path, what, not_utf8="not valid JSON (not UTF-8")
    return parse_json_text(text, str(path), expect, finite)


def read_text_file(
    path: str | os.PathLike[str], what: str, encoding: str = "utf-8", not_utf8: str = "not a UTF-8 text file ("
) -> str:
    """The text of a user's file, at most :data:`MAX_JSON_BYTES` long (a JSON or CSV input).

    Raises:
        FileNotFoundError: ``"<what> not found: <path>"``.
        ValueError: ``"<path>: <what> is N bytes, more than ..."`` or ``"<path>: <not_utf8>...)"``.
    """

    path = Path(path)
    if describe(path) is None:
        raise FileNotFoundError(f"{what} not found: {path}")
    with open_regular(path, what) as f:  # a FIFO or device: refused, never read
        size = os.fstat(f.fileno()).st_size
        if size > MAX_JSON_BYTES:
            raise ValueError(f"{path}: {what} is {size} bytes, more than the {MAX_JSON_BYTES} accepted")
        raw = f.read()
    try:
        return io.TextIOWrapper(io.BytesIO(raw), encoding=encoding).read()  # universal newlines, as read_text
    except UnicodeDecodeError as err:
        raise ValueError(f"{path}: {not_utf8}{err})") from None


def plain_json(x: Any, digits: int | None = 6) -> Any:
    """``x`` as plain JSON values, recursively (mappings, lists, tuples): numpy arrays and scalars and torch
    tensors as Python numbers and lists, non-finite floats as ``None``, floats rounded to ``digits`` (``None``:
    kept whole), any other object as its ``repr``."""
    import math

    import numpy as np

    if hasattr(x, "detach"):  # a torch tensor
        x = x.detach().cpu().numpy()
    if isinstance(x, np.ndarray):
        return [plain_json(v, digits) for v in x.tolist()]
    if isinstance(x, np.generic):
        x = x.item()
    if isinstance(x, float):
        return None if not math.isfinite(x) else (x if digits is None else round(x, digits))
    if isinstance(x, Mapping):
        return {str(k): plain_json(v, digits) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [plain_json(v, digits) for v in x]
    if x is None or isinstance(x, bool | int | str):
        return x
    return repr(x)
