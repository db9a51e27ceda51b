"""One writer per output: an exclusive lock held for the whole run of a command that writes a folder or file.

Every output a command writes (:func:`~layoutmvs.io.outdir.staged_output`,
:func:`~layoutmvs.io.outdir.write_output_file`, a tour folder) is written under :func:`output_lock`. The
lock is a file beside the output, ``.<name>.layoutmvs.lock`` in its parent folder (a staged folder is renamed
into place, so the lock cannot live inside it; a tour folder, which persists, falls back to
``DIR/.layoutmvs.lock`` when its parent cannot be written). It holds the pid, host and start time of the run
that holds it, and it is held with ``fcntl.flock`` (released by the kernel when the process dies, however it
dies). A second run on the same output is refused at once with :class:`OutputBusyError` (one line naming
the output and the holder's pid; exit 2 on the command line, as a second ``layoutmvs batch`` on one folder).

The lock file is removed when the run ends. A run killed with SIGKILL (or a power loss) leaves it, naming
its pid: the next run finds the ``flock`` free, sees that the pid it names is not its own (and gone), takes
the lock over and says so in one stderr line. Lock files are never counted as files "in the way"
(:data:`LOCK_NAME`). The lock is re-entrant within one process (a tour that holds its folder's lock may
write ``tour.json`` through :func:`~layoutmvs.io.outdir.write_output_file`). Where ``fcntl`` is missing
(Windows) the lock is the file's exclusive creation, and a lock whose pid is gone is taken over.
"""

from __future__ import annotations

import errno
import json
import os
import re
import socket
import stat
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

try:
    import fcntl
except ImportError:  # pragma: no cover - Windows
    fcntl = None  # type: ignore[assignment]

from layoutmvs.io.outdir import OutputFolderError, pid_gone

__all__ = ["LOCK_NAME", "OutputBusyError", "is_locked", "lock_path", "output_lock"]

#: The names of lock files (``.<name>.layoutmvs.lock`` beside an output, ``.layoutmvs.lock`` inside a tour folder).
LOCK_NAME = re.compile(r"\.(?:.+\.)?layoutmvs\.lock")
_INSIDE = ".layoutmvs.lock"
_GRACE_S = 0.3  # a reader probing the lock (batch --status) holds it for microseconds: retry that long
_held: dict[str, list[int]] = {}  # lock path -> [fd, depth]: re-entrant within one process


class OutputBusyError(OutputFolderError):
    """Another process holds the lock of an output (a second concurrent writer)."""


def lock_path(out: str | os.PathLike[str], inside: bool = False) -> Path:
    """The lock file of the output ``out`` (beside it, or ``inside`` it for a folder that persists)."""
    out = Path(os.path.abspath(out))
    return out / _INSIDE if inside else out.parent / f".{out.name}.layoutmvs.lock"


def _body() -> bytes:
    return (json.dumps({"pid": os.getpid(), "host": socket.gethostname(), "time": time.time()}) + "\n").encode()


def _holder(fd: int) -> dict[str, Any]:
    """What the lock file open at ``fd`` says (``{}`` when empty or unreadable)."""
    try:
        os.lseek(fd, 0, os.SEEK_SET)
        data = json.loads(os.read(fd, 4096).decode("utf-8"))
    except (OSError, UnicodeDecodeError, ValueError):
        return {}
    return data if isinstance(data, dict) else {}


def _open(path: Path, what: str, out: Path, create: bool) -> int:
    flags = os.O_RDWR | getattr(os, "O_NOFOLLOW", 0) | getattr(os, "O_CLOEXEC", 0) | getattr(os, "O_NONBLOCK", 0)
    fd = os.open(path, flags | (os.O_CREAT if create else 0), 0o644)
    if not stat.S_ISREG(os.fstat(fd).st_mode):
        os.close(fd)
        raise OutputFolderError(f"{what} {str(out)!r}: its lock {str(path)!r} is not a plain file; remove it")
    return fd


def _busy(what: str, out: Path, holder: dict[str, Any]) -> OutputBusyError:
    pid = holder.get("pid")
    who = f" (pid {pid})" if isinstance(pid, int) else ""
    return OutputBusyError(
        f"{what} {str(out)!r}: another layoutmvs run{who} is writing it; wait for it to finish or choose another"
    )


