"""The one atomic file write of the package: a temporary sibling file, then one ``os.replace``.

A reader of ``path`` sees the old file or the new one, never a part of either; the temporary file
(``.<name>.tmp-<pid>-<random><suffix>`` beside it, created with ``O_EXCL | O_NOFOLLOW``) is removed on any
error, an interrupt included. Which outputs may be written at all (never an input, only a file the command
wrote itself, one writer at a time) is :mod:`~layoutmvs.io.outdir`'s job; this module only writes.
"""

from __future__ import annotations

import os
import uuid
from collections.abc import Callable
from pathlib import Path

__all__ = ["NoPlainFileError", "atomic_write", "temp_file_beside"]


class NoPlainFileError(OSError):
    """A writer given to :func:`atomic_write` left no plain file at its temporary path (nothing, or a link)."""


def temp_file_beside(path: Path, suffix: str = "") -> Path:
    """A fresh hidden name beside ``path`` for its temporary file (not created)."""
    return path.parent / f".{path.name}.tmp-{os.getpid()}-{uuid.uuid4().hex[:12]}{suffix}"


def atomic_write(
    path: str | os.PathLike[str],
    data: str | bytes | Callable[[Path], object],
    *,
    suffix: str = "",
    mode: int = 0o666,
    before_replace: Callable[[Path], None] | None = None,
) -> Path:
    """Write ``path`` atomically (see the module docstring); its folder must exist.

    Args:
        path: the file.
        data: its text (UTF-8, ``\\n`` line ends as given), its bytes, or ``writer(tmp)`` that writes the
            temporary file ``tmp`` itself (a library's ``save(path)``; ``tmp`` does not exist yet).
        suffix: the temporary file's suffix, for writers that insist on one.
        mode: the permission bits of a file written from ``data`` (before the umask).
        before_replace: called with the finished temporary file just before the rename (a last check, or
            its owner and permissions); an exception leaves ``path`` untouched.

    Returns:
        ``path`` as a :class:`~pathlib.Path`.

    Raises:
        NoPlainFileError: the writer left no plain file. OSError: the file system refused.
    """
    path = Path(path)
    tmp = temp_file_beside(path, suffix)
    try:
        if callable(data):
            data(tmp)
        else:
            raw = data.encode("utf-8") if isinstance(data, str) else bytes(data)
            fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_NOFOLLOW", 0), mode)
            with os.fdopen(fd, "wb") as f:
                f.write(raw)
        if tmp.is_symlink() or not tmp.is_file():
            raise NoPlainFileError(f"{str(path)!r}: the writer left no plain file")
        if before_replace is not None:
            before_replace(tmp)
        os.replace(tmp, path)
    finally:
        if os.path.lexists(tmp):
            tmp.unlink()
    return path
