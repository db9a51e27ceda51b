"""Reading a JSON file with errors that name the file (shared by the dataset readers), and JSON-ready values."""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

__all__ = ["read_json_file", "plain_json"]


def read_json_file(path: str | os.PathLike[str], what: str, expect: type | None = None) -> Any:
    """Parse the JSON file at ``path``.

    Args:
        path: the file.
        what: a few words for the error message, e.g. ``"2D-3D-S pose file"``.
        expect: if given, the type the top-level value must have (``dict`` or ``list``).

    Raises:
        FileNotFoundError: the file does not exist (message names ``what`` and the path).
        ValueError: the file is not valid UTF-8 JSON, or its top level is not ``expect``.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{what} not found: {path}")
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise ValueError(f"{path}: not valid JSON ({err})") from None
    if expect is not None and not isinstance(data, expect):
        kind = {dict: "a JSON object", list: "a JSON list"}.get(expect, expect.__name__)
        raise ValueError(f"{path}: expected {kind}")
    return data


def plain_json(x: Any, digits: int = 6) -> Any:
    """``x`` with floats rounded to ``digits`` and numpy arrays as lists, recursively (dicts, lists, tuples)."""
    import numpy as np

    if isinstance(x, np.ndarray):
        return [plain_json(v, digits) for v in x.tolist()]
    if isinstance(x, float | np.floating):
        return round(float(x), digits)
    if isinstance(x, dict):
        return {k: plain_json(v, digits) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [plain_json(v, digits) for v in x]
    return x
