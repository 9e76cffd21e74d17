"""The frame log: a daemon run's raw inputs, so that ``rasidctl replay`` can run them again.

Beside every recording's CSV the daemon writes ``<name>.frames`` (format in
``docs/recording.md``): the decoded frames each read of the serial port handed
to the control loop, in arrival order, with their receive time; the setpoints
the loop offered to the wire and how many left whole; and the events that
reach the loop from outside its frames (a signal's stop request, a link lost
or silent). Those are all of the loop's inputs, so replaying them through the
same :class:`rasidctl.runtime.loop.ControlLoop` (and its
:class:`rasidctl.tick.pipeline.TickPipeline`) gives the same setpoints bit for bit.

Layout::

    b"RASIDCTL-FRAMES 1\\n"
    one line of JSON (≤ MAX_META bytes): format, controller, trajectory, cycles,
        the effective configuration, rasidctl's version
    records: kind (1 byte) | length (u32 LE) | payload (≤ MAX_RECORD bytes)

======  ==========================================================================
kind    payload
======  ==========================================================================
``A``   the drive's HELLO_ACK, one frame (its units and limits)
``S``   the start: the first ENABLED SENSOR frame, then the one the motion check
        planned from, if any (frames)
``R``   a read: ``t_rx`` (f64 LE, monotonic seconds), then its frames
``P``   the setpoints of one tick offered in one write: ``written`` (u8: how
        many left whole), then the SETPOINT frames
``L``   the PLAN frames of one tick offered in one write (protocol 1.1), as ``P``
``Q``   a stop requested (a signal): the reason, UTF-8
``X``   the loop ended from outside its frames: JSON ``{cause, code, detail}``
======  ==========================================================================

"frames" are a sequence of ``length (u16 LE) | frame``, each frame in the wire
format of ``docs/protocol.md`` with its original sequence number (SETPOINTs:
sequence 0). The writer never blocks the tick: records are tuples on the
telemetry queue, encoded by the writer thread (:mod:`rasidctl.runtime.telemetry`).
"""

from __future__ import annotations

import json
import os
import stat
import struct
from pathlib import Path
from typing import Iterator

from firmware_protocol import Plan, ProtocolError, Setpoint, decode_frame, encode_frame
from firmware_protocol.framing import FrameEncoder

from rasidctl.errors import RecordingError

MAGIC = b"RASIDCTL-FRAMES 1\n"
FORMAT = 1
#: The metadata line is at most this long [bytes].
MAX_META = 1 << 20
#: A record's payload is at most this long [bytes] (a read is at most 64 KiB of wire bytes).
MAX_RECORD = 1 << 20
_HEAD = struct.Struct("<cI")
_LEN = struct.Struct("<H")
_T = struct.Struct("<d")
SUFFIX = ".frames"
KINDS = frozenset(b"ASRPLQX")


class FrameLogError(RecordingError):
    """A frame log that cannot be read: the file and what is wrong (exit 2)."""


def frames_path_for(csv_path: str | Path) -> Path:
    """The frame log beside a recording: ``run.csv`` → ``run.frames``."""
    path = Path(csv_path)
    return path.with_suffix(SUFFIX) if path.suffix else Path(str(path) + SUFFIX)


def metadata(version: str, law: str, trajectory: str, cycles: int | None, config_dict: dict) -> dict:
    """The metadata line of a run's frame log: what a replay rebuilds the run from
    (the format, the program's version, the law, the trajectory as given, the
    cycles and the effective configuration as plain data)."""
    return {"format": FORMAT, "rasidctl": version, "controller": law, "trajectory": trajectory,
            "cycles": cycles, "config": config_dict}


def header(meta: dict) -> bytes:
    """The file's first bytes: the magic line and the metadata line."""
    text = json.dumps(meta, separators=(",", ":"), allow_nan=False).encode()
    if len(text) > MAX_META:
        raise ValueError(f"frame log metadata of {len(text)} bytes exceeds {MAX_META}")
    return MAGIC + text + b"\n"


