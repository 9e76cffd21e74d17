"""The frame log's records: every input of the control loop, one typed record each, declared once.

The loop (and the daemon, for the drive's HELLO_ACK) hands each record to
the recorder's queue as it happens; the writer thread encodes it
(:func:`encode`, the layout of ``docs/recording.md``), into a ``.frames``
file or an MCAP recording's ``/rasidctl/frames`` channel; both readers give
the bytes back, and :func:`decode` makes the same record of them, checked.
``replay`` and ``identify`` read nothing else.

=========  ====================  ================================================
kind       record                payload
=========  ====================  ================================================
``A``      :class:`DriveAnnounced`  the drive's HELLO_ACK, one frame (its units and limits)
``S``      :class:`Started`      the first ENABLED SENSOR frame, then the one the motion
                                 check planned from, if any (frames)
``R``      :class:`Read`         ``t_rx`` (f64 LE, monotonic seconds), then the read's frames
``P``      :class:`SetpointsWritten`  ``written`` (u8: how many left whole), then the
                                 SETPOINT frames of one tick's write
``L``      :class:`PlanWritten`  as ``P``, the PLAN frames of one write (protocol 1.1)
``Q``      :class:`StopRequested`  the reason a stop was requested (a signal), UTF-8
``X``      :class:`EndedFromOutside`  JSON ``{cause, code, detail}``: the loop ended
                                 from outside its frames (a silent or vanished link)
=========  ====================  ================================================

"frames" are a sequence of ``length (u16 LE) | frame``, each frame in the wire
format of ``docs/protocol.md`` with its original sequence number (the
host's SETPOINT and PLAN frames: sequence 0). A written frame is kept as its
wire values (what ``FrameEncoder.encode_values`` takes), both when the loop
offers it and when it is read back, so a replay compares like with like.
"""

from __future__ import annotations

import json
import struct
from typing import NamedTuple

from firmware_protocol import HelloAck, Plan, ProtocolError, Sensor, Setpoint, decode_frame, encode_frame
from firmware_protocol.framing import FrameEncoder

from rasidctl.errors import RecordingError

#: A record's head: kind (1 byte) | payload length (u32 LE).
HEAD = struct.Struct("<cI")
_LEN = struct.Struct("<H")
_T = struct.Struct("<d")
#: A record's payload is at most this long [bytes] (a read is at most 64 KiB of wire bytes).
MAX_RECORD = 1 << 20
#: Longest stop reason and trip texts kept from a record [characters].
MAX_REASON, MAX_CAUSE, MAX_DETAIL = 200, 80, 500


class FrameLogError(RecordingError):
    """A frame log that cannot be read: the file and what is wrong (exit 2)."""


class DriveAnnounced(NamedTuple):
    """``A``: the drive's HELLO_ACK (its units and limits, for a replay)."""

    ack: HelloAck


class Started(NamedTuple):
    """``S``: the loop started at ``first``; ``checked`` is the frame the motion check planned from."""

    first: Sensor
    checked: Sensor | None


class Read(NamedTuple):
    """``R``: one read's frames (:class:`firmware_protocol.Frame`), received at ``t_rx`` [s, monotonic]."""

    t_rx: float
    frames: list


class SetpointsWritten(NamedTuple):
    """``P``: one write's SETPOINT frames (wire values), of which the first ``written`` left whole."""

    written: int
    values: tuple


class PlanWritten(NamedTuple):
    """``L``: one write's PLAN frames (wire values), of which the first ``written`` left whole."""

    written: int
    values: tuple


class StopRequested(NamedTuple):
    """``Q``: a controlled stop was requested for ``reason`` (a signal's name, the service's stop)."""

    reason: str


class EndedFromOutside(NamedTuple):
    """``X``: the loop ended from outside its frames (a silent or vanished link)."""

    cause: str
    code: int
    detail: str


#: Kind letter → record class (the file's order of declaration).
KINDS: dict[str, type] = {"A": DriveAnnounced, "S": Started, "R": Read, "P": SetpointsWritten, "L": PlanWritten,
                          "Q": StopRequested, "X": EndedFromOutside}
