"""Reading rasidctl's MCAP recordings back: the frame log for ``replay`` and ``identify``, the table for ``plot``.

The file is read in order with :class:`mcap.stream_reader.StreamReader`, not
through its summary section, so a recording cut short (a SIGKILL, a full
disk) reads to its last whole chunk and says ``truncated``. Every input is
bounded before it is used: a regular file of at most
:data:`rasidctl.output.recording.MAX_RECORDING_BYTES`; records of at most
:data:`MAX_RECORD_BYTES`; chunks compressed with zstd (or not at all), each
declaring at most :data:`MAX_CHUNK_BYTES` uncompressed, the zstd frame
declaring the same; at most :data:`MAX_MESSAGES` messages. Anything the
library cannot parse, a CRC that does not match, a message that is not the
JSON its schema says, is a :class:`rasidctl.errors.RecordingError`
(:class:`rasidctl.runtime.records.FrameLogError` for the frame log) in one
line naming the file — never a traceback.
"""

from __future__ import annotations

import base64
import binascii
import csv
import io
import json
import os
import stat
import struct
from pathlib import Path
from typing import Iterator

import zstandard
from mcap.exceptions import EndOfFile, McapError
from mcap.records import Channel, Chunk, Footer, Message, Metadata, Schema
from mcap.stream_reader import StreamReader, breakup_chunk

from yamlconf import shorten
from rasidctl.errors import RecordingError
from rasidctl.output.recording import MAX_RECORDING_BYTES, MAX_RECORDING_ROWS, MAX_RECORDING_VALUE, parse_csv
from rasidctl.runtime import channels
from rasidctl.runtime.framelog import FORMAT, MAX_META
from rasidctl.runtime.records import KIND_BYTES, MAX_RECORD, FrameLogError
from rasidctl.runtime.truth_join import write_joined
from rasidctl.tick.row import COLUMNS, HEADER, PHASE, TIME

#: Largest record read [bytes] (a chunk of a 100 ms flush is ~ 10 kB).
MAX_RECORD_BYTES = 16 << 20
#: Largest uncompressed chunk [bytes].
MAX_CHUNK_BYTES = 64 << 20
#: Most messages read from one file (10 minutes at 1 kHz on every channel, and more).
MAX_MESSAGES = 10_000_000
#: Most bytes decompressed from one file's chunks: four times the largest file (a recording of
#: ours compresses 3.7 : 1, a 55 mm run's chunks measured); a file that claims more is refused.
MAX_DECOMPRESSED_BYTES = 4 * MAX_RECORDING_BYTES
_META = "rasidctl.frame_log"
_SUMMARY = "rasidctl.summary"
#: What the library raises on a malformed file (besides its own McapError).
_MALFORMED = (McapError, EndOfFile, struct.error, ValueError, KeyError, IndexError, TypeError, EOFError,
              zstandard.ZstdError, UnicodeDecodeError, OverflowError, MemoryError, RecursionError)


