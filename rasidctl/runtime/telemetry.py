"""Per-tick telemetry: tuples on a queue, a writer thread, a CSV file that survives failures.

The control loop only calls :meth:`Recorder.put` (two integer comparisons
and ``SimpleQueue.put``); a daemon thread formats and writes the rows, so no
file I/O happens in the tick. The file:

* is created exclusively (:func:`rasidctl.files.writing.create_exclusive`:
  never over an existing file, never through a symlink, mode 0640);
* is flushed by the writer every :data:`FLUSH_INTERVAL`, so a SIGKILL loses
  at most that much wall time of rows plus the rows still queued
  (docs/reliability.md measures it);
* never stops the loop: a failing disk (ENOSPC, EIO, a file size limit) ends
  the writing, the rows that could not be written are counted as lost, and
  the run goes on (what is in the file ends at a row boundary: a partial
  write is cut back to the end of the last complete one); a writer that
  falls :data:`MAX_BACKLOG` rows behind
  drops new rows and counts them (a slow disk never grows memory without
  bound). :meth:`close` never raises, and :meth:`report` says what was lost.

Rows are :class:`rasidctl.tick.row.TickRow`; the CSV's columns are
:data:`rasidctl.tick.row.COLUMNS` in their order (the header their names),
each written as :func:`csv_fields` formats it; on the emulator the ground
truth is joined at the end (:mod:`rasidctl.runtime.truth_join`).

With a frame log (:mod:`rasidctl.runtime.framelog`, ``<name>.frames``), the
same queue and the same writer thread carry its records: the loop's raw
inputs for ``rasidctl replay``. It is flushed, and fails, like the CSV (a
failure ends its writing and is reported; the run goes on).
"""

from __future__ import annotations

import csv
import io
import os
import queue
import threading
import time
from pathlib import Path

from rasidctl.files.writing import create_exclusive
from rasidctl.runtime.framelog import header
from rasidctl.runtime.records import RecordEncoder
from rasidctl.runtime.truth_join import join_truth
from rasidctl.tick.row import COLUMNS, HEADER, TIME, TickRow

#: The writer flushes to the kernel at least this often while rows arrive [s].
FLUSH_INTERVAL = 0.1
#: ... or as soon as this many bytes of rows are formatted.
FLUSH_BYTES = 1 << 16
#: Rows queued but not yet written beyond which new rows are dropped (10 s at 1 kHz).
MAX_BACKLOG = 10_000
#: Frame-log records queued but not yet written beyond which the frame log ends (≈ 10 s at 1 kHz).
MAX_FRAME_BACKLOG = 20_000
_STOP = object()
#: the shortest round-trip text of a float, also for numpy's float64 (a float subclass)
_repr = float.__repr__


def _csv_fields_source() -> str:
    """:func:`csv_fields` written out from the columns: the time to the microsecond, a float as
    its shortest round-trip text, anything else as the csv module writes it."""
    fields = [f'f"{{{c.name}:.6f}}"' if c.kind == TIME else f"(_repr({c.name}) if isinstance({c.name}, float) "
              f"else {c.name})" for c in COLUMNS]
    return (f"def csv_fields(row):\n    {', '.join(HEADER)}, = row\n"
            f"    return [{', '.join(fields)}]\n")


_generated: dict = {"_repr": _repr}
exec(compile(_csv_fields_source(), "<rasidctl.runtime.telemetry csv_fields>", "exec"), _generated)  # noqa: S102
csv_fields = _generated["csv_fields"]
csv_fields.__doc__ = "A :class:`~rasidctl.tick.row.TickRow` as the CSV's fields (generated from its columns)."


def write_whole(fd: int, data: bytes, committed: int) -> str | None:
    """Write all of ``data`` at the end of ``fd`` (whose first ``committed`` bytes are
    whole records); on a failure (ENOSPC, EIO, EFBIG: a file size limit, EPIPE) cut the
    file back to ``committed`` and return why, else ``None``."""
    try:
        view = memoryview(data)
        while view:
            view = view[os.write(fd, view):]
        return None
    except OSError as exc:
        try:  # a partial write: cut back to the end of the last complete write (a record boundary)
            os.ftruncate(fd, committed)
        except OSError:
            pass
        return exc.strerror or str(exc)


