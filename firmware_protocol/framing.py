"""Frames: encode one, decode a stream.

Frame layout (docs/protocol.md §3)::

     0      1      2      3      4      5      6 ...           6+LEN  7+LEN
   +------+------+------+------+------+------+---------------+------+------+
   | 0xA5 | 0x5A | LEN  | TYPE |  SEQ (LE)   | PAYLOAD (LEN) |  CRC (LE)   |
   +------+------+------+------+------+------+---------------+------+------+
   |<---------- CRC-16/CCITT-FALSE over bytes 0 .. 5+LEN --->|

The streaming :class:`FrameDecoder` accepts a candidate at a sync pair only if

1. TYPE is not 0x00/0xFF (and, if the decoder is given a direction, is a type
   id of that direction);
2. LEN equals the payload size of TYPE if TYPE is known, else LEN <= 64;
3. the CRC matches.

A candidate failing 1-2 is dropped at once; one failing 3 after its bytes
have arrived. Either way the scan resumes one byte after its sync, so an
intact frame that follows garbage is never lost, and is delivered at the
latest once 72 bytes (the largest frame) counted from its own first byte have
arrived -- "resynchronised within one frame of clean bytes". Between calls
the decoder keeps fewer than 72 bytes.
"""

from __future__ import annotations

from binascii import crc_hqx
from dataclasses import asdict, dataclass
from typing import NamedTuple

from .codes import Direction
from .constants import (CRC_SIZE, HEADER_SIZE, INVALID_TYPE_IDS, MAX_PAYLOAD,
                        OVERHEAD, SYNC, SYNC0, SYNC1)
from .crc import CRC16_INIT
from .errors import DecodeError, EncodeError
from .message_base import REGISTRY, Message, encode_error
from .sequence import SequenceCounter, SequenceTracker

__all__ = ["Frame", "encode_frame", "decode_frame", "FrameEncoder",
           "FrameDecoder", "DecoderStats"]


class Frame(NamedTuple):
    """One decoded frame: its sequence number and message (a 2-tuple, cheap
    to keep in a post-mortem ring)."""

    seq: int
    message: Message


def encode_frame(msg: Message, seq: int) -> bytes:
    """Complete frame bytes for a message.

    Parameters
    ----------
    msg : Message
        Any registered message instance.
    seq : int
        Sequence number, 0 ... 65535.

    Returns
    -------
    bytes
        ``len == msg.SIZE + 8``.

    Raises
    ------
    EncodeError
        ``seq`` or a field out of range.
    """
    cls = type(msg)
    try:
        body = cls.FRAME_STRUCT.pack(SYNC0, SYNC1, cls.SIZE, cls.TYPE_ID, seq,
                                     *cls._values(msg))
    except Exception as exc:  # struct.error, OverflowError, TypeError
        if isinstance(exc, EncodeError):
            raise
        if not (isinstance(seq, int) and 0 <= seq <= 0xFFFF):
            raise EncodeError(f"sequence number {seq!r} does not fit uint16") from None
        raise encode_error(msg, exc) from None
    crc = crc_hqx(body, CRC16_INIT)
    return body + bytes((crc & 0xFF, crc >> 8))


def decode_frame(data: bytes) -> Frame:
    """Decode exactly one complete frame (strict, for tests and tools).

    Raises
    ------
    DecodeError
        Bad sync, length, CRC, unknown type, or bytes left over.
    """
    data = bytes(data)
    if len(data) < OVERHEAD or data[:2] != SYNC:
        raise DecodeError("not a frame: missing sync or too short")
    length, type_id = data[2], data[3]
    if len(data) != length + OVERHEAD:
        raise DecodeError(f"frame of {len(data)} bytes but LEN says {length}")
    crc = crc_hqx(data[:-CRC_SIZE], CRC16_INIT)
    if crc != data[-2] | data[-1] << 8:
        raise DecodeError(f"CRC mismatch: computed {crc:#06x}, "
                          f"frame has {data[-2] | data[-1] << 8:#06x}")
    cls = REGISTRY.get(type_id)
    if cls is None:
        raise DecodeError(f"unknown message type 0x{type_id:02X}")
    return Frame(data[4] | data[5] << 8, cls.decode(data[HEADER_SIZE:-CRC_SIZE]))


