"""Ground-truth CSV for scoring runs (``--truth FILE``).

One row per tick from the first tick, written through a 64 KiB buffer (one
``write`` syscall every ~600 rows, never one per tick) and flushed at exit,
on SIGTERM and on host disconnect. Columns (SI)::

    tick      wire tick counter
    t         seconds since the emulator's first tick [s]
    x1, x2    true base and tip position [m]
    v1, v2    their velocities [m/s]
    theta     beam angle [rad]
    force     force applied from the tick start (SENSOR.force_mn) [N]
    state     DriveState as an int (0 DISABLED, 1 ENABLED, 2 FAULT, 3 STOPPING)
    setpoint  PD target in force at the tick start (r_1 of the tick) [m]
    on_plan   1 when the tick's target was the plan's entry (protocol 1.1, no
              SETPOINT for it: the host was late or silent), else 0

Floats are written with ``repr`` (shortest round-trip form), so the file
is exact and two identical runs give byte-identical files.
"""

from __future__ import annotations

from pathlib import Path
from typing import NamedTuple

__all__ = ["TruthWriter", "TruthRow", "COLUMNS", "HEADER", "read_truth"]


class TruthColumn(NamedTuple):
    """One column of the ground truth: its name, whether it holds whole numbers, its unit."""

    name: str
    whole: bool
    unit: str


#: The ground truth's columns, declared once (the row, the header, the format, the reader).
COLUMNS = (
    TruthColumn("tick", True, "wire tick"),
    TruthColumn("t", False, "s"),
    TruthColumn("x1", False, "m"),
    TruthColumn("x2", False, "m"),
    TruthColumn("v1", False, "m/s"),
    TruthColumn("v2", False, "m/s"),
    TruthColumn("theta", False, "rad"),
    TruthColumn("force", False, "N"),
    TruthColumn("state", True, "DriveState"),
    TruthColumn("setpoint", False, "m"),
    TruthColumn("on_plan", True, "0/1"),
)


#: The ground truth of one tick (:attr:`sim_device.drive.Drive.row`), generated from :data:`COLUMNS`.
TruthRow = NamedTuple("TruthRow", [(column.name, int if column.whole else float) for column in COLUMNS])
TruthRow.__doc__ = "The ground truth of one tick: " + ", ".join(f"{c.name} [{c.unit}]" for c in COLUMNS) + "."

HEADER = ",".join(column.name for column in COLUMNS)
_FMT = ",".join("%d" if column.whole else "%r" for column in COLUMNS) + "\n"
_WHOLE = frozenset(column.name for column in COLUMNS if column.whole)


class TruthWriter:
    """Buffered CSV writer of :attr:`sim_device.drive.Drive.row` (:class:`TruthRow`) rows.

    Parameters
    ----------
    path : path
        Output file (created or truncated).
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self._f = open(self.path, "w", encoding="ascii", buffering=1 << 16)
        self._f.write(HEADER + "\n")
        self.rows = 0
        self._write = self._f.write

    def write(self, row: TruthRow) -> None:
        """Append one row (``Drive.row``)."""
        self._write(_FMT % row)
        self.rows += 1

    def close(self) -> None:
        """Flush and close (idempotent)."""
        if not self._f.closed:
            self._f.flush()
            self._f.close()


def read_truth(path: str | Path) -> dict[str, list[float]]:
    """Load a truth file into columns (tests and tools; no numpy needed)."""
    lines = Path(path).read_text(encoding="ascii").splitlines()
    names = lines[0].split(",")
    cols: dict[str, list[float]] = {n: [] for n in names}
    for line in lines[1:]:
        for n, v in zip(names, line.split(",")):
            cols[n].append(int(v) if n in _WHOLE else float(v))
    return cols