class FrameCounts:
    """The frame-log records' side of the backlog bound and the loss accounting
    (:meth:`Recorder.put_frames`), whichever file holds them."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.queued = 0  # records handed to the writer (tick thread)
        self.taken = 0  # records the writer has taken off the queue (writer thread)
        self.stopped: str | None = None  # why no more records are taken (tick thread), if so
        self.records = 0  # records in the file
        self.buffered = 0  # records formatted, not yet written
        self.error: str | None = None

    def report(self) -> dict:
        out = {"path": str(self.path), "records": self.records, "lost_records": self.queued - self.records}
        if self.error or self.stopped:
            out["error"] = self.error or self.stopped
        return out


class _FrameSink(FrameCounts):
    """The frame log's file: records encoded into a buffer, written in whole records."""

    def __init__(self, path: Path, fd: int, meta: dict) -> None:
        super().__init__(path)
        self.fd = fd
        self.buffer = bytearray(header(meta))
        self.encode = RecordEncoder().encode
        self.committed = 0

    def flush(self) -> None:
        data, self.buffer = bytes(self.buffer), bytearray()
        records, self.buffered = self.buffered, 0
        if self.error is not None or not data:
            return
        failed = write_whole(self.fd, data, self.committed)
        if failed:
            self.error = f"frame log write failed after {self.records} records: {failed}"
            return
        self.records += records
        self.committed += len(data)

    def close(self) -> None:
        self.flush()
        try:
            os.close(self.fd)
        except OSError as exc:
            if self.error is None:
                self.error = f"frame log not closed: {exc.strerror or exc}"


