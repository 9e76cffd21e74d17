"""Jerk-limited S-curves and repetitive moves: limits, continuity, minimality."""

from __future__ import annotations

import math
import re

import numpy as np
import pytest
import scipy.optimize
from hypothesis import given, settings
from hypothesis import strategies as st

from rasidctl.method.trajectory import SCurve, TrajectoryError, from_csv, repetitive, resolve

limits = st.tuples(
    st.floats(1e-3, 0.5),  # distance [m]
    st.floats(0.05, 3.0),  # vmax
    st.floats(0.5, 50.0),  # amax
    st.floats(5.0, 5000.0),  # jmax
)


def dense_samples(trajectory, points=20_001):
    t = np.linspace(0.0, trajectory.duration, points)
    return (t, *trajectory.sample(t))


def ramp_time_from_first_principles(v, amax, jmax):
    """Shortest rest-to-velocity ramp: peak acceleration ap = min(amax, √(v jmax)),
    two jerk phases of ap/jmax gaining ap²/jmax, the rest at ap."""
    ap = min(amax, math.sqrt(v * jmax))
    tj = ap / jmax
    return 2 * tj + (v - ap * tj) / ap


def minimum_duration_by_search(d, vmax, amax, jmax):
    """min over peak velocity vp ≤ vmax of ramp + cruise + ramp covering d."""

    def total(vp):
        ta = ramp_time_from_first_principles(vp, amax, jmax)
        if vp * ta > d:  # ramps alone overshoot the distance: infeasible
            return 1e9 + vp
        return ta + d / vp

    res = scipy.optimize.minimize_scalar(total, bounds=(1e-9, vmax), method="bounded", options={"xatol": 1e-12})
    return min(res.fun, total(vmax))


@settings(max_examples=150, deadline=None)
@given(limits)
def test_s_curve_never_exceeds_its_limits(case):
    d, vmax, amax, jmax = case
    move = repetitive(d, vmax, amax, jmax, dwell=0.0, cycles=1)
    _, p, v, a, j = dense_samples(move)
    assert np.all(np.abs(v) <= vmax * (1 + 1e-9))
    assert np.all(np.abs(a) <= amax * (1 + 1e-9))
    assert np.all(np.abs(j) <= jmax * (1 + 1e-9))
    assert np.all(p >= -1e-12) and np.all(p <= d * (1 + 1e-9))


@settings(max_examples=150, deadline=None)
@given(limits)
def test_s_curve_ends_exactly_at_rest_on_target(case):
    d, vmax, amax, jmax = case
    curve = SCurve(0.0, d, vmax, amax, jmax)
    seg = curve.segments()
    assert seg.p0[0] == 0.0 and seg.p0[-1] == d
    assert abs(seg.v0[-1]) <= 1e-12 * vmax and abs(seg.a0[-1]) <= 1e-9 * amax
    # the last polynomial piece lands on the target (no jump at the end)
    t_end = seg.t0[-1]
    p, v, a, _ = curve_trajectory(curve).sample([t_end - 1e-12, t_end])
    assert p[0] == pytest.approx(d, abs=1e-9 * max(d, 1))


def curve_trajectory(curve):
    from rasidctl.method.trajectory import Trajectory

    return Trajectory(curve.segments())


@settings(max_examples=100, deadline=None)
@given(limits)
def test_position_velocity_acceleration_are_continuous_and_consistent(case):
    d, vmax, amax, jmax = case
    traj = repetitive(d, vmax, amax, jmax, dwell=0.05, cycles=1)
    seg = traj.segments
    h = 1e-9 * max(traj.duration, 1e-3)
    inner = seg.t0[1:-1]
    before = traj.sample(inner - h)
    after = traj.sample(inner + h)
    # across a boundary each quantity may change only by its slope times 2h
    assert np.allclose(before[0], after[0], atol=2 * h * vmax + 1e-12)
    assert np.allclose(before[1], after[1], atol=2 * h * amax + 1e-12)
    assert np.allclose(before[2], after[2], atol=2 * h * jmax * (1 + 1e-6) + 1e-12)
    # v is the derivative of p, a of v (central differences on a fine grid)
    t = np.linspace(0.0, traj.duration, 4001)
    dt = t[1] - t[0]
    p, v, a, _ = traj.sample(t)
    assert np.allclose(np.gradient(p, dt)[2:-2], v[2:-2], atol=jmax * dt**2 + 1e-9)
    assert np.allclose(np.gradient(v, dt)[2:-2], a[2:-2], atol=jmax * dt + 1e-9)


