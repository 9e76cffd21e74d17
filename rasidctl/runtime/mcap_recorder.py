"""The MCAP recording: the tick's rows and the frame log in one file, for Foxglove and PlotJuggler.

``rasidctl run --record run.mcap`` (by the extension; ``--record-format
mcap`` for ``--record-dir``) writes one MCAP file instead of the CSV and the
frame log, with the :mod:`mcap` library. The channels are those of
:mod:`rasidctl.runtime.channels`: one ``/rasidctl/tick`` message per tick,
every frame-log record on ``/rasidctl/frames`` (``rasidctl replay`` reads
them back exactly), each CAMERA and STATUS frame decoded, the events, and on
the emulator the ground truth. The frame log's metadata line is the
metadata record ``rasidctl.frame_log`` (written first, so it survives a
SIGKILL); the run's summary is ``rasidctl.summary``, written at the end.

It is a :class:`rasidctl.runtime.telemetry.Recorder` in everything that
protects the run: the tick only queues tuples; the writer thread encodes
them; every :data:`rasidctl.runtime.telemetry.FLUSH_INTERVAL` (or
:data:`rasidctl.runtime.telemetry.FLUSH_BYTES` of JSON) it closes an MCAP
chunk (zstd) and writes it whole with its message indexes, so a SIGKILL
loses at most that much and leaves a file that ends at a record boundary,
without its summary section (:mod:`rasidctl.runtime.mcap_read` reads such a
file to its end and says ``truncated``); a failing disk ends the writing,
cut back to the last whole write, and is reported; the same backlog bounds
drop rows (:data:`rasidctl.runtime.telemetry.MAX_BACKLOG`) and end the frame
records (:data:`rasidctl.runtime.telemetry.MAX_FRAME_BACKLOG`).

Message times (``log_time``, ns since the Unix epoch): until the first tick
the wall clock of each read's arrival; from the first tick on, the tick's
clock (the first tick at the wall time of its read, then ``t``), and every
other message the time of the last tick before it. In a lockstep run, which
is faster than real time, the file's time axis is the drive's, as plotted.
"""

from __future__ import annotations

import base64
import json
import os
import time
from pathlib import Path
from typing import NamedTuple

from mcap.writer import CompressionType, Writer

from firmware_protocol import Camera, Fault, FaultCode, HelloAck, Status, describe_code, tick_delta

from rasidctl.runtime import channels
from rasidctl.runtime.channels import PHASE_NAMES, encode, encode_tick, json_number, log_message
from rasidctl.runtime.framelog import header
from rasidctl.runtime.records import KIND_OF, DriveAnnounced, EndedFromOutside, Read, RecordEncoder, Started, StopRequested
from rasidctl.runtime.telemetry import FLUSH_BYTES, FrameCounts, Recorder, write_whole
from rasidctl.files.writing import create_exclusive
from rasidctl.tick.row import TickRow

#: The MCAP profile (none of the well-known ones: JSON channels of our own schemas).
PROFILE = ""
#: Events queued per run beyond which more are not kept (they come at most a few a run).
MAX_EVENTS = 1000
_META = "rasidctl.frame_log"
_SUMMARY = "rasidctl.summary"


class Event(NamedTuple):
    """An event of the run for ``/rasidctl/events`` (a stop's reason, from outside the tick)."""

    kind: str
    level: int
    text: str
    tick: int | None


class _Stream:
    """What the MCAP writer writes to: memory, taken in whole writes by the flush."""

    def __init__(self) -> None:
        self.data = bytearray()
        self.position = 0

    def write(self, data) -> int:
        self.data += data
        self.position += len(data)
        return len(data)

    def tell(self) -> int:
        return self.position

    def flush(self) -> None:
        pass

    def take(self) -> bytes:
        data, self.data = bytes(self.data), bytearray()
        return data


