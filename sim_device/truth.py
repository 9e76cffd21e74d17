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

__all__ = ["TruthWriter", "HEADER", "read_truth"]

HEADER = "tick,t,x1,x2,v1,v2,theta,force,state,setpoint,on_plan"
_FMT = "%d,%r,%r,%r,%r,%r,%r,%r,%d,%r,%d\n"


class TruthWriter:
    """Buffered CSV writer of :attr:`sim_device.drive.Drive.row` tuples.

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

    def write(self, row: tuple) -> None:
        """Append one row (the 11-tuple of ``Drive.row``)."""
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
            cols[n].append(int(v) if n in ("tick", "state", "on_plan") else float(v))
    return cols
