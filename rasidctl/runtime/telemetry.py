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

Columns (:data:`HEADER`): every value of a row refers to the tick ``tick``
(the drive's counter) at ``t`` seconds after the first enabled sample,
except the ``cmd_*`` columns, which refer to ``cmd_tick`` — the tick the
command sent at ``tick`` acts (``tick + delay_ticks``):

``t, tick, phase, scored`` (1 on the ticks the summary scores: the
trajectory's, up to where a trip or a signal left it), ``x_d, v_d`` (the tip
reference at ``tick``; the controlled stop's while stopping), ``x1, x2, v1, v2`` (the estimate at ``tick``),
``force, force_mean`` (the force the drive applied at ``tick`` and over the
tick before it, as reported, N), ``encoder`` [m] (NaN if rejected),
``accel_raw`` [LSB], ``sensor_flags``, ``cmd_tick, cmd_x_d`` (the tip
reference the law was given), ``cmd_force`` (the law's force, clamped, N),
``cmd_setpoint`` (the PD target sent, m), ``delay_ticks``,
``reply_latency_us``, ``nis_encoder, nis_accel, nis_camera`` (the
estimator's normalised innovation squared ν²/s of each sensor's last
update: the encoder's and the accelerometer's at ``tick``, the last camera
frame's; about 1 on average when the filter is consistent); on the emulator, ``true_x1, true_x2, true_force`` at
``tick`` are joined at the end (:func:`join_truth`).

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

from rasidctl.errors import RecordingError
from rasidctl.runtime.framelog import RecordEncoder, header
from rasidctl.files.writing import create_exclusive

HEADER = (
    "t", "tick", "phase", "scored", "x_d", "v_d", "x1", "x2", "v1", "v2", "force", "force_mean",
    "encoder", "accel_raw", "sensor_flags", "cmd_tick", "cmd_x_d", "cmd_force", "cmd_setpoint",
    "delay_ticks", "reply_latency_us", "nis_encoder", "nis_accel", "nis_camera",
)
#: Ground-truth columns joined from the emulator's truth file at the end.
TRUTH_COLUMNS = ("true_x1", "true_x2", "true_force")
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

    def put(self, row: tuple) -> None:
        """Queue one row (the tick's only telemetry cost)."""
        if self.queued - self.taken >= MAX_BACKLOG:
            self.dropped += 1
            return
        self.queued += 1
        self._put(row)

    def put_frames(self, record: tuple) -> None:
        """Queue one frame-log record (``(kind, …)``, :class:`rasidctl.runtime.framelog.RecordEncoder`).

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

    def _take(self, row: tuple) -> None:
        """Format one queued item (the writer thread)."""
        if type(row[0]) is str:  # a frame-log record
            sink = self.frames
            sink.taken += 1
            if sink.error is None:
                sink.buffer += sink.encode(row)
                sink.buffered += 1
        else:
            self.taken += 1
            if self.error is None:
                self._writer.writerow([f"{row[0]:.6f}", row[1]]
                                      + [_repr(v) if isinstance(v, float) else v for v in row[2:]])
                self._buffered += 1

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


#: A gap of at most this many ticks between two rows is filled with truth-only rows.
MAX_FILLED_GAP = 1000


def join_truth(path: str | Path, truth: dict, reference_of=None) -> str | None:
    """Add the emulator's ground truth (``true_x1, true_x2, true_force``) to a recording.

    Each row gets the truth of its own ``tick``. A tick the host never saw
    (its SENSOR frame was lost, or came in a burst too old to answer), between
    two rows, before the first one since the run's start, or after the last
    one while still scored, gets a row of its own: the truth, and from
    ``reference_of(tick) -> (t, x_d, v_d, phase, scored) or None`` what the
    run's reference says of that tick (without it: ``t`` interpolated, the
    neighbours' phase and ``scored``, NaN reference); everything the host
    would have written is NaN. So the recording covers every tick the
    summary scores, and ``rasidctl plot`` scores exactly as the summary.
    The file is replaced atomically (a new file beside it, then
    ``os.replace``); a failure leaves it as it was. Returns the error text, or
    ``None``. Bounded: the run's length is bounded before it starts, and a
    gap is filled only up to :data:`MAX_FILLED_GAP` ticks.
    """
    path = Path(path)
    temp = path.with_name(f".{path.name}.truth-{os.getpid()}")
    try:
        with path.open(newline="", encoding="utf-8") as source:
            reader = csv.reader(source)
            header = next(reader, None)
            if header is None or not {"t", "tick", "phase", "scored", "x_d", "v_d"} <= set(header):
                return "recording has no header"
            out = io.StringIO()
            write_joined(csv.writer(out), header, reader, truth, reference_of)
        fd = create_exclusive(temp, "truth join")
        with os.fdopen(fd, "w", newline="", encoding="utf-8") as handle:
            handle.write(out.getvalue())
        os.replace(temp, path)
        return None
    except (OSError, ValueError, RecordingError) as exc:
        try:
            temp.unlink()
        except OSError:
            pass
        return getattr(exc, "strerror", None) or str(exc)


def write_joined(writer, header: list, rows, truth: dict, reference_of, max_rows: int | None = None) -> None:
    """The rows of a recording (text fields, as the CSV has them) with the truth joined,
    to a :func:`csv.writer` (:func:`join_truth`'s rule; the MCAP reader's too).

    ``max_rows`` bounds what a file someone else wrote can make of it (each gap
    fills up to :data:`MAX_FILLED_GAP` rows): beyond it, ``ValueError``.
    """
    if max_rows is not None:
        writer = _BoundedWriter(writer, max_rows)
    ticks = [int(t) for t in truth["tick"]]
    by_tick = {t: (x1, x2, f) for t, x1, x2, f in zip(ticks, truth["x1"], truth["x2"], truth["force"])}
    col = {name: i for i, name in enumerate(header)}
    writer.writerow(list(header) + list(TRUTH_COLUMNS))
    previous = None
    for row in rows:
        tick = int(row[col["tick"]])
        if previous is None and reference_of is not None:
            # ticks of the run before the first row (a burst at the start the loop did not answer)
            before = sorted((t for t in ticks if 0 < (tick - t) & 0xFFFFFFFF <= MAX_FILLED_GAP),
                            key=lambda t: (t - tick) & 0xFFFFFFFF)
            for early in before:
                if reference_of(early) is not None:
                    _filler(writer, early, 0.0, row, row, col, by_tick, reference_of, len(header))
        if previous is not None:
            first = int(previous[col["tick"]])
            gap = (tick - first) & 0xFFFFFFFF  # the drive's counter wraps
            if 1 < gap <= MAX_FILLED_GAP:
                for i in range(1, gap):
                    _filler(writer, (first + i) & 0xFFFFFFFF, i / gap, previous, row, col, by_tick,
                            reference_of, len(header))
        true = by_tick.get(tick)
        writer.writerow(row + ([_repr(float(v)) for v in true] if true else ["nan"] * 3))
        previous = row
    if previous is not None and reference_of is not None:  # scored ticks after the last row
        last = int(previous[col["tick"]])
        after = [t for t in ticks if 0 < (t - last) & 0xFFFFFFFF <= MAX_FILLED_GAP]
        for tick in after:
            known = reference_of(tick)
            if known is None or not known[4]:
                break
            _filler(writer, tick, 0.0, previous, previous, col, by_tick, reference_of, len(header))


class _BoundedWriter:
    """A :func:`csv.writer` that refuses more than ``limit`` rows."""

    def __init__(self, writer, limit: int) -> None:
        self._writer, self._left = writer, limit + 1  # (+1: the header)

    def writerow(self, row) -> None:
        self._left -= 1
        if self._left < 0:
            raise ValueError("the truth's ticks make more rows than a recording may hold")
        self._writer.writerow(row)


def _filler(writer, tick: int, fraction: float, previous: list, row: list, col: dict, by_tick: dict,
            reference_of, width: int) -> None:
    """A truth-only row for a tick the host never saw."""
    true = by_tick.get(tick)
    if true is None:
        return
    filler = ["nan"] * width
    filler[col["tick"]] = str(tick)
    known = reference_of(tick) if reference_of is not None else None
    if known is not None:
        t, x_d, v_d, phase, scored = known
        filler[col["t"]] = f"{t:.6f}"
        filler[col["x_d"]], filler[col["v_d"]] = _repr(float(x_d)), _repr(float(v_d))
        filler[col["phase"]], filler[col["scored"]] = str(phase), str(scored)
    else:
        t0, t1 = float(previous[col["t"]]), float(row[col["t"]])
        filler[col["t"]] = f"{t0 + (t1 - t0) * fraction:.6f}"
        filler[col["phase"]] = previous[col["phase"]]
        filler[col["scored"]] = "1" if previous[col["scored"]] == row[col["scored"]] == "1" else "0"
    writer.writerow(filler + [_repr(float(v)) for v in true])