class McapFile:
    """One MCAP file, read in order: its metadata, and its messages by topic.

    Raises
    ------
    RecordingError
        Not a regular file, beyond the bounds, not MCAP, malformed.
    """

    def __init__(self, path: str | Path, error=RecordingError) -> None:
        self.path = Path(path)
        self.name = shorten(str(path))
        self._error = error
        try:
            fd = os.open(self.path, os.O_RDONLY | os.O_NONBLOCK)  # a FIFO must not block the open
        except OSError as exc:
            raise error(f"{self.name}: cannot open: {exc.strerror or exc}") from None
        except ValueError:
            raise error(f"{self.name}: the file name contains a NUL character") from None
        info = os.fstat(fd)
        if not stat.S_ISREG(info.st_mode):
            os.close(fd)
            raise error(f"{self.name}: not a regular file")
        if info.st_size > MAX_RECORDING_BYTES:
            os.close(fd)
            raise error(f"{self.name}: {info.st_size} bytes, more than {MAX_RECORDING_BYTES} (an MCAP recording)")
        self._file = os.fdopen(fd, "rb")
        self.truncated = False
        self.complete = False  # the footer was read
        self.metadata: dict[str, dict] = {}
        self.decompressed = 0
        self.topics: dict[int, str] = {}
        self.schemas: dict[int, str] = {}
        self.messages = 0

    def close(self) -> None:
        self._file.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def _fail(self, text: str):
        return self._error(f"{self.name}: {text}")

    def records(self) -> Iterator:
        """Every record in file order, chunks opened (bounded), until the footer or the cut."""
        reader = StreamReader(self._file, emit_chunks=True, validate_crcs=True, record_size_limit=MAX_RECORD_BYTES)
        iterator = reader.records
        while True:
            try:
                record = next(iterator)
            except StopIteration:
                return
            except EndOfFile:
                self.truncated = True  # a recording cut short: what came before it stands
                return
            except _MALFORMED as exc:
                if self._file.tell() >= os.fstat(self._file.fileno()).st_size and not isinstance(exc, McapError):
                    self.truncated = True  # cut inside a record's length or body
                    return
                raise self._fail(f"not a readable MCAP recording: {type(exc).__name__}: "
                                 f"{shorten(str(exc), 120)}") from None
            if isinstance(record, Chunk):
                if record.compression not in ("zstd", ""):
                    raise self._fail(f"a chunk compressed with {shorten(record.compression, 20)!r} "
                                     "(rasidctl reads zstd or uncompressed chunks)")
                if record.uncompressed_size > MAX_CHUNK_BYTES:
                    raise self._fail(f"a chunk of {record.uncompressed_size} bytes uncompressed "
                                     f"(at most {MAX_CHUNK_BYTES})")
                self.decompressed += record.uncompressed_size
                if self.decompressed > MAX_DECOMPRESSED_BYTES:
                    raise self._fail(f"more than {MAX_DECOMPRESSED_BYTES} bytes in its chunks, uncompressed")
                if record.compression == "" and len(record.data) != record.uncompressed_size:
                    raise self._fail("an uncompressed chunk whose size is not the one it declares")
                if record.compression == "zstd":
                    try:
                        declared = zstandard.frame_content_size(record.data)
                    except zstandard.ZstdError:
                        raise self._fail("a chunk that is not zstd data") from None
                    if declared != record.uncompressed_size:
                        raise self._fail("a chunk whose zstd frame declares another size than the chunk")
                try:
                    inner = breakup_chunk(record, validate_crc=True)
                except _MALFORMED as exc:
                    raise self._fail(f"a chunk does not decode: {type(exc).__name__}: "
                                     f"{shorten(str(exc), 120)}") from None
                yield from inner
            else:
                yield record
            if isinstance(record, Footer):
                self.complete = True
                return

    def messages_of(self, topics: set[str]) -> Iterator[tuple[str, Message]]:
        """``(topic, message)`` of the named topics, in file order (metadata and
        channels gathered on the way)."""
        for record in self.records():
            if isinstance(record, Message):
                self.messages += 1
                if self.messages > MAX_MESSAGES:
                    raise self._fail(f"more than {MAX_MESSAGES} messages")
                topic = self.topics.get(record.channel_id)
                if topic is None:
                    raise self._fail(f"a message on channel {record.channel_id}, which no channel record names")
                if topic in topics:
                    yield topic, record
            elif isinstance(record, Channel):
                self.topics[record.id] = record.topic
            elif isinstance(record, Schema):
                self.schemas[record.id] = record.name
            elif isinstance(record, Metadata):
                if len(self.metadata) < 64:
                    self.metadata[record.name] = record.metadata

    def json_of(self, message: Message, topic: str) -> dict:
        try:
            value = json.loads(message.data)
        except (ValueError, UnicodeDecodeError, RecursionError):
            raise self._fail(f"a {topic} message that is not JSON (or nested beyond reason)") from None
        if not isinstance(value, dict):
            raise self._fail(f"a {topic} message that is not a JSON object")
        return value


