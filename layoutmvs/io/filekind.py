"""What a path is, checked before it is read: a regular file where a file is expected, a folder where a folder is.

A FIFO, a socket or a device named where a file is expected (``--ckpt /dev/zero``, a pose file that is a
named pipe) would make a reader block or read forever. Every reader of a user's file -- the content hash
(:func:`layoutmvs.io.hashing.file_sha256`), JSON and CSV (:mod:`layoutmvs.io.jsonfile`), images
(:mod:`layoutmvs.io.images`), checkpoints (:mod:`layoutmvs.systems.checkpoint`) -- checks it here first
(:func:`check_file`) or opens it here (:func:`open_regular`: opened without blocking, then checked on the open
file, so a file swapped for a FIFO between the check and the read is refused too). Each refusal is one line
naming the path and what it really is (``is a FIFO, not a regular file``); a missing path is
:class:`FileNotFoundError`, anything else :class:`NotRegularFileError` (an ``OSError``: exit 2).
"""

from __future__ import annotations

import os
import stat
from pathlib import Path
from typing import BinaryIO

__all__ = ["NotRegularFileError", "check_file", "check_folder", "describe", "link_below", "mode_kind", "open_regular"]


class NotRegularFileError(OSError):
    """A path that exists but is not what is expected (a FIFO, a device, a socket, a folder, a file)."""


def mode_kind(mode: int) -> str:
    """What a file of ``st_mode`` ``mode`` is, in words (``"a FIFO (named pipe)"``, ``"a regular file"``, ...;
    ``"a symbolic link"`` for an ``lstat`` mode)."""
    for test, name in (
        (stat.S_ISLNK, "a symbolic link"),
        (stat.S_ISDIR, "a folder"),
        (stat.S_ISFIFO, "a FIFO (named pipe)"),
        (stat.S_ISSOCK, "a socket"),
        (stat.S_ISCHR, "a character device"),
        (stat.S_ISBLK, "a block device"),
        (stat.S_ISREG, "a regular file"),
    ):
        if test(mode):
            return name
    return "a special file"


def describe(path: str | os.PathLike[str]) -> str | None:
    """What ``path`` is, following links (``"a FIFO (named pipe)"``, ``"a folder"``, ``"a regular file"``, ``"a
    symbolic link to a missing file"``); ``None`` when nothing is there."""
    try:
        return mode_kind(os.stat(path).st_mode)
    except FileNotFoundError:
        return "a symbolic link to a missing file" if os.path.islink(path) else None
    except OSError as err:  # ELOOP, EACCES on a parent, ENAMETOOLONG
        return f"unreadable ({err.strerror or err})"


def check_file(path: str | os.PathLike[str], what: str, missing: str | None = None) -> Path:
    """``path`` as a :class:`Path` when it is a regular file (a link to one counts), never opened.

    Raises:
        FileNotFoundError: ``missing``, by default ``"<what> '<path>': not found"``.
        NotRegularFileError: ``"<what> '<path>': is a FIFO (named pipe), not a regular file"``.
    """
    kind = describe(path)
    if kind is None:
        raise FileNotFoundError(missing or f"{what} {str(path)!r}: not found")
    if kind != "a regular file":
        raise NotRegularFileError(f"{what} {str(path)!r}: is {kind}, not a regular file")
    return Path(path)


def check_folder(path: str | os.PathLike[str], what: str, missing: str | None = None) -> Path:
    """``path`` as a :class:`Path` when it is a folder (a link to one counts).

    Raises:
        FileNotFoundError: ``missing``, by default ``"<what> '<path>': not found"``; NotRegularFileError: ``"...:
        is a FIFO (named pipe), not a folder"``.
    """
    kind = describe(path)
    if kind is None:
        raise FileNotFoundError(missing or f"{what} {str(path)!r}: not found")
    if kind != "a folder":
        raise NotRegularFileError(f"{what} {str(path)!r}: is {kind}, not a folder")
    return Path(path)


def open_regular(path: str | os.PathLike[str], what: str) -> BinaryIO:
    """``open(path, "rb")`` of a regular file; a FIFO or device is refused without blocking (see the module
    docstring). Raises as :func:`check_file`."""
    check_file(path, what)
    fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_CLOEXEC", 0))
    try:
        mode = os.fstat(fd).st_mode
        if not stat.S_ISREG(mode):
            raise NotRegularFileError(f"{what} {str(path)!r}: is {mode_kind(mode)}, not a regular file")
        if hasattr(os, "set_blocking"):
            os.set_blocking(fd, True)
        return os.fdopen(fd, "rb")
    except BaseException:
        os.close(fd)
        raise


def link_below(root: str | os.PathLike[str], path: str | os.PathLike[str]) -> Path | None:
    """The first symbolic link on the way from the folder ``root`` down to ``path`` (``path`` itself included;
    ``root`` is not checked), or ``None``. A scene's files are read only when this is ``None``: a link could
    point anywhere outside the folder."""
    root, path = Path(root), Path(path)
    try:
        parts = path.relative_to(root).parts
    except ValueError:
        return path
    at = root
    for part in parts:
        at = at / part
        if at.is_symlink():
            return at
    return None
