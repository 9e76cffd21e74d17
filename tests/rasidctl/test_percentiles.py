"""The one percentile (nearest rank) of the daemon's summary and the benchmarks."""

from __future__ import annotations

import math

from hypothesis import given
from hypothesis import strategies as st

from rasidctl.percentiles import percentile, percentile_sorted

values = st.lists(st.floats(allow_nan=False, allow_infinity=False), min_size=1, max_size=200)
qs = st.floats(min_value=0.01, max_value=100.0)


@given(values, qs)
def test_the_percentile_is_a_measured_value_with_at_least_q_percent_at_or_below_it(xs, q):
    p = percentile(xs, q)
    assert p in xs
    n = len(xs)
    assert sum(x <= p for x in xs) >= q / 100.0 * n - 1e-9
    assert sum(x < p for x in xs) < q / 100.0 * n  # and it is the smallest such value


def test_known_ranks_and_the_empty_case():
    xs = list(range(1, 101))  # 1 … 100
    assert percentile(xs, 50) == 50 and percentile(xs, 99) == 99 and percentile(xs, 100) == 100
    assert percentile([3.0], 99) == 3.0
    assert math.isnan(percentile([], 50))
    assert percentile_sorted(sorted([5, 1, 9]), 50) == 5
