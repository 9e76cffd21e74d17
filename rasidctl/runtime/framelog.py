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

The records, their kinds and payloads are declared in
:mod:`rasidctl.runtime.records`. The writer never blocks the tick: records are
tuples on the telemetry queue, encoded by the writer thread
(:mod:`rasidctl.runtime.telemetry`). :class:`FrameLogReader` gives each
record's kind and bytes; :func:`rasidctl.runtime.recorders.open_frame_log`
reads either kind of recording as typed records.
"""

from __future__ import annotations

import json
import os
import stat
from pathlib import Path
from typing import Iterator

from rasidctl.runtime.records import HEAD, KIND_BYTES, MAX_RECORD, FrameLogError

MAGIC = b"RASIDCTL-FRAMES 1\n"
FORMAT = 1
#: The metadata line is at most this long [bytes].
MAX_META = 1 << 20
SUFFIX = ".frames"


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
            head = read(HEAD.size)
            if not head:
                return
            if len(head) < HEAD.size:
                self.truncated = True
                return
            kind, length = HEAD.unpack(head)
            index += 1
            if kind[0] not in KIND_BYTES:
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