class McapRecorder(Recorder):
    """Writes the run to one MCAP file from a background thread.

    Parameters
    ----------
    path : str or Path
        The ``.mcap`` file to create (it must not exist).
    fd : int, optional
        An already created, empty file for ``path`` (a claimed ``--record-dir``
        name); by default ``path`` is created here.
    meta : dict
        The frame log's metadata (:func:`rasidctl.runtime.framelog.metadata`).
    force_limit : float, optional
        The amplifier's force limit [N], carried in every tick message.

    Raises
    ------
    RecordingError
        (exit 2) The file cannot be created; nothing has moved yet.
    """

    def __init__(self, path: str | Path, fd: int | None = None, meta: dict | None = None,
                 force_limit: float | None = None) -> None:
        self.path = Path(path)
        header(meta or {})  # the frame log's bound on the metadata (ValueError beyond it)
        self._fd = create_exclusive(self.path) if fd is None else fd
        self.frames = FrameCounts(self.path)
        self._init_queue()
        self.force_limit = force_limit
        self._stream = _Stream()
        self._mcap = Writer(self._stream, chunk_size=1 << 20, compression=CompressionType.ZSTD)
        self._mcap.start(profile=PROFILE, library="rasidctl")
        self._mcap.add_metadata(_META, {"meta": json.dumps(meta or {}, separators=(",", ":"))})
        self._channel = {}
        for topic, (name, _schema) in channels.SCHEMAS.items():
            schema_id = self._mcap.register_schema(name=name, encoding="jsonschema",
                                                   data=channels.schema_bytes(topic))
            self._channel[topic] = self._mcap.register_channel(topic=topic, message_encoding="json",
                                                               schema_id=schema_id)
        self._record_payload = RecordEncoder().payload
        self._sequence = {topic: 0 for topic in self._channel}
        self._wall0 = time.time_ns()
        self._mono0 = time.monotonic()
        self._now = self._wall0  # the time of the next message [ns]
        self._anchor: int | None = None  # the tick clock's origin [ns], from the first row on
        self._first: tuple | None = None  # (tick, t) of the first row
        self._phase: int | None = None
        self._last_tick: int | None = None
        self._tick_rate = 1000.0
        self._pending_bytes = 0
        self.events = 0
        self._flush()
        self._start()

    # ------------------------------------------------------------ tick thread

    def put_event(self, kind: str, level: int, text: str, tick: int | None = None) -> None:
        if self.events >= MAX_EVENTS or self.closed:
            return
        self.events += 1
        self._put(Event(kind, level, text, tick))

    # ---------------------------------------------------------- writer thread

    def _message(self, topic: str, message: dict | bytes) -> None:
        data = message if type(message) is bytes else encode(message)
        sequence = self._sequence[topic] = self._sequence[topic] + 1
        self._mcap.add_message(self._channel[topic], log_time=self._now, data=data, publish_time=self._now,
                               sequence=sequence)
        self._pending_bytes += len(data)

    def _event(self, level: int, kind: str, text: str, tick: int | None = None) -> None:
        self._message(channels.EVENTS, log_message(self._now, level, kind, text, tick))

    def _take(self, item) -> None:
        kind = type(item)
        if kind is TickRow:
            self.taken += 1
            if self.error is None:
                self._row(item)
                self._buffered += 1
            return
        if kind is Event:
            if self.error is None:
                self._event(item.level, item.kind, item.text, item.tick)
            return
        sink = self.frames
        sink.taken += 1
        if self.error is not None:
            return
        if kind is Read and self._anchor is None:
            self._now = max(self._now, self._wall0 + int((item.t_rx - self._mono0) * 1e9))
        letter = KIND_OF[kind]
        payload = self._record_payload(item)
        # {"kind": "R", "data": "<base64>"}: the text at once (a kind letter and base64 need no escape)
        self._message(channels.FRAMES, b'{"kind":"' + letter.encode() + b'","data":"' + base64.b64encode(payload)
                      + b'"}')
        sink.buffered += 1
        self._decoded(item)

    def _row(self, row: TickRow) -> None:
        t = row.t
        if self._anchor is None:
            self._anchor = self._now - int(round(t * 1e9))
            self._first = (row.tick, t)
        self._now = max(self._now, self._anchor + int(round(t * 1e9)))
        self._last_tick = row.tick
        if row.phase != self._phase:
            self._phase = row.phase
            self._event(channels.INFO, "phase", f"phase {PHASE_NAMES[row.phase]}", row.tick)
        self._message(channels.TICK, encode_tick(row, self.force_limit))

    def _decoded(self, item) -> None:
        """What the viewers get from a frame-log record besides its bytes."""
        kind = type(item)
        if kind is Read:
            for frame in item.frames:
                message = frame.message
                if isinstance(message, Camera):
                    self._message(channels.CAMERA, {
                        "capture_tick": message.capture_tick, "received_tick": self._last_tick,
                        "tip": message.tip_um * 1e-6, "quality": message.quality,
                        "frame_index": message.frame_index})
                elif isinstance(message, Status):
                    self._message(channels.DRIVE_STATUS, {
                        name: getattr(message, name) for name in channels.SCHEMAS[channels.DRIVE_STATUS][1]
                        ["properties"]})
                elif isinstance(message, Fault):
                    detail = message.detail.rstrip("\0") if isinstance(message.detail, str) else ""
                    self._event(channels.ERROR, "fault", f"drive fault {describe_code(FaultCode, message.code)}"
                                + (f": {detail}" if detail else ""), message.tick)
        elif kind is DriveAnnounced and isinstance(item.ack, HelloAck):
            ack = item.ack
            self._tick_rate = float(ack.tick_rate_hz) or 1000.0
            self._event(channels.INFO, "drive", f"drive {ack.device_name} (serial {ack.device_serial}), "
                        f"protocol {ack.version_major}.{ack.version_minor}, {ack.tick_rate_hz} Hz")
        elif kind is Started:
            self._event(channels.INFO, "enabled", "drive enabled: the run starts")
        elif kind is StopRequested:
            self._event(channels.WARNING, "signal", f"stop requested by {item.reason}")
        elif kind is EndedFromOutside:
            self._event(channels.ERROR, "trip", f"{item.cause}: {item.detail}")

    def _pending(self) -> int:
        return self._buffered or self.frames.buffered or self._pending_bytes

    def _full(self) -> bool:
        return self._pending_bytes >= FLUSH_BYTES

    def _flush(self) -> None:
        """Close the chunk and write it whole; a failure ends the writing."""
        if self.error is not None:
            return
        self._mcap.flush()
        self._write(self._stream.take())

    def _write(self, data: bytes) -> bool:
        rows, self._buffered = self._buffered, 0
        records, self.frames.buffered = self.frames.buffered, 0
        self._pending_bytes = 0
        if self.error is not None:
            return False
        if not data:
            return True
        failed = write_whole(self._fd, data, self._committed)
        if failed:
            self.error = f"telemetry write failed after {self.rows} rows: {failed}"
            self.frames.error = f"frame log write failed after {self.frames.records} records: {failed}"
            return False
        self.rows += rows
        self.frames.records += records
        self._committed += len(data)
        return True

    # ------------------------------------------------------------------ end

    def finish(self, truth: dict | None = None, reference_of=None, summary: dict | None = None) -> None:
        """Close with the truth and the summary inside the file; a failure writing them is the
        recording's ``error`` (in :meth:`report`), so there is nothing to return."""
        self._truth, self._reference_of, self._summary = truth, reference_of, summary
        self.close()

    _truth = _reference_of = _summary = None

    def _finish_files(self) -> None:
        """After the writer thread: the truth, the summary, the MCAP summary section; close."""
        self._flush()  # the run's rows first: whatever follows cannot cost them
        if self.error is None:
            try:
                if self._truth is not None:
                    self._write_truth(self._truth, self._reference_of)
                if self._summary is not None:
                    self._mcap.add_metadata(_SUMMARY, {"json": json.dumps(
                        {k: v for k, v in self._summary.items() if k != "telemetry"}, default=str)})
                summary = self._summary or {}
                code = summary.get("exit_code")
                self._event(channels.INFO if code in (0, None) else channels.ERROR, "end",
                            f"run ended: {summary.get('exit_reason', 'unknown')}"
                            + (f" (exit {code})" if code is not None else ""))
                self._mcap.finish()
                self._write(self._stream.take())
            except Exception as exc:  # a bug (the rows are written already): reported, never raised
                self._failed(f"telemetry not finished: {type(exc).__name__}: {exc}")
        try:
            os.close(self._fd)
        except OSError as exc:
            if self.error is None:
                self.error = f"telemetry file not closed: {exc.strerror or exc}"

    def _write_truth(self, truth: dict, reference_of) -> None:
        """One ``/rasidctl/truth`` message per tick of the emulator's truth, with the
        run's reference of that tick (for the ticks the host never saw)."""
        for tick, x1, x2, force in zip(truth["tick"], truth["x1"], truth["x2"], truth["force"]):
            tick = int(tick)
            known = reference_of(tick) if reference_of is not None else None
            n = json_number
            message = {"tick": tick, "x1": n(float(x1)), "x2": n(float(x2)), "force": n(float(force)), "t": None,
                       "x_d": None, "v_d": None, "phase": None, "scored": None}
            if known is not None:
                t, x_d, v_d, phase, scored = known
                message.update(t=float(f"{t:.6f}"), x_d=n(float(x_d)), v_d=n(float(v_d)),
                               phase=PHASE_NAMES[phase], scored=int(scored))
            elif self._first is not None:  # before the run: its place on the tick clock all the same
                first_tick, first_t = self._first
                t = first_t + tick_delta(tick, first_tick) / self._tick_rate
            else:
                t = None
            if t is not None and self._anchor is not None:
                self._now = self._anchor + int(round(t * 1e9))
            self._message(channels.TRUTH, message)
            if self._pending_bytes >= FLUSH_BYTES:
                self._flush()