class RecordEncoder:
    """Turns the loop's tuples into records (in the writer thread)."""

    def __init__(self) -> None:
        self._setpoints = FrameEncoder()

    def encode(self, item: tuple) -> bytes:
        kind = item[0]
        if kind == "R":
            payload = _T.pack(item[1]) + _frames([encode_frame(f.message, f.seq) for f in item[2]])
        elif kind == "P":
            encode = self._setpoints.encode_values
            payload = bytes((item[1],)) + _frames([encode(Setpoint, v) for v in item[2]])
        elif kind == "L":
            encode = self._setpoints.encode_values
            payload = bytes((item[1],)) + _frames([encode(Plan, v) for v in item[2]])
        elif kind == "S":
            payload = _frames([encode_frame(m, 0) for m in item[1:] if m is not None])
        elif kind == "A":
            payload = _frames([encode_frame(item[1], 0)])
        elif kind == "Q":
            payload = str(item[1]).encode("utf-8", "replace")
        elif kind == "X":
            payload = json.dumps({"cause": item[1], "code": int(item[2]), "detail": item[3]}).encode()
        else:  # pragma: no cover - the loop only sends the kinds above
            raise ValueError(f"unknown frame log record {kind!r}")
        return _HEAD.pack(kind.encode(), len(payload)) + payload


def _frames(encoded: list) -> bytes:
    return b"".join(_LEN.pack(len(e)) + e for e in encoded)


# ------------------------------------------------------------------ reading

def parse_frames(payload: bytes, where: str) -> list:
    """The frames of a record's payload (``Frame(seq, message)``), each checked by the codec."""
    out = []
    pos, n = 0, len(payload)
    while pos < n:
        if pos + 2 > n:
            raise FrameLogError(f"{where}: a frame length is cut short")
        (length,) = _LEN.unpack_from(payload, pos)
        pos += 2
        if pos + length > n:
            raise FrameLogError(f"{where}: a frame of {length} bytes runs past its record")
        try:
            out.append(decode_frame(payload[pos:pos + length]))
        except ProtocolError as exc:
            raise FrameLogError(f"{where}: a frame does not decode: {exc}") from None
        pos += length
    return out


class FrameLogReader:
    """Reads a frame log, one record at a time (memory bounded by :data:`MAX_RECORD`).

    Raises
    ------
    FrameLogError
        (exit 2) Not a regular file, not a frame log, a malformed or truncated
        record (a run killed mid-write ends in a truncated record: everything
        before it is still read, and :attr:`truncated` says so).
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        try:
            fd = os.open(self.path, os.O_RDONLY | os.O_NONBLOCK)  # a FIFO must not block the open
        except OSError as exc:
            raise FrameLogError(f"{self.path}: cannot open: {exc.strerror or exc}") from None
        if not stat.S_ISREG(os.fstat(fd).st_mode):
            os.close(fd)
            raise FrameLogError(f"{self.path}: not a regular file")
        self._file = os.fdopen(fd, "rb")
        self.truncated = False
        if self._file.read(len(MAGIC)) != MAGIC:
            self.close()
            raise FrameLogError(f"{self.path}: not a rasidctl frame log (no {MAGIC.strip().decode()!r} line)")
        line = self._file.readline(MAX_META + 1)
        if not line.endswith(b"\n"):
            self.close()
            raise FrameLogError(f"{self.path}: the metadata line is missing or longer than {MAX_META} bytes")
        try:
            meta = json.loads(line)
        except ValueError as exc:
            self.close()
            raise FrameLogError(f"{self.path}: the metadata line is not JSON: {exc}") from None
        if not isinstance(meta, dict) or meta.get("format") != FORMAT:
            self.close()
            raise FrameLogError(f"{self.path}: metadata of format {FORMAT} expected")
        self.meta = meta

    def records(self) -> Iterator[tuple]:
        """``(kind, payload)`` for every complete record, in order."""
        read = self._file.read
        index = 0
        while True:
            head = read(_HEAD.size)
            if not head:
                return
            if len(head) < _HEAD.size:
                self.truncated = True
                return
            kind, length = _HEAD.unpack(head)
            index += 1
            if kind[0] not in KINDS:
                raise FrameLogError(f"{self.path}: record {index} has an unknown kind {kind!r}")
            if length > MAX_RECORD:
                raise FrameLogError(f"{self.path}: record {index} claims {length} bytes (at most {MAX_RECORD})")
            payload = read(length)
            if len(payload) < length:
                self.truncated = True
                return
            yield kind.decode(), payload

    def close(self) -> None:
        self._file.close()

    def __enter__(self) -> "FrameLogReader":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def t_rx_of(payload: bytes, where: str) -> tuple[float, bytes]:
    """A read record's receive time and its frames' bytes."""
    if len(payload) < _T.size:
        raise FrameLogError(f"{where}: a read record without its time")
    return _T.unpack_from(payload)[0], payload[_T.size:]