class McapFrameLog:
    """The frame log inside an MCAP recording, as :class:`rasidctl.runtime.framelog.FrameLogReader`
    gives it: :attr:`meta`, :meth:`records` (``(kind, payload)``), :attr:`truncated`
    (:class:`rasidctl.runtime.recorders.FrameLog` makes typed records of them).

    Raises
    ------
    FrameLogError
        (exit 2) Not an MCAP recording of rasidctl (no ``rasidctl.frame_log``
        metadata before the first message), malformed, or a record missing
        (the ``/rasidctl/frames`` sequence has a gap) or malformed.
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self._file = McapFile(path, FrameLogError)
        self._messages = self._file.messages_of({channels.FRAMES})
        self._first = None
        try:
            for item in self._messages:  # the metadata record comes before the first message
                self._first = item
                break
        except FrameLogError:
            self.close()
            raise
        meta = self._file.metadata.get(_META, {}).get("meta")
        try:
            meta = json.loads(meta) if isinstance(meta, str) and len(meta) <= MAX_META else None
        except (ValueError, RecursionError):
            meta = None
        if not isinstance(meta, dict) or meta.get("format") != FORMAT:
            self.close()
            raise FrameLogError(f"{self._file.name}: not a rasidctl MCAP recording (no {_META} metadata of "
                                f"format {FORMAT} before its first frame record)")
        self.meta = meta

    @property
    def truncated(self) -> bool:
        return self._file.truncated

    def records(self) -> Iterator[tuple]:
        expected = 1
        pending = [self._first] if self._first is not None else []
        for topic, message in _chain(pending, self._messages):
            if message.sequence != expected:
                raise FrameLogError(f"{self._file.name}: frame record {expected} is missing "
                                    f"(the next is {message.sequence})")
            value = self._file.json_of(message, topic)
            kind, data = value.get("kind"), value.get("data")
            if not (isinstance(kind, str) and len(kind) == 1 and ord(kind) < 128 and ord(kind) in KIND_BYTES):
                raise FrameLogError(f"{self._file.name}: frame record {expected} has an unknown kind")
            if not isinstance(data, str) or len(data) > (MAX_RECORD * 4) // 3 + 4:
                raise FrameLogError(f"{self._file.name}: frame record {expected} has no payload, or one "
                                    f"beyond {MAX_RECORD} bytes")
            try:
                payload = base64.b64decode(data, validate=True)
            except (binascii.Error, ValueError):
                raise FrameLogError(f"{self._file.name}: frame record {expected} is not base64") from None
            expected += 1
            yield kind, payload

    def close(self) -> None:
        self._file.close()

    def __enter__(self) -> "McapFrameLog":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _chain(first: list, rest):
    yield from first
    yield from rest


def summary_of(path: str | Path) -> dict | None:
    """The run's summary kept in a recording's metadata (``None`` if there is none)."""
    with McapFile(path) as file:
        for _ in file.messages_of(set()):
            pass
        text = file.metadata.get(_SUMMARY, {}).get("json")
    try:
        value = json.loads(text) if isinstance(text, str) else None
    except (ValueError, RecursionError):
        return None
    return value if isinstance(value, dict) else None


#: the shortest round-trip text of a float (the CSV's)
_repr = float.__repr__
_TRUTH_FIELDS = ("tick", "x1", "x2", "force")


def _number(value, what: str, file: McapFile, integer: bool = False):
    """A message's number, checked as the CSV reader checks a field (``None``: no value)."""
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, int if integer else (int, float)) \
            or not abs(value) <= MAX_RECORDING_VALUE:
        raise file._fail(f"a {what} that is not a finite number within +-{MAX_RECORDING_VALUE:g}")
    return value


def _field(value, name: str, file: McapFile) -> str:
    """A message's value as the CSV writes it."""
    value = _number(value, f"/rasidctl/tick {shorten(name, 40)}", file)
    if value is None:
        return "nan"
    return _repr(value) if isinstance(value, float) else str(value)