@settings(max_examples=150, deadline=None)
@given(limits)
def test_duration_equals_the_minimum_found_by_search(case):
    d, vmax, amax, jmax = case
    curve = SCurve(0.0, d, vmax, amax, jmax)
    assert curve.duration == pytest.approx(minimum_duration_by_search(d, vmax, amax, jmax), rel=1e-6)


def test_each_limit_case_is_reached_as_expected():
    # long move: cruise at vmax, amax reached
    long = SCurve(0, 1.0, 0.5, 5.0, 100.0).phases()[0]
    assert long[1] > 0 and long[3] > 0
    # the paper's 55 mm: amax reached, vmax not (no cruise)
    paper = SCurve(0, 0.055, 0.5, 5.0, 100.0)
    durations = paper.phases()[0]
    assert durations[1] > 0 and durations[3] == 0
    assert paper.duration == pytest.approx(0.265638586528, rel=1e-9)
    # short move: neither amax nor vmax reached (pure jerk phases)
    short = SCurve(0, 1e-4, 0.5, 5.0, 100.0).phases()[0]
    assert short[1] == 0 and short[3] == 0
    assert short[0] == pytest.approx((1e-4 / (2 * 100.0)) ** (1 / 3))


def test_negative_distance_mirrors_the_move():
    up = SCurve(0.0, 0.05, 0.5, 5, 100)
    down = SCurve(0.05, -0.05, 0.5, 5, 100)
    t = np.linspace(0, up.duration, 501)
    p_up = curve_trajectory(up).sample(t)[0]
    p_down = curve_trajectory(down).sample(t)[0]
    np.testing.assert_allclose(p_up + p_down, 0.05, atol=1e-12)


@pytest.mark.parametrize("name,value", [("vmax", 0.0), ("amax", -1.0), ("jmax", float("nan")), ("vmax", float("inf"))])
def test_bad_limits_are_refused_with_the_limit_named(name, value):
    kwargs = {"vmax": 0.5, "amax": 5.0, "jmax": 100.0, name: value}
    with pytest.raises(TrajectoryError, match=name):
        SCurve(0.0, 0.055, **kwargs)


@pytest.mark.parametrize("kwargs,phrase", [({"dwell": -0.1}, "dwell"), ({"cycles": 0}, "cycles"), ({"distance": 0.0}, "distance")])
def test_bad_repetition_settings_are_refused(kwargs, phrase):
    args = {"distance": 0.055, "vmax": 0.5, "amax": 5.0, "jmax": 100.0, "dwell": 0.2, "cycles": 2, **kwargs}
    with pytest.raises(TrajectoryError, match=phrase):
        repetitive(**args)


def test_repetitive_motion_dwells_moves_and_returns(default_config):
    traj = resolve("55mm", default_config)
    move = SCurve(0, 0.055, 0.5, 5, 100).duration
    assert traj.duration == pytest.approx(0.2 + 2 * (2 * move + 2 * 0.2), rel=1e-12)
    p, v, _, _ = traj.sample([0.1, 0.2 + move + 0.1, 0.2 + 2 * move + 0.3, traj.duration])
    np.testing.assert_allclose(p, [0.0, 0.055, 0.0, 0.0], atol=1e-15)
    np.testing.assert_allclose(v, 0.0, atol=1e-15)


