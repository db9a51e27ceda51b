"""The first bytes of a safetensors file, read before the library opens it.

A safetensors file starts with the little-endian ``uint64`` length of its JSON header, then the header
(``{...``), then the tensor data. Both readers of user-passed safetensors files (checkpoints and the
room-solve estimates cache) check this prefix first: a declared header longer than the file or than
their bound is refused with their own line, and a file that starts like a pickle or a zip
(``torch.save``) is named as such and never unpickled. See docs/design.md, "Checkpoints: what a file may build".
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

__all__ = ["SafetensorsPrefix", "read_prefix"]

#: How a ``torch.save`` file starts: a zip archive (torch >= 1.6) or a bare pickle.
PICKLE_MAGIC = (b"PK\x03\x04", b"\x80")


@dataclass(frozen=True)
class SafetensorsPrefix:
    """What the first 9 bytes of a file say.

    Attributes:
        header_bytes: the declared JSON header length (0 for a file under 8 bytes).
        file_bytes: the file's size.
        head: its first (up to) 9 bytes.
    """

    header_bytes: int
    file_bytes: int
    head: bytes

    @property
    def fits(self) -> bool:
        """The declared header lies inside the file."""
        return len(self.head) >= 8 and 8 + self.header_bytes <= self.file_bytes

    @property
    def plausible(self) -> bool:
        """It fits and starts like JSON: a safetensors file, whatever its first byte."""
        return self.fits and self.head[8:9] == b"{"

    @property
    def pickled(self) -> bool:
        """It starts like a ``torch.save`` file (zip or pickle) and is not a plausible safetensors file
        (a header length's first byte may be ``0x80``)."""
        return not self.plausible and self.head.startswith(PICKLE_MAGIC)


def read_prefix(path: str | os.PathLike[str]) -> SafetensorsPrefix:
    """Read the prefix of ``path`` (9 bytes and its size; the caller checks it is a regular file first)."""
    p = Path(path)
    with p.open("rb") as f:
        head = f.read(9)
    length = int.from_bytes(head[:8], "little") if len(head) >= 8 else 0
    return SafetensorsPrefix(header_bytes=length, file_bytes=p.stat().st_size, head=head)