def read_mcap_table(path: str | Path) -> dict:
    """The recording's table, exactly as :func:`rasidctl.output.recording.read_csv` reads
    the CSV of the same run: the ``/rasidctl/tick`` messages in the CSV's columns (``t``
    to the microsecond, ``phase`` by its code), with the ground truth joined by the
    CSV's rule (:func:`rasidctl.runtime.truth_join.write_joined`). Bounded as the CSV:
    the rows' text at most :data:`rasidctl.output.recording.MAX_RECORDING_BYTES`, at
    most :data:`rasidctl.output.recording.MAX_RECORDING_ROWS` rows with the truth's.

    Raises
    ------
    RecordingError
        (exit 2) A malformed file or message, no tick message, beyond the bounds.
    """
    lines: list[str] = []
    size = 0
    truth = {name: [] for name in _TRUTH_FIELDS}
    references: dict[int, tuple] = {}
    with McapFile(path) as file:
        for topic, message in file.messages_of({channels.TICK, channels.TRUTH}):
            value = file.json_of(message, topic)
            if topic == channels.TICK:
                if len(lines) >= MAX_RECORDING_ROWS:
                    raise file._fail(f"more than {MAX_RECORDING_ROWS} tick messages")
                line = ",".join(_tick_row(value, file))
                size += len(line) + 1
                if size > MAX_RECORDING_BYTES:
                    raise file._fail(f"more than {MAX_RECORDING_BYTES} bytes of ticks (as a CSV)")
                lines.append(line)
            else:
                _truth_of(value, truth, references, file)
        name = file.name
    if not lines:
        raise RecordingError(f"{name}: no {channels.TICK} message")
    out = io.StringIO()
    writer = csv.writer(out)
    rows = (line.split(",") for line in lines)  # (no field of a tick row holds a comma)
    if truth["tick"]:
        try:
            write_joined(writer, list(HEADER), rows, truth, references.get, max_rows=MAX_RECORDING_ROWS)
        except ValueError as exc:
            raise RecordingError(f"{name}: {exc}") from None
    else:
        writer.writerow(HEADER)
        writer.writerows(rows)
    return parse_csv(name, out.getvalue())


def _tick_row(value: dict, file: McapFile) -> list[str]:
    """A tick message as the CSV's fields, column by column by kind (:data:`rasidctl.tick.row.COLUMNS`)."""
    row = []
    for column in COLUMNS:
        name, field = column.name, value.get(column.name)
        if column.kind == PHASE:
            if not isinstance(field, str) or field not in channels.PHASE_CODES:
                raise file._fail(f"a /rasidctl/tick message without a known {name}")
            row.append(str(channels.PHASE_CODES[field]))
        elif column.kind == TIME:
            if _number(field, f"/rasidctl/tick {name}", file) is None:
                raise file._fail(f"a /rasidctl/tick message without its time {name}")
            row.append(f"{field:.6f}")
        elif name == "tick":
            if isinstance(field, bool) or not isinstance(field, int) or not 0 <= field < 1 << 32:
                raise file._fail("a /rasidctl/tick message without its tick")
            row.append(str(field))
        else:
            row.append(_field(field, name, file))
    return row


def _truth_of(value: dict, truth: dict, references: dict, file: McapFile) -> None:
    tick = value.get("tick")
    if isinstance(tick, bool) or not isinstance(tick, int) or not 0 <= tick < 1 << 32:
        raise file._fail("a /rasidctl/truth message without its tick")
    numbers = [_number(value.get(name), f"/rasidctl/truth {name}", file) for name in ("x1", "x2", "force")]
    if len(truth["tick"]) >= MAX_RECORDING_ROWS:
        raise file._fail(f"more than {MAX_RECORDING_ROWS} truth messages")
    truth["tick"].append(tick)
    for name, v in zip(("x1", "x2", "force"), numbers):
        truth[name].append(float("nan") if v is None else float(v))
    phase = value.get("phase")
    if value.get("t") is not None and isinstance(phase, str) and phase in channels.PHASE_CODES:
        reference = [_number(value.get(name), f"/rasidctl/truth {name}", file) for name in ("t", "x_d", "v_d")]
        scored = _number(value.get("scored"), "/rasidctl/truth scored", file, integer=True)
        if None in reference or scored is None:
            raise file._fail("a /rasidctl/truth message with a partial reference")
        t, x_d, v_d = (float(v) for v in reference)
        references[tick] = (t, x_d, v_d, channels.PHASE_CODES[phase], int(scored))