def test_distance_names_use_the_default_limits(default_config):
    traj = resolve("20mm", default_config, cycles=1)
    assert traj.sample(traj.duration / 2)[0] == pytest.approx(0.020)
    with pytest.raises(TrajectoryError, match="unknown trajectory"):
        resolve("fast", default_config)


def test_csv_trajectory_round_trips_a_sampled_curve(tmp_path, default_config):
    ref = resolve("55mm", default_config, cycles=1)
    t, p, v, a = ref.sampled(1000.0)
    path = tmp_path / "move.csv"
    with path.open("w") as handle:
        handle.write("t,x_d,v_d,a_d\n")
        for row in zip(t, p, v, a):
            handle.write(",".join(repr(float(x)) for x in row) + "\n")
    traj = resolve(str(path), default_config)
    np.testing.assert_allclose(traj.sample(t)[0], p, atol=1e-15)
    # between rows the acceleration is interpolated linearly
    mid = (t[300] + t[301]) / 2
    assert traj.sample(mid)[2] == pytest.approx((a[300] + a[301]) / 2, abs=1e-9)


@pytest.mark.parametrize(
    "text,phrase",
    [
        ("time,x\n0,0\n", "header"),
        ("t,x_d,v_d,a_d\n0,0,0,0\n", "at least 2"),
        ("t,x_d,v_d,a_d\n0,0,0,0\n0.001,abc,0,0\n", "line 3"),
        ("t,x_d,v_d,a_d\n0,0,0,0\n0.001,nan,0,0\n", "finite"),
        ("t,x_d,v_d,a_d\n0,0,0,0\n0,0,0,0\n", "increase strictly"),
    ],
)
def test_malformed_csv_trajectories_are_refused(tmp_path, text, phrase):
    path = tmp_path / "bad.csv"
    path.write_text(text)
    with pytest.raises(TrajectoryError, match=phrase):
        from_csv(path)


# --------------------------------------------------------------------------
# Bounds: every trajectory is refused, naming the bound, before it is sampled
# --------------------------------------------------------------------------


def config_with(default_config, **sections):
    import dataclasses

    return dataclasses.replace(
        default_config,
        **{name: dataclasses.replace(getattr(default_config, name), **values) for name, values in sections.items()},
    )


@pytest.mark.parametrize("spec, cycles, phrase", [
    ("1000000000mm", None, "at most 1000 mm, got '1000000000mm'"),   # was: a 59.6 GiB MemoryError traceback
    ("1001mm", None, "at most 1000 mm"),
    ("9" * 400 + "mm", None, "at most 1000 mm"),                       # float() of it is inf
    ("55mm", 1_000_000, "cycles must be at most 10000"),              # was: 47 s, 6 GB, then MemoryError
    ("55mm", 1000, "would last 931.5 s; at most 600 s"),
    ("55mm", 10**400, "cycles must be at most 10000"),
])
def test_an_oversized_trajectory_is_refused_naming_the_bound(default_config, spec, cycles, phrase):
    with pytest.raises(TrajectoryError, match=re.escape(phrase)):
        resolve(spec, default_config, cycles=cycles)


def test_the_duration_is_checked_from_the_phases_before_any_segment_is_built(default_config, monkeypatch):
    import rasidctl.method.trajectory as trajectory

    def must_not_build(self):
        raise AssertionError("segments built before the duration was checked")

    monkeypatch.setattr(trajectory.SCurve, "segments", must_not_build)
    long_dwell = config_with(default_config, trajectory={"dwell": 599.0})
    with pytest.raises(TrajectoryError, match="would last"):
        resolve("55mm", long_dwell)
    with pytest.raises(TrajectoryError, match="would last"):
        resolve("55mm", default_config, cycles=9999)


def test_the_tick_bound_follows_the_control_rate(default_config):
    fast = config_with(default_config, rates={"control_hz": 10_000.0, "pd_hz": 20_000.0})
    assert resolve("55mm", fast, cycles=60).duration < 60.0          # 560 000 ticks: allowed
    with pytest.raises(TrajectoryError, match="ticks at 10000 Hz; at most 600000 ticks"):
        resolve("55mm", fast, cycles=100)                             # 93 s but 933 000 ticks


