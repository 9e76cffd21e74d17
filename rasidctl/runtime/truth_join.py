"""The emulator's ground truth joined to a CSV recording, row by row, with the ticks the host never saw.

:func:`join_truth` replaces a recording atomically with one that has the
truth's columns (:data:`rasidctl.tick.row.TRUTH_COLUMNS`); :func:`write_joined`
is its rule, which the MCAP reader applies to a file's messages too, so that
``rasidctl plot`` reads either format the same.
"""

from __future__ import annotations

import csv
import io
import os
from pathlib import Path

from rasidctl.errors import RecordingError
from rasidctl.files.writing import create_exclusive
from rasidctl.tick.row import TRUTH_COLUMNS

#: the shortest round-trip text of a float, also for numpy's float64 (a float subclass)
_repr = float.__repr__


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
