"""A run scored on its estimate, where no ground truth exists (a real drive).

The tick rows of the scored ticks carry the estimated tip ``x̂2`` and the
reference ``x_d``; the error ``x̂2 − x_d`` is what ``replay`` scores a frame
log on, and, split by the trajectory's cycles, the summary's ``cycles``.
"""

from __future__ import annotations

from array import array

import numpy as np

from rasidctl.scores import cycle_scores, tip_scores
from rasidctl.tick.row import TickRow


class EstimateScores:
    """The scored ticks' estimated tip errors [m] and their times [s] since the start.

    Memory is bounded by the trajectory's ticks (600 000 at most: two arrays of
    doubles, 9.6 MB).
    """

    __slots__ = ("errors", "times")

    def __init__(self) -> None:
        self.errors = array("d")
        self.times = array("d")

    def add(self, row: TickRow) -> None:
        """Keep a scored tick's error (once per tick, outside the control computation)."""
        if row.scored:
            self.errors.append(row.x2 - row.x_d)
            self.times.append(row.t)

    def tap(self, put):
        """A :data:`rasidctl.runtime.job.RowTap`: the recorder's ``put`` (or none), then :meth:`add`."""
        add = self.add

        def record(row: TickRow) -> None:
            if put is not None:
                put(row)
            add(row)
        return record

    def __len__(self) -> int:
        return len(self.errors)

    def summary(self, rate: float, run_start: int, cycle_starts) -> dict:
        """``tip_scores`` of every scored tick, ``cycles`` (``cycle_starts``: each cycle's first
        tick of the trajectory) and ``scored_ticks``; ``{}`` with none."""
        if not self.errors:
            return {}
        errors = np.frombuffer(self.errors, dtype=float)
        index = np.rint(np.frombuffer(self.times, dtype=float) * rate).astype(np.int64) - run_start
        return {**tip_scores(errors), "cycles": cycle_scores(errors, index, cycle_starts),
                "scored_ticks": len(errors)}