def test_limits_that_overflow_the_s_curve_are_refused_not_an_overflow_error():
    with pytest.raises(TrajectoryError, match="does not have a finite duration"):
        SCurve(0.0, 0.055, 0.5, 1e300, 1e-300).phases()
    with pytest.raises(TrajectoryError, match="would last"):
        repetitive(0.055, 1e-300, 5.0, 100.0, 0.0, 1)


def test_a_spec_with_nul_or_of_megabytes_is_refused(default_config):
    for spec in ("run\0.csv", "x" * 10_000):
        with pytest.raises(TrajectoryError, match="--trajectory: expected a preset") as info:
            resolve(spec, default_config)
        assert len(str(info.value)) < 250


def write_csv_text(tmp_path, text):
    path = tmp_path / "ref.csv"
    path.write_text(text)
    return path


@pytest.mark.parametrize("text, phrase", [
    ("t,x_d,v_d,a_d\n0,0,0,0\n1e9,0,0,0\n", "line 3: t = 1e+09 s, beyond the 600 s"),  # was: a 7.28 TiB MemoryError
    ("t,x_d,v_d,a_d\n0,0,0,0\n1e-9,0,0,0\n", "by at least 1e-06 s"),
    ("t,x_d,v_d,a_d\n0,0,0,0\n0.001,5,0,0\n", "x_d = 5 m, beyond +-1"),
    ("t,x_d,v_d,a_d\n0,0,0,0\n0.001,0,0,1e308\n", "a_d = 1e+308 m/s^2"),
    ("t,x_d,v_d,a_d\n0,0,0,0\n0.001," + "1" * 200_000 + ",0,0\n", "field larger than field limit"),
    ("t,x_d,v_d,a_d\n0,0,0,0\n0.001,0,0\n", "line 3: expected 4 finite numbers"),
])
def test_hostile_csv_references_are_refused_at_their_line(tmp_path, text, phrase):
    with pytest.raises(TrajectoryError, match=re.escape(phrase)) as info:
        from_csv(write_csv_text(tmp_path, text))
    assert "\n" not in str(info.value) and len(str(info.value)) < 300


def test_csv_size_and_row_bounds_are_enforced(tmp_path, monkeypatch):
    import rasidctl.method.trajectory as trajectory

    rows = "t,x_d,v_d,a_d\n" + "".join(f"{k / 1000},0,0,0\n" for k in range(20))
    path = write_csv_text(tmp_path, rows)
    assert from_csv(path).duration == pytest.approx(0.019)
    monkeypatch.setattr(trajectory, "MAX_CSV_ROWS", 10)
    with pytest.raises(TrajectoryError, match="more than 10 data rows"):
        from_csv(path)
    monkeypatch.setattr(trajectory, "MAX_CSV_BYTES", 100)
    with pytest.raises(TrajectoryError, match="larger than 100 bytes"):
        from_csv(path)


def test_a_fifo_as_reference_file_is_refused_without_blocking(tmp_path, default_config):
    import os

    fifo = tmp_path / "ref.csv"
    os.mkfifo(fifo)
    with pytest.raises(TrajectoryError, match=r"is a FIFO \(named pipe\), expected a CSV file"):
        resolve(str(fifo), default_config)


def test_a_csv_reference_longer_than_the_ticks_at_the_control_rate_is_refused(tmp_path, default_config):
    path = write_csv_text(tmp_path, "t,x_d,v_d,a_d\n0,0,0,0\n100,0,0,0\n")
    assert resolve(str(path), default_config).duration == 100.0
    fast = config_with(default_config, rates={"control_hz": 10_000.0, "pd_hz": 20_000.0})
    with pytest.raises(TrajectoryError, match="1000000 ticks at 10000 Hz"):
        resolve(str(path), fast)