class Recorder:
    """Writes telemetry rows (and the frame log's records) from a background thread.

    Parameters
    ----------
    path : str or Path
        The CSV to create (it must not exist).
    fd : int, optional
        An already created, empty file for ``path`` (a claimed
        ``--record-dir`` name); by default ``path`` is created here.
    frames : tuple, optional
        ``(path, fd or None, meta)``: also write the frame log ``path``
        (:mod:`rasidctl.runtime.framelog`) with the metadata ``meta``;
        ``fd`` as for the CSV.

    Raises
    ------
    RecordingError
        (exit 2) The file cannot be created; nothing has moved yet.
    """

    def __init__(self, path: str | Path, fd: int | None = None, frames: tuple | None = None) -> None:
        self.path = Path(path)
        self._fd = create_exclusive(self.path) if fd is None else fd
        self.frames: _FrameSink | None = None
        if frames is not None:
            frames_path, frames_fd, meta = frames
            frames_path = Path(frames_path)
            try:
                fd2 = create_exclusive(frames_path) if frames_fd is None else frames_fd
            except BaseException:
                os.close(self._fd)
                raise
            self.frames = _FrameSink(frames_path, fd2, meta)
        # rows are formatted into memory and written in whole lines (os.write),
        # so a SIGKILL never leaves half a row behind
        self._buffer = io.StringIO()
        self._writer = csv.writer(self._buffer)
        self._init_queue()
        self._writer.writerow(HEADER)
        self._flush()
        self._start()

    def _init_queue(self) -> None:
        """The queue and the counts every recorder keeps (before its first write)."""
        self._queue: queue.SimpleQueue = queue.SimpleQueue()
        self._put = self._queue.put
        self.queued = 0  # rows handed to the writer (tick thread)
        self.taken = 0  # rows the writer has taken off the queue (writer thread)
        self.rows = 0  # rows written to the file
        self._buffered = 0  # rows formatted but not yet written
        self._committed = 0  # bytes of whole rows in the file
        self.dropped = 0  # rows refused because the writer was MAX_BACKLOG behind
        self.error: str | None = None
        self.closed = False
        self.writer_cpu_s = 0.0  # CPU time of the writer thread (for the benchmark)

    def _start(self) -> None:
        self._thread = threading.Thread(target=self._run, name="telemetry", daemon=True)
        self._thread.start()

    def put(self, row: TickRow) -> None:
        """Queue one row (the tick's only telemetry cost)."""
        if self.queued - self.taken >= MAX_BACKLOG:
            self.dropped += 1
            return
        self.queued += 1
        self._put(row)

    def put_frames(self, record) -> None:
        """Queue one frame-log record (:mod:`rasidctl.runtime.records`).

        A writer :data:`MAX_FRAME_BACKLOG` records behind ends the frame log
        there (a log with a hole would replay wrongly; what is in the file
        still replays exactly up to its end), and the summary says so: a
        slow disk never grows memory without bound.
        """
        sink = self.frames
        if sink.stopped:
            return
        if sink.queued - sink.taken >= MAX_FRAME_BACKLOG:
            sink.stopped = (f"frame log ended after {sink.queued} records: the writer fell "
                            f"{MAX_FRAME_BACKLOG} records behind")
            return
        sink.queued += 1
        self._put(record)

    def put_event(self, kind: str, level: int, text: str, tick: int | None = None) -> None:
        """An event of the run (a stop's reason, from outside the tick): kept by the
        MCAP recording's ``/rasidctl/events``; the CSV has no place for it."""

    def _run(self) -> None:
        get, take = self._queue.get, self._take
        next_flush = time.monotonic() + FLUSH_INTERVAL
        cpu0 = time.thread_time()
        while True:
            try:
                row = get(timeout=max(next_flush - time.monotonic(), 0.0) if self._pending() else None)
            except queue.Empty:
                row = None
            if row is _STOP:
                break
            if row is not None:
                try:
                    take(row)
                except Exception as exc:  # a bug in the formatting: the writing ends, said; the queue drains
                    self._failed(f"telemetry writer failed: {type(exc).__name__}: {exc}")
            if self._pending() and (time.monotonic() >= next_flush or self._full()):
                self._flush()
                next_flush = time.monotonic() + FLUSH_INTERVAL
            self.writer_cpu_s = time.thread_time() - cpu0

    def _failed(self, text: str) -> None:
        """End the writing (every file of this recorder) with ``text`` as the reason."""
        self.error = self.error or text
        if self.frames is not None:
            self.frames.error = self.frames.error or text

    def _take(self, item) -> None:
        """Format one queued item (the writer thread): a tick row, or a frame-log record."""
        if type(item) is TickRow:
            self.taken += 1
            if self.error is None:
                self._writer.writerow(csv_fields(item))
                self._buffered += 1
        else:
            sink = self.frames
            sink.taken += 1
            if sink.error is None:
                sink.buffer += sink.encode(item)
                sink.buffered += 1

    def _full(self) -> bool:
        """Enough formatted to write before the flush interval is up."""
        return self._buffer.tell() >= FLUSH_BYTES or (self.frames is not None
                                                      and len(self.frames.buffer) >= FLUSH_BYTES)

    def _pending(self) -> int:
        """Rows or records formatted but not yet written."""
        return self._buffered or (self.frames is not None and self.frames.buffered)

    def _flush(self) -> None:
        """Write the formatted rows, whole lines only; a failure ends the writing."""
        if self.frames is not None:
            self.frames.flush()
        data = self._buffer.getvalue().encode("utf-8")
        self._buffer.seek(0)
        self._buffer.truncate()
        rows, self._buffered = self._buffered, 0
        if self.error is not None or not data:
            return
        failed = write_whole(self._fd, data, self._committed)
        if failed:
            self.error = f"telemetry write failed after {self.rows} rows: {failed}"
            return
        self.rows += rows
        self._committed += len(data)

    def close(self) -> None:
        """Drain, write and close; never raises; safe to call twice."""
        if self.closed:
            return
        self.closed = True
        if self._thread.is_alive():
            self._queue.put(_STOP)
            self._thread.join(timeout=30)
            if self._thread.is_alive():  # a hung disk: the writer still owns the buffer and the file
                self.error = self.error or f"telemetry writer did not finish within 30 s after {self.rows} rows"
                return
        self._finish_files()

    def _finish_files(self) -> None:
        """Write what is left and close the files (after the writer thread ended)."""
        self._flush()
        if self.frames is not None:
            self.frames.close()
        try:
            os.close(self._fd)
        except OSError as exc:
            if self.error is None:
                self.error = f"telemetry file not closed: {exc.strerror or exc}"

    def finish(self, truth: dict | None = None, reference_of=None, summary: dict | None = None) -> str | None:
        """Close at the run's end, with the emulator's ground truth (or ``None``):
        :func:`join_truth` adds it to the CSV. Returns why the truth is not in the
        recording, or ``None``. (``summary`` is for the MCAP recording's metadata.)"""
        self.close()
        if truth is None or self.error is not None:
            return None
        return join_truth(self.path, truth, reference_of)

    @property
    def lost(self) -> int:
        """Rows the run produced that are not in the file (a failure or the backlog)."""
        return self.queued + self.dropped - self.rows

    def report(self) -> dict:
        """For the run summary: what was written and what was lost, and why."""
        out = {"path": str(self.path), "rows": self.rows, "lost_rows": self.lost,
               "writer_cpu_s": round(self.writer_cpu_s, 4)}
        if self.dropped:
            out["dropped_backlog"] = self.dropped
        if self.error:
            out["error"] = self.error
        if self.frames is not None:
            out["frame_log"] = self.frames.report()
        return out
