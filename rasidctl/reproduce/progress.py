"""The progress display of ``rasidctl reproduce``: one line per step on stderr.

On a terminal the running step is a live line (rewritten with ``\\r``) that
shows its sub-progress; when the step ends the line is replaced by its
final form, e.g. ``[4/10] Table 3 sweep (1 % grid) … 6.1 s``.  Elsewhere
(logs, CI) only the final lines are written.
"""

from __future__ import annotations

import sys
import time
from contextlib import contextmanager
from typing import Iterator, TextIO


class Progress:
    """Numbered steps with their wall time.

    Parameters
    ----------
    total : int
        Number of steps announced.
    stream : file, optional
        Where to write (default ``sys.stderr``).
    live : bool, optional
        Rewrite the running step's line; default: when ``stream`` is a terminal.
    """

    def __init__(self, total: int, stream: TextIO | None = None, live: bool | None = None) -> None:
        self.total = int(total)
        self.stream = sys.stderr if stream is None else stream
        self.live = self.stream.isatty() if live is None else bool(live)
        self.index = 0
        self.times: dict[str, float] = {}
        self._label = ""
        self._start = 0.0

    def _write(self, text: str) -> None:
        try:
            self.stream.write(text)
            self.stream.flush()
        except (OSError, ValueError):  # a closed or broken stderr must not stop the report
            pass

    def _prefix(self) -> str:
        return f"[{self.index}/{self.total}] {self._label} …"

    @contextmanager
    def step(self, label: str) -> Iterator["Progress"]:
        """Run one step; its final line carries the elapsed time [s]."""
        self.index += 1
        self._label = label
        self._start = time.monotonic()
        if self.live:
            self._write("\r\033[K" + self._prefix())
        try:
            yield self
        except BaseException:
            self._write(("\r\033[K" if self.live else "") + self._prefix() + " failed\n")
            raise
        elapsed = time.monotonic() - self._start
        self.times[label] = elapsed
        self._write(("\r\033[K" if self.live else "") + f"{self._prefix()} {elapsed:.1f} s\n")

    def update(self, detail: str) -> None:
        """Sub-progress of the running step (live line only)."""
        if self.live:
            elapsed = time.monotonic() - self._start
            self._write(f"\r\033[K{self._prefix()} {detail} ({elapsed:.1f} s)")

    def counter(self, total: int, what: str = "runs"):
        """A callback ``done(n)`` that shows ``n/total what``."""
        return lambda done: self.update(f"{done}/{total} {what}")