class FrameEncoder:
    """Sender: frames messages with this direction's running sequence number.

    Parameters
    ----------
    start_seq : int, optional
        First sequence number (default 0).

    Attributes
    ----------
    frames_out, bytes_out : int
        Totals sent through :meth:`encode`.
    """

    __slots__ = ("counter", "frames_out", "bytes_out")

    def __init__(self, start_seq: int = 0) -> None:
        self.counter = SequenceCounter(start_seq)
        self.frames_out = 0
        self.bytes_out = 0

    def encode(self, msg: Message) -> bytes:
        """Frame ``msg`` with the next sequence number (advanced only on success)."""
        frame = encode_frame(msg, self.counter.value)
        self.counter.next()
        self.frames_out += 1
        self.bytes_out += len(frame)
        return frame

    def encode_values(self, cls: type, values: tuple) -> bytes:
        """Frame a message given as its class and wire values, without
        building the message object (the 1 kHz host path: about a third of
        :meth:`encode`'s cost).

        Parameters
        ----------
        cls : type
            A registered message class, e.g. ``Setpoint``.
        values : tuple
            Its fields in wire order (``cls.FIELDS``), device units.

        Raises
        ------
        EncodeError
            A value does not fit its wire type (named, as by :meth:`encode`).
        """
        counter = self.counter
        seq = counter.value
        try:
            body = cls.FRAME_STRUCT.pack(SYNC0, SYNC1, cls.SIZE, cls.TYPE_ID, seq, *values)
        except Exception:  # struct.error, OverflowError, TypeError: name the field
            return self.encode(cls.from_wire_values(values))
        crc = crc_hqx(body, CRC16_INIT)
        counter.value = (seq + 1) & 0xFFFF  # SequenceCounter.next(), inlined
        self.frames_out += 1
        self.bytes_out += len(body) + CRC_SIZE
        return body + bytes((crc & 0xFF, crc >> 8))


@dataclass(frozen=True)
class DecoderStats:
    """Snapshot of a :class:`FrameDecoder`'s counters (all cumulative).

    Attributes
    ----------
    bytes_in : int
        Bytes fed; always ``bytes_valid + bytes_invalid + buffered``.
    bytes_valid : int
        Bytes inside frames that passed the CRC (known or unknown type).
    frames : int
        Frames of known type delivered.
    bytes_invalid : int
        Bytes discarded as not part of any valid frame (garbage, rejected
        candidates, bytes dropped by :meth:`FrameDecoder.reset`).
    header_errors : int
        Sync pairs rejected on TYPE/LEN alone.
    crc_errors : int
        Candidates whose CRC did not match.
    unknown_types : int
        Valid frames (CRC ok) of a type this version does not know; skipped.
    decode_errors : int
        Valid frames whose payload could not be turned into a message
        (should stay 0; a safety net so ``feed`` cannot raise).
    seq_gaps, frames_lost, seq_duplicates, seq_late, seq_resyncs : int
        From the decoder's :class:`SequenceTracker` (all valid frames count).
    buffered : int
        Bytes held for an incomplete frame right now.
    """

    bytes_in: int
    bytes_valid: int
    frames: int
    bytes_invalid: int
    header_errors: int
    crc_errors: int
    unknown_types: int
    decode_errors: int
    seq_gaps: int
    frames_lost: int
    seq_duplicates: int
    seq_late: int
    seq_resyncs: int
    buffered: int

    def as_dict(self) -> dict[str, int]:
        """Counters as a plain dict (for the once-a-second stats log line)."""
        return asdict(self)


_UNKNOWN = -1   # length table: type not known, any LEN <= MAX_PAYLOAD
_INVALID = -2   # length table: type id never valid here
_CHUNK = 4096   # feed() works through larger inputs in slices of this size


