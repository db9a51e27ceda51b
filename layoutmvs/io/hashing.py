"""Content hashes of input files: what a resumable run (``layoutmvs tour``, ``layoutmvs batch``) compares to
decide that an input did not change."""

from __future__ import annotations

import hashlib
import os

from layoutmvs.io.filekind import open_regular

__all__ = ["file_sha256"]


def file_sha256(path: str | os.PathLike[str], what: str = "file") -> str:
    """The SHA-256 of the file's bytes (hex), read in 1 MiB blocks; a FIFO, device or socket is refused
    unread (:func:`~layoutmvs.io.filekind.open_regular`, one line naming ``what`` and the path)."""
    h = hashlib.sha256()
    with open_regular(path, what) as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()