#: Record class → kind letter.
KIND_OF: dict[type, str] = {cls: kind for kind, cls in KINDS.items()}
#: The kind letters, as the byte values a file holds.
KIND_BYTES = frozenset(kind.encode()[0] for kind in KINDS)
#: The message class of each write record's frames.
WRITTEN_CLASS = {SetpointsWritten: Setpoint, PlanWritten: Plan}


class RecordEncoder:
    """Turns records into their bytes (in the writer thread): ``kind | length | payload``."""

    def __init__(self) -> None:
        self._written = FrameEncoder().encode_values

    def payload(self, record) -> bytes:
        """The record's payload (without its head)."""
        kind = type(record)
        if kind is Read:
            return _T.pack(record.t_rx) + _frames([encode_frame(f.message, f.seq) for f in record.frames])
        if kind is SetpointsWritten or kind is PlanWritten:
            cls, encode = WRITTEN_CLASS[kind], self._written
            return bytes((record.written,)) + _frames([encode(cls, v) for v in record.values])
        if kind is Started:
            return _frames([encode_frame(m, 0) for m in record if m is not None])
        if kind is DriveAnnounced:
            return _frames([encode_frame(record.ack, 0)])
        if kind is StopRequested:
            return str(record.reason).encode("utf-8", "replace")
        if kind is EndedFromOutside:
            return json.dumps({"cause": record.cause, "code": int(record.code), "detail": record.detail}).encode()
        raise TypeError(f"not a frame log record: {kind.__name__}")  # pragma: no cover - the loop sends only these

    def encode(self, record) -> bytes:
        payload = self.payload(record)
        return HEAD.pack(KIND_OF[type(record)].encode(), len(payload)) + payload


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


def _messages(payload: bytes, where: str, cls, low: int, high: int) -> list:
    messages = [f.message for f in parse_frames(payload, where)]
    if not low <= len(messages) <= high or not all(type(m) is cls for m in messages):
        count = f"{low}" if low == high else f"{low} or {high}"
        raise FrameLogError(f"{where}: the record holds {len(messages)} frames, not {count} {cls.NAME}")
    return messages


def _ended(payload: bytes, where: str) -> EndedFromOutside:
    try:
        value = json.loads(payload)
        cause, code, detail = value["cause"], int(value["code"]), value["detail"]
    except (ValueError, KeyError, TypeError, RecursionError):
        raise FrameLogError(f"{where}: a malformed trip record") from None
    if not (isinstance(cause, str) and isinstance(detail, str) and 0 <= code < 256):
        raise FrameLogError(f"{where}: a malformed trip record")
    return EndedFromOutside(cause[:MAX_CAUSE], code, detail[:MAX_DETAIL])


def decode(kind: str, payload: bytes, where: str):
    """The record of ``kind`` whose bytes are ``payload``, checked (``where`` names it in errors).

    Raises
    ------
    FrameLogError
        (exit 2) An unknown kind, a frame that does not decode, or a record
        that is not what its kind says.
    """
    if kind == "R":
        if len(payload) < _T.size:
            raise FrameLogError(f"{where}: a read record without its time")
        return Read(_T.unpack_from(payload)[0], parse_frames(payload[_T.size:], where))
    if kind == "P" or kind == "L":
        if not payload:
            raise FrameLogError(f"{where}: a {'setpoint' if kind == 'P' else 'plan'} record without its count")
        record = KINDS[kind]
        cls = WRITTEN_CLASS[record]
        frames = [f.message for f in parse_frames(payload[1:], where)]
        if not all(type(m) is cls for m in frames):
            raise FrameLogError(f"{where}: a {kind} record holds a frame that is not {cls.NAME}")
        return record(payload[0], tuple(m.wire_values() for m in frames))
    if kind == "A":
        (ack,) = _messages(payload, where, HelloAck, 1, 1)
        return DriveAnnounced(ack)
    if kind == "S":
        messages = _messages(payload, where, Sensor, 1, 2)
        return Started(messages[0], messages[1] if len(messages) == 2 else None)
    if kind == "Q":
        return StopRequested(payload.decode("utf-8", "replace")[:MAX_REASON])
    if kind == "X":
        return _ended(payload, where)
    raise FrameLogError(f"{where}: an unknown record kind {kind!r}")
