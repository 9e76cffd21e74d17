"""The service's fault latch: set by a trip, an estop or a drive fault, cleared only by ``clear_fault``.

With a ``path`` (``<record-dir>/latched-fault``) the latch is kept on disk,
written atomically, so it survives a restart of the service; without one it
lives in memory. ``count`` says how many latches were set so far: an
operation that awaited something (a job's check, ``clear_fault``) compares
it before and after, and gives up if a new fault latched meanwhile.
"""

from __future__ import annotations

import os
from pathlib import Path

#: The latch file's name in ``--record-dir``.
LATCH_FILE = "latched-fault"
#: Characters of a latch file read back (it is ours, but a file is hostile until read).
MAX_LATCH_TEXT = 500


class FaultLatch:
    def __init__(self, path: Path | None) -> None:
        self.path = path
        self.reason: str | None = None
        self.count = 0
        if path is not None:
            self._restore()

    def _restore(self) -> None:
        try:
            text = self.path.read_text(encoding="utf-8", errors="replace")[:MAX_LATCH_TEXT].strip()
        except FileNotFoundError:
            return
        except OSError as exc:
            text = f"the latch file cannot be read ({exc.strerror or exc})"
        self.reason = f"{text or 'a fault'} (latched before a restart)"
        self.count += 1

    def set(self, reason: str) -> str | None:
        """Latch ``reason``; the problem if it could not be kept on disk, else ``None``."""
        self.reason = reason
        self.count += 1
        if self.path is None:
            return None
        tmp = self.path.with_suffix(".tmp")
        try:
            tmp.write_text(reason + "\n", encoding="utf-8")
            os.replace(tmp, self.path)
        except OSError as exc:
            return exc.strerror or str(exc)
        return None

    def clear(self) -> str | None:
        """Clear it; what was latched."""
        was, self.reason = self.reason, None
        if self.path is not None:
            try:
                self.path.unlink()
            except FileNotFoundError:
                pass
        return was
