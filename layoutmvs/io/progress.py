"""Progress for long loops: tqdm's bar on a terminal, plain lines elsewhere.

tqdm redraws its bar with carriage returns, which a log file or a notebook's captured stderr keeps as
one long line of overwritten bars. When the stream is not a terminal, :class:`Progress` writes one
plain line at each tenth of the way (and at the end) instead.
"""

from __future__ import annotations

import sys
import time
from typing import IO


class Progress:
    """Count ``total`` steps of ``desc``, shown as a bar on a terminal and as plain lines elsewhere.

    Args:
        total: the number of steps (>= 0).
        desc: what is counted, e.g. ``"generate"``.
        unit: the name of one step, e.g. ``"scene"``.
        enabled: ``False`` writes nothing.
        stream: where to write (default: ``sys.stderr`` at construction).
    """

    def __init__(self, total: int, desc: str, unit: str, enabled: bool = True, stream: IO[str] | None = None):
        if total < 0:
            raise ValueError(f"total: must be >= 0, got {total}")
        self.total, self.desc, self.unit = int(total), desc, unit
        self.n = 0
        self._stream = sys.stderr if stream is None else stream
        self._t0 = time.perf_counter()
        self._bar = None
        self._next_line = 1
        self._closed = not enabled
        isatty = getattr(self._stream, "isatty", None)
        if enabled and callable(isatty) and isatty():
            from tqdm import tqdm

            self._bar = tqdm(total=self.total, desc=desc, unit=unit, file=self._stream)

    def update(self, n: int = 1) -> None:
        """Count ``n`` more steps."""
        self.n += n
        if self._bar is not None:
            self._bar.update(n)
        elif not self._closed and self.total and self.n * 10 >= self._next_line * self.total and self.n < self.total:
            self._line()
            self._next_line = self.n * 10 // self.total + 1

    def close(self) -> None:
        """End the count: the bar is closed, or the last plain line written (once)."""
        if self._closed:
            return
        self._closed = True
        if self._bar is not None:
            self._bar.close()
        else:
            self._line()

    def _line(self) -> None:
        seconds = time.perf_counter() - self._t0
        self._stream.write(f"{self.desc}: {self.n}/{self.total} {self.unit}(s), {seconds:.1f} s\n")
        self._stream.flush()

    def __enter__(self) -> Progress:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