class FrameDecoder:
    """Streaming decoder: bytes in, :class:`Frame` records out. Never raises.

    Parameters
    ----------
    direction : Direction, optional
        Accept only type ids of this direction (a host passes
        ``Direction.DRIVE_TO_HOST``); ids of the other direction are rejected
        like a bad header. Default: accept both.
    tracker : SequenceTracker, optional
        Receives the SEQ of every valid frame (default: a new one).

    Attributes
    ----------
    sequence : SequenceTracker
        Gap / duplicate accounting of the peer's SEQ numbers.
    bytes_in, bytes_valid, bytes_invalid, frames, header_errors, crc_errors, \
unknown_types, decode_errors : int
        Cumulative counters, as described in :class:`DecoderStats` (updated at
        the end of every ``feed``; :meth:`stats` snapshots them all).

    Notes
    -----
    ``feed`` accepts any bytes-like object (``bytes``, ``bytearray``,
    ``memoryview``). Any byte content is fine; a non-bytes argument is a
    programming error and raises ``TypeError`` like any Python function.
    """

    def __init__(self, direction: Direction | None = None,
                 tracker: SequenceTracker | None = None) -> None:
        self.direction = direction
        self.sequence = tracker if tracker is not None else SequenceTracker()
        self._buf = bytearray()
        expect = [_UNKNOWN] * 256
        decoders: list = [None] * 256
        for type_id in range(256):
            wrong_dir = (direction is not None
                         and Direction.of_type_id(type_id) is not direction)
            if type_id in INVALID_TYPE_IDS or wrong_dir:
                expect[type_id] = _INVALID
            elif type_id in REGISTRY:
                cls = REGISTRY[type_id]
                expect[type_id] = cls.SIZE
                decoders[type_id] = (cls.PAYLOAD_STRUCT.unpack_from, cls.from_wire_values)
        self._expect = tuple(expect)
        self._decoders = tuple(decoders)
        self.bytes_in = 0
        self.bytes_valid = 0
        self.frames = 0
        self.bytes_invalid = 0
        self.header_errors = 0
        self.crc_errors = 0
        self.unknown_types = 0
        self.decode_errors = 0

    @property
    def buffered(self) -> int:
        """Bytes held for an incomplete frame (always < MAX_FRAME_SIZE)."""
        return len(self._buf)

    def reset(self) -> None:
        """Drop buffered bytes (counted as invalid) and restart sequence tracking."""
        self.bytes_invalid += len(self._buf)
        self._buf.clear()
        self.sequence.reset()

    def stats(self) -> DecoderStats:
        """Snapshot of all counters."""
        t = self.sequence
        return DecoderStats(self.bytes_in, self.bytes_valid, self.frames,
                            self.bytes_invalid,
                            self.header_errors, self.crc_errors, self.unknown_types,
                            self.decode_errors, t.gaps, t.lost, t.duplicates,
                            t.late, t.resyncs, len(self._buf))

    def feed(self, data) -> list[Frame]:
        """Add received bytes; return the frames they complete, in order.

        Parameters
        ----------
        data : bytes-like
            Any number of bytes, split anywhere.

        Returns
        -------
        list of Frame
            Valid frames of known type (possibly empty). Everything else is
            counted (see :class:`DecoderStats`) and skipped.
        """
        if len(data) > _CHUNK:
            view = memoryview(data).cast("B")
            out: list[Frame] = []
            for start in range(0, len(view), _CHUNK):
                out += self._feed(view[start:start + _CHUNK])
            return out
        return self._feed(data)

    def _feed(self, data) -> list[Frame]:
        buf = self._buf
        held = len(buf)
        buf += data
        n = len(buf)
        self.bytes_in += n - held
        out: list[Frame] = []
        expect = self._expect
        decoders = self._decoders
        observe = self.sequence.observe
        find = buf.find
        new_frame = tuple.__new__   # Frame(seq, msg) without NamedTuple.__new__
        pos = 0           # scan position
        good = 0          # bytes inside accepted frames (this call)
        header_errors = crc_errors = unknown = 0
        while True:
            i = find(SYNC, pos)
            if i < 0:
                # Keep a trailing first sync byte: it may begin the next frame.
                keep = n - 1 if n > pos and buf[n - 1] == SYNC0 else n
                break
            if i + HEADER_SIZE > n:
                keep = i
                break
            length = buf[i + 2]
            type_id = buf[i + 3]
            expected = expect[type_id]
            if expected != length and (expected != _UNKNOWN or length > MAX_PAYLOAD):
                header_errors += 1
                pos = i + 1
                continue
            end = i + OVERHEAD + length
            if end > n:
                keep = i
                break
            if crc_hqx(buf[i:end - CRC_SIZE], CRC16_INIT) != buf[end - 2] | buf[end - 1] << 8:
                crc_errors += 1
                pos = i + 1
                continue
            seq = buf[i + 4] | buf[i + 5] << 8
            observe(seq)
            good += end - i
            pos = end
            dec = decoders[type_id]
            if dec is None:
                unknown += 1
                continue
            try:
                msg = dec[1](dec[0](buf, i + HEADER_SIZE))
            except Exception:  # noqa: BLE001 - feed() must never raise
                self.decode_errors += 1
                continue
            out.append(new_frame(Frame, (seq, msg)))
        if keep:
            del buf[:keep]
        self.bytes_valid += good
        self.frames += len(out)
        if keep != good:
            self.bytes_invalid += keep - good
        if header_errors or crc_errors or unknown:
            self.header_errors += header_errors
            self.crc_errors += crc_errors
            self.unknown_types += unknown
        return out

