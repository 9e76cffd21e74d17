"""The one percentile of rasidctl: nearest rank.

``percentile(values, q)`` is the smallest value with at least ``q`` % of the
values at or below it, ``sorted(values)[⌈q n / 100⌉ − 1]`` — a value that was
measured, never an interpolation between two. The daemon's summary and
once-a-second stats (reply latency), and every benchmark's table use it.
(The emulator keeps a bounded histogram of its lateness, ``sim_device.clocks``,
and reads its percentiles from the bins: another data structure, and
``sim_device`` imports nothing of ``rasidctl``.)
"""

from __future__ import annotations

import math


def percentile(values, q: float) -> float:
    """The nearest-rank ``q``-th percentile (``0 < q ≤ 100``) of ``values``; NaN if empty."""
    return percentile_sorted(sorted(values), q)


def percentile_sorted(ordered, q: float) -> float:
    """:func:`percentile` of values already sorted ascending (no copy)."""
    n = len(ordered)
    if not n:
        return math.nan
    return ordered[min(n - 1, max(0, math.ceil(q / 100.0 * n) - 1))]
