"""The monitors on a force that keeps returning to the limit: a limit cycle trips 25 (exit 25),
occasional ticks at the limit do not."""

from __future__ import annotations

import pytest

from rasidctl.errors import ExitCode
from rasidctl.estimator import build_estimator
from rasidctl.runtime.monitors import CHATTER_SHARE, Monitors
from rasidctl.runtime.phases import Phase


def _monitors(config):
    monitors = Monitors(config, build_estimator(config), lambda tick: ((0.0, 0.0, 0.0, 0.0), 0.0))
    monitors.start(0.0, (-1.0, 1.0))
    return monitors


def _first_trip(monitors, forces):
    for k, u in enumerate(forces):
        trip = monitors.check(k, u, Phase.SETTLE, k)
        if trip is not None:
            return k, trip
    return None


@pytest.mark.parametrize("pattern", [(100.0, -100.0, 30.0), (-100.0, 42.0, 100.0, 100.0, -5.0)])
def test_a_force_alternating_at_the_limit_trips_25_within_one_saturation_window(default_config, pattern):
    window = default_config.runtime.saturation_limit * default_config.rates.control_hz
    share = sum(abs(u) >= 100.0 for u in pattern) / len(pattern)
    assert share > CHATTER_SHARE
    k, trip = _first_trip(_monitors(default_config), [pattern[i % len(pattern)] for i in range(2000)])
    assert trip.stop.code == ExitCode.SATURATION and "(a limit cycle)" in trip.stop.detail
    assert k < window  # (it never stays at the limit long enough for the continuous check)


def test_occasional_ticks_at_the_limit_do_not_trip(default_config):
    forces = [100.0 if k % 5 == 0 else 60.0 for k in range(5000)]  # 20 % of the ticks
    assert _first_trip(_monitors(default_config), forces) is None


def test_a_force_held_at_the_limit_still_trips_on_the_continuous_time(default_config):
    window = default_config.runtime.saturation_limit * default_config.rates.control_hz
    k, trip = _first_trip(_monitors(default_config), [100.0] * 2000)
    assert trip.stop.code == ExitCode.SATURATION and "for 0.251 s" in trip.stop.detail and k == window


@pytest.mark.parametrize("forces", [
    [100.0] * 100 + [99.0] + [100.0] * 100,  # a saturation with one dip
    [100.0] + [50.0] + [100.0] * 130,  # one tick, then a hold
    ([100.0] * 30 + [90.0] * 2) * 5,  # five stretches at the limit: not yet a cycle
])
def test_a_saturation_that_dips_off_the_limit_a_few_times_is_not_a_limit_cycle(default_config, forces):
    assert _first_trip(_monitors(default_config), forces + [60.0] * 500) is None