def _acquire_flock(path: Path, what: str, out: Path) -> int:
    deadline = time.monotonic() + _GRACE_S
    while True:
        try:
            fd = _open(path, what, out, create=True)
        except OSError as err:
            if isinstance(err, OutputFolderError):
                raise
            if err.errno == errno.ELOOP:  # ELOOP: a link in the lock's place
                raise OutputFolderError(f"{what} {str(out)!r}: its lock {str(path)!r} is a link; remove it") from None
            raise
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = _holder(fd)
            os.close(fd)
            if time.monotonic() < deadline:
                time.sleep(0.02)
                continue
            raise _busy(what, out, holder) from None
        try:  # the file may have been removed (its holder finished) between our open and our flock
            same = os.stat(path, follow_symlinks=False).st_ino == os.fstat(fd).st_ino
        except FileNotFoundError:
            same = False
        if same:
            return fd
        os.close(fd)


def _acquire_excl(path: Path, what: str, out: Path) -> int:  # pragma: no cover - no fcntl (Windows)
    for _ in range(3):
        try:
            return os.open(path, os.O_RDWR | os.O_CREAT | os.O_EXCL, 0o644)
        except FileExistsError:
            fd = _open(path, what, out, create=False)
            holder = _holder(fd)
            os.close(fd)
            pid = holder.get("pid")
            if not (isinstance(pid, int) and pid_gone(pid)):
                raise _busy(what, out, holder) from None
            path.unlink(missing_ok=True)
    raise _busy(what, out, {})


def _take(fd: int, path: Path) -> None:
    """Write our pid into the lock we now hold, saying so when it names a run that was killed."""
    old = _holder(fd)
    pid = old.get("pid")
    if isinstance(pid, int) and pid != os.getpid():
        host = old.get("host")
        where = "" if host in (None, socket.gethostname()) else f" on {host}"
        print(f"layoutmvs: took over the lock left by a killed run (pid {pid}{where}): {path}", file=sys.stderr)
    os.ftruncate(fd, 0)
    os.lseek(fd, 0, os.SEEK_SET)
    os.write(fd, _body())


@contextmanager
def output_lock(out: str | os.PathLike[str], what: str = "--out", inside: bool = False) -> Iterator[Path]:
    """Hold the lock of the output ``out`` for the block (see the module docstring); yields the lock file.

    Args:
        out: the output folder or file.
        what: how the output is named in messages.
        inside: for a folder that persists (a tour folder): the lock is beside it when its parent can be
            written, else inside it.

    Raises:
        OutputBusyError: another process holds it.
    """
    out = Path(out)
    path = lock_path(out)
    if inside and out.is_dir() and not os.access(out.parent, os.W_OK):
        path = lock_path(out, inside=True)
    key = str(path)
    if key in _held:
        _held[key][1] += 1
        try:
            yield path
        finally:
            _held[key][1] -= 1
        return
    path.parent.mkdir(parents=True, exist_ok=True)
    fd = _acquire_flock(path, what, out) if fcntl is not None else _acquire_excl(path, what, out)
    _held[key] = [fd, 1]
    try:
        _take(fd, path)
        yield path
    finally:
        del _held[key]
        try:
            os.unlink(path)  # while we hold it: a run that opened it meanwhile sees another inode and retries
        except OSError:
            pass
        os.close(fd)


def is_locked(path: str | os.PathLike[str]) -> bool:
    """Whether a live process holds the lock file ``path`` (never creates it; a missing file is free)."""
    path = Path(path)
    if str(path) in _held:
        return True
    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NOFOLLOW", 0) | getattr(os, "O_NONBLOCK", 0))
    except OSError:
        return False
    try:
        if fcntl is None:  # pragma: no cover - Windows: the pid it names
            pid = _holder(fd).get("pid")
            return isinstance(pid, int) and not pid_gone(pid)
        try:
            fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
        except BlockingIOError:
            return True
        fcntl.flock(fd, fcntl.LOCK_UN)
        return False
    finally:
        os.close(fd)
