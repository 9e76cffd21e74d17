"""The per-tick CSV format shared by simulations and daemon recordings.

Columns (SI units): ``t`` [s], ``tick``, ``x_d`` [m], ``v_d`` [m/s], ``x1``,
``x2`` [m], ``v1``, ``v2`` [m/s], ``force`` [N], ``setpoint`` [m].  The
simulations write the true state; the daemon writes its estimate in the same
columns (and adds its own, see its documentation).
"""

from __future__ import annotations

import csv
import errno
import os
from array import array
from pathlib import Path

import numpy as np

from yamlconf import brief, lines, shorten

from rasidctl.errors import FileRefused, RecordingError
from rasidctl.files.reading import read_text

#: Columns every recording has (simulations and daemon alike).
REQUIRED = ("t", "tick", "x_d", "v_d", "x1", "x2", "v1", "v2", "force")
#: The simulations' columns (the daemon's are :data:`rasidctl.tick.row.HEADER`).
COLUMNS = REQUIRED + ("setpoint",)


def open_for_writing(path: str | Path):
    """Open ``path`` for writing text without ever blocking in the open.

    ``O_NONBLOCK`` makes a FIFO nobody reads an error (ENXIO) instead of a
    hang; once open, the descriptor blocks again (a pipe someone reads, e.g.
    ``/dev/stdout``, works).  A directory is refused by the open (EISDIR).

    Raises
    ------
    RecordingError
        One line naming the path and the reason.
    """
    shown = shorten(str(path))
    try:
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC | os.O_NONBLOCK | os.O_NOCTTY | os.O_CLOEXEC, 0o666)
    except OSError as exc:
        reason = "a FIFO that nobody reads" if exc.errno == errno.ENXIO else (exc.strerror or str(exc))
        raise RecordingError(f"cannot write {shown}: {reason}") from None
    except ValueError:
        raise RecordingError(f"cannot write {shown}: the file name contains a NUL character") from None
    os.set_blocking(fd, True)
    return os.fdopen(fd, "w", newline="", encoding="utf-8")


def write_csv(path: str | Path, t, x_d, v_d, state, force, setpoint) -> Path:
    """Write a simulation recording (:data:`COLUMNS`, the true state)."""
    path = Path(path)
    rows = np.column_stack([t, np.arange(len(t)), x_d, v_d, state, force, setpoint])
    try:
        with open_for_writing(path) as handle:
            writer = csv.writer(handle)
            writer.writerow(COLUMNS)
            for row in rows:
                writer.writerow([f"{row[0]:.6f}", int(row[1])] + [repr(float(v)) for v in row[2:]])
    except OSError as exc:
        raise RecordingError(f"cannot write {shorten(str(path))}: {exc.strerror or exc}") from None
    return path


#: Largest recording read [bytes]: a 600 s trajectory with 60 s of settle and
#: of final hold at 1 kHz is 720 000 rows of the daemon's ~250 bytes.
MAX_RECORDING_BYTES = 256 * 1024 * 1024
#: Most data rows and columns of a recording read.
MAX_RECORDING_ROWS = 2_000_000
MAX_RECORDING_COLUMNS = 64
#: Largest magnitude of any value in a recording: ticks (< 2^32), encoder
#: counts (< 2^31), positions of metres, forces under 2e6 N all fit; a
#: value beyond it is not a measurement (and would overflow the figures).
MAX_RECORDING_VALUE = 1e12


def read_csv(path: str | Path) -> dict[str, np.ndarray]:
    """Read a recording; returns one array per column (extra columns kept).

    Bounded: a regular file of at most ``MAX_RECORDING_BYTES``, at most
    ``MAX_RECORDING_ROWS`` data rows and ``MAX_RECORDING_COLUMNS`` columns,
    read into one flat array of doubles (8 bytes a value).

    Raises
    ------
    RecordingError
        One line: the file cannot be read or is beyond the bounds, the header
        lacks a column of :data:`REQUIRED` or repeats one, there is no data
        row, or a field is not a finite number within
        ``±MAX_RECORDING_VALUE`` (naming its line and column).
    """
    name = shorten(str(path))
    try:
        text = read_text(path, MAX_RECORDING_BYTES, "a CSV recording")
    except FileRefused as exc:
        raise RecordingError(f"cannot read {exc}") from None
    return parse_csv(name, text)


def parse_csv(name: str, text: str) -> dict[str, np.ndarray]:
    """:func:`read_csv`'s checks and table, of a recording's text (``name`` for the messages)."""
    reader = csv.reader(lines(text))
    try:
        header = next(reader, None)
        missing = [c for c in REQUIRED if header is None or c not in header]
        if missing:
            raise RecordingError(f"{name}: not a rasidctl recording (missing columns: {', '.join(missing)})")
        if len(header) > MAX_RECORDING_COLUMNS:
            raise RecordingError(f"{name}: not a rasidctl recording ({len(header)} columns, at most "
                                 f"{MAX_RECORDING_COLUMNS} expected)")
        twice = next((c for i, c in enumerate(header) if c in header[:i]), None)
        if twice is not None:
            raise RecordingError(f"{name}: not a rasidctl recording (column {brief(twice)} appears twice)")
        width = len(header)
        data = array("d")
        rows = 0
        for row in reader:
            if not row:
                continue
            rows += 1
            if rows > MAX_RECORDING_ROWS:
                raise RecordingError(f"{name}: more than {MAX_RECORDING_ROWS} data rows")
            if len(row) != width:
                raise RecordingError(f"{name}: line {reader.line_num}: {len(row)} fields, the header has {width}")
            for column, field in zip(header, row):
                try:
                    value = float(field)
                except ValueError:
                    value = None
                # NaN is "no value" (a rejected reading, a tick the host never saw); inf is not a value
                if value is None or (value == value and not abs(value) <= MAX_RECORDING_VALUE):
                    what = "not a number" if value is None else f"not a finite number within +-{MAX_RECORDING_VALUE:g}"
                    raise RecordingError(
                        f"{name}: line {reader.line_num}, column {shorten(column, 40)}: {what}, got {brief(field)}"
                    )
                data.append(value)
    except csv.Error as exc:
        raise RecordingError(f"{name}: line {reader.line_num}: {shorten(str(exc), 80)}") from None
    if rows == 0:
        raise RecordingError(f"{name}: no data rows after the header")
    table = np.array(data, dtype=float).reshape(-1, width)
    return {column: table[:, i] for i, column in enumerate(header)}
