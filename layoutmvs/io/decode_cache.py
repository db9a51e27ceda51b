"""Decoded panoramas kept for the next read of the same file: one decode per panorama per tour.

A tour reads each panorama several times in one process (adapt's labelling reconstruction, adapt's network
input, the reconstruction; docs/benchmarks.md, issue 34). :class:`DecodeCache` keeps the decoded arrays of the
files read last, keyed by the file's identity: its resolved path, device and inode, size, and modification and
change times in nanoseconds, and the reader's own arguments. A file rewritten since (a new size, mtime or
inode) is decoded again; a read that fails is not kept. Each read gets its own copy: a caller that changes its
array changes nothing the next one reads. The cache holds at most ``max_bytes`` (least recently read out
first), so a tour of large panoramas costs at most that much memory more.
"""

from __future__ import annotations

import os
import stat
import threading
from collections import OrderedDict
from collections.abc import Callable, Hashable
from pathlib import Path

import numpy as np

__all__ = ["DECODE_CACHE_BYTES", "DecodeCache", "file_identity"]

#: What the process-wide cache of :func:`~layoutmvs.io.images.read_rgb_panorama` holds at most: 256 MiB, about
#: 170 panoramas of 1024 x 512 or 40 of 2048 x 1024.
DECODE_CACHE_BYTES = 256 << 20


def file_identity(path: str | os.PathLike[str]) -> tuple[str, int, int, int, int, int] | None:
    """``(resolved path, device, inode, size, mtime_ns, ctime_ns)`` of a regular file, or ``None`` (no such file,
    not a regular file, or unreadable metadata): then the read is not cached."""
    try:
        resolved = Path(path).resolve()
        st = resolved.stat()
    except (OSError, RuntimeError):
        return None
    if not stat.S_ISREG(st.st_mode):
        return None
    return str(resolved), st.st_dev, st.st_ino, st.st_size, st.st_mtime_ns, st.st_ctime_ns


class DecodeCache:
    """A bounded least-recently-read cache of decoded arrays (see the module docstring).

    Args:
        max_bytes: the most the kept arrays may hold together; an array larger than that is never kept.
    """

    def __init__(self, max_bytes: int = DECODE_CACHE_BYTES) -> None:
        if max_bytes < 0:
            raise ValueError(f"max_bytes: expected >= 0, got {max_bytes}")
        self.max_bytes = int(max_bytes)
        self._items: OrderedDict[Hashable, np.ndarray] = OrderedDict()
        self._bytes = 0
        self._lock = threading.Lock()
        self.hits = 0
        self.misses = 0

    @property
    def nbytes(self) -> int:
        """What the kept arrays hold now."""
        return self._bytes

    def __len__(self) -> int:
        return len(self._items)

    def clear(self) -> None:
        """Forget every kept array (and the counts)."""
        with self._lock:
            self._items.clear()
            self._bytes = 0
            self.hits = self.misses = 0

    def read(self, path: str | os.PathLike[str], extra: Hashable, decode: Callable[[], np.ndarray]) -> np.ndarray:
        """``decode()``'s array for ``path`` read with the arguments ``extra``: a copy of the kept one when the file
        is unchanged since, else decoded now (and kept when it fits). Whatever ``decode`` raises is raised."""
        ident = file_identity(path)
        if ident is None or self.max_bytes == 0:
            return decode()
        key = (ident, extra)
        with self._lock:
            kept = self._items.get(key)
            if kept is not None:
                self._items.move_to_end(key)
                self.hits += 1
                return kept.copy()
            self.misses += 1
        arr = decode()
        if arr.nbytes <= self.max_bytes:
            with self._lock:
                if key not in self._items:
                    self._items[key] = arr.copy()
                    self._bytes += arr.nbytes
                while self._bytes > self.max_bytes:
                    _, old = self._items.popitem(last=False)
                    self._bytes -= old.nbytes
        return arr
