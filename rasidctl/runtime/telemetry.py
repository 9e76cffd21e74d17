"""Per-tick telemetry: tuples on a queue, a writer thread, a CSV file.

The control loop only calls :meth:`Recorder.put` (``queue.SimpleQueue.put``,
lock-free and cheap); a daemon thread formats and writes the rows, so no
file I/O happens in the tick.  :meth:`close` drains the queue and flushes,
and is called on every ending (normal, trip, signal), so the file is
complete and parseable after each of them.

Columns: the shared recording format of :mod:`rasidctl.recording` (``t``,
``tick``, ``x_d``, ``v_d``, ``x1``, ``x2``, ``v1``, ``v2`` — here the
*estimate* —, ``force``, ``setpoint``), then ``phase``, ``delay_ticks``,
``encoder``, ``accel_raw``, ``force_applied``, ``sensor_flags``,
``reply_latency_us``.
"""

from __future__ import annotations

import csv
import queue
import threading
from pathlib import Path

from rasidctl.recording import COLUMNS, RecordingError

EXTRA_COLUMNS = ("phase", "delay_ticks", "encoder", "accel_raw", "force_applied", "sensor_flags", "reply_latency_us")
HEADER = COLUMNS + EXTRA_COLUMNS
_STOP = object()


class Recorder:
    """Writes telemetry rows from a background thread."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        try:
            self._file = self.path.open("w", newline="", encoding="utf-8", buffering=1 << 16)
        except OSError as exc:
            raise RecordingError(f"cannot write {self.path}: {exc.strerror or exc}") from None
        self._writer = csv.writer(self._file)
        self._writer.writerow(HEADER)
        self._queue: queue.SimpleQueue = queue.SimpleQueue()
        self.put = self._queue.put
        self.rows = 0
        self.error: str | None = None
        self._thread = threading.Thread(target=self._run, name="telemetry", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        get, write = self._queue.get, self._writer.writerow
        while True:
            row = get()
            if row is _STOP:
                break
            if self.error is not None:
                continue
            try:
                write([f"{row[0]:.6f}", row[1]] + [repr(v) if isinstance(v, float) else v for v in row[2:]])
                self.rows += 1
            except OSError as exc:  # disk full, ...: keep the loop running, report at the end
                self.error = f"telemetry write failed after {self.rows} rows: {exc.strerror or exc}"

    def close(self) -> None:
        """Drain, flush and close; safe to call twice."""
        if self._thread.is_alive():
            self._queue.put(_STOP)
            self._thread.join(timeout=30)
        if not self._file.closed:
            try:
                self._file.flush()
            finally:
                self._file.close()
