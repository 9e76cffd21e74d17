"""The drive's safe stop (sim_device.stop): the estimate, the jerk-limited
profile against its closed form, and the stop on the true plant -- distance
within the bound, force within the limit, smooth start, at rest before
power-off, bounded in time -- for DISABLE, ESTOP, the watchdog and travel."""

from __future__ import annotations

import math

import pytest

from firmware_protocol import Disable, DriveState, Enable, Estop, FaultCode, Hello, Setpoint

from sim_device.config import load_config, with_changes
from sim_device.drive import Drive
from sim_device.errors import ConfigError
from sim_device.stop import (Estimator, StopProfile, fit_weights, stop_distance, stop_reach,
                             stop_time)
from sim_device.stopsweep import MOVES, Move, bound, host_death_bound, run_case, sweep

A, J, T = 5.0, 200.0, 1e-3
S = 0x5AFE


# ------------------------------------------------------------------ estimate

def test_the_quadratic_fit_recovers_position_velocity_and_acceleration_exactly():
    wx, wv, wa = fit_weights(10)
    ys = [3.0 + 2.0 * t + 0.25 * t * t for t in range(-9, 1)]   # x(t) in counts, t in ticks
    assert sum(w * y for w, y in zip(wx, ys)) == pytest.approx(3.0, abs=1e-9)
    assert sum(w * y for w, y in zip(wv, ys)) == pytest.approx(2.0, abs=1e-9)
    assert sum(w * y for w, y in zip(wa, ys)) == pytest.approx(0.5, abs=1e-9)


def _quantised_history(v: float, a: float, n: int = 40) -> Estimator:
    est = Estimator(1e-6, T)
    for i in range(n):
        t = (i - (n - 1)) * T
        est.ring[i & 15] = math.floor((0.01 + v * t + 0.5 * a * t * t) / 1e-6 + 0.5)
    return est


@pytest.mark.parametrize("v, a", [(0.4137, 0.0), (0.2219, -4.7), (-0.3311, 2.5), (0.0007, 0.0)])
def test_the_estimate_from_1_um_counts_beats_a_one_tick_difference(v, a):
    est = _quantised_history(v, a)
    x, v_hat, a_hat = est.estimate(39)
    assert abs(v_hat - v) < 0.5e-3 and abs(a_hat - a) < 0.15       # 10 ms of 1 um counts
    one_tick = (est.ring[39 & 15] - est.ring[38 & 15]) * 1e-6 / T
    if not a:   # the rest test's speed: a line over 16 readings
        assert est.speed(39) == pytest.approx(abs(v), abs=0.1e-3)
    if a:
        # the one-tick difference is the speed half a tick ago and knows no acceleration
        assert abs(one_tick - v) > abs(v_hat - v)


# ------------------------------------------------------------------ profile

STATES = [(v, a) for v in (0.0, 0.002, 0.05, 0.2, 0.41, 1.0, -0.41)
          for a in (-9.5, -5.0, -1.0, 0.0, 1.0, 5.0, 9.5)]


@pytest.mark.parametrize("v, a", STATES)
def test_the_profile_comes_to_rest_within_the_jerk_limit_and_matches_its_closed_form(v, a):
    p = StopProfile(0.0, v, a, A, J, T)
    acc = [a]
    n = 0
    while not p.done:
        p.advance()
        acc.append(p.a)
        n += 1
        assert n < 2000
    assert p.v == 0.0 and p.a == 0.0
    assert p.max_jerk <= J * (1 + 1e-9)                     # never beyond the jerk limit
    assert max(abs(x) for x in acc) <= max(A, abs(a)) + 1e-9
    # discrete switching is at most a tick off the continuous profile: at most
    # a tick of travel at the profile's top speed (|v| + a^2 / 2J)
    tol = (abs(v) + a * a / (2 * J)) * T + 5e-6
    assert p.p == pytest.approx(stop_distance(v, a, A, J), abs=tol)
    assert n * T == pytest.approx(stop_time(v, a, A, J), abs=3 * T)


def test_closed_forms_are_the_textbook_jerk_limited_stop():
    v = 0.41                                                # v >= A^2 / J: -A is reached
    assert stop_distance(v, 0.0, A, J) == pytest.approx(v * v / (2 * A) + v * A / (2 * J))
    assert stop_time(v, 0.0, A, J) == pytest.approx(v / A + A / J)
    v = 0.05                                                # below: triangular deceleration
    assert stop_distance(v, 0.0, A, J) == pytest.approx(v * math.sqrt(v / J))
    assert stop_distance(-0.41, -2.0, A, J) == pytest.approx(-stop_distance(0.41, 2.0, A, J))
    # still accelerating adds the ramp-down; braking already shortens it
    assert stop_reach(0.41, 5.0, A, J) > stop_reach(0.41, 0.0, A, J) > stop_reach(0.41, -5.0, A, J)


def test_a_late_state_passes_through_rest_instead_of_exceeding_the_jerk_limit():
    # braking hard at low speed: v < a^2 / 2J, the full jerk cannot zero a before v
    v, a = 0.05, -9.5
    p = StopProfile(0.0, v, a, A, J, T)
    xs = []
    while not p.done:
        xs.append(p.advance())
    assert p.max_jerk <= J * (1 + 1e-9)
    assert max(xs) == pytest.approx(stop_reach(v, a, A, J), abs=1e-5)
    assert xs[-1] < max(xs)                                  # it came back a little


# ------------------------------------------------------------------ on the plant

CFG = load_config()
PRESET = Move(0.41, 5.0, 100.0)       # the 55 mm preset's limits


@pytest.mark.parametrize("trigger", [40, 80, 120, 160, 200, 240])
def test_disable_mid_move_stops_within_the_bound_the_force_limit_and_at_rest(trigger):
    r = run_case(CFG, PRESET, trigger, "disable")
    assert r["distance"] <= r["bound"]
    assert r["peak_force"] < CFG.drive.force_limit and r["ticks_at_limit"] == 0
    assert r["at_rest"] is True
    assert r["drift"] < 0.1e-3 and abs(r["com_speed_off"]) < 0.3e-3     # 0.5 s after power-off
    assert r["ticks_to_off"] <= 1000 * (stop_time(abs(r["v_est"]), 5.0, A, J)
                                        + CFG.drive.stop_hold_max) + 5


def _run_until_stopping(trigger=130, **drive):
    """A drive on the preset move, DISABLEd at ``trigger``; the forces around it."""
    cfg = with_changes(CFG, drive=drive) if drive else CFG
    forces = []

    class Spy(Drive):
        def tick(self, out):
            super().tick(out)
            forces.append(self.row.force)

    import sim_device.stopsweep as sw
    real = sw.Drive
    sw.Drive = Spy
    try:
        r = run_case(cfg, PRESET, trigger, "disable")
    finally:
        sw.Drive = real
    return r, forces[1:]                                 # forces[0]: the enable tick


@pytest.mark.parametrize("trigger", [60, 130, 200])   # accelerating at 5 m/s^2, cruising, braking
def test_the_stop_starts_without_a_force_step(trigger):
    # F_1 jumps by ~12 N whenever the 1 um count toggles inside a sub-step
    # (kd / T_pd x 1 um): compare 5-tick means. Resetting the target to the
    # measured position (the old stop) dropped the ~59 N of the acceleration.
    r, forces = _run_until_stopping(trigger)
    k = r["trigger"]
    before, after = sum(forces[k - 5:k]) / 5, sum(forces[k:k + 5]) / 5
    assert abs(after - before) < 6.0


def test_estop_uses_the_estop_limits_and_stays_inside_the_force_limit():
    for trigger in (60, 130, 200):
        r = run_case(CFG, PRESET, trigger, "estop")
        assert r["distance"] <= r["bound"] and r["peak_force"] < CFG.drive.force_limit
        normal = run_case(CFG, PRESET, trigger, "disable")
        assert r["distance"] < normal["distance"]           # faster than the normal stop


def test_host_death_on_the_watchdog_path_stays_within_its_bound():
    c20 = with_changes(CFG, drive={"watchdog_ticks": 20})
    for trigger in (100, 140, 180):
        r = run_case(c20, PRESET, trigger, "host death")
        assert r["distance"] <= r["bound"]
        # the 15 scheduled ticks were followed, then 20 missed: WATCHDOG at the 20th
        assert r["stop_tick_offset"] == 15 - 1 + 20
        assert r["at_rest"] is True


def test_the_measured_sweep_never_exceeds_the_bound_or_the_force_limit():
    for kind in ("disable", "estop"):
        for mv in MOVES[:3]:
            results = sweep(CFG, kind, mv, 25)
            assert all(r["distance"] <= r["bound"] for r in results), (kind, mv)
            assert all(r["peak_force"] <= CFG.drive.force_limit for r in results)
            assert all(r["at_rest"] for r in results)


def test_the_hold_powers_off_after_stop_hold_max_when_rest_never_comes():
    cfg = with_changes(CFG, drive={"rest_speed": 1e-9, "stop_hold_max": 0.2})
    r = run_case(cfg, PRESET, 130, "disable")
    assert r["at_rest"] is False and r["hold_ticks"] == 200


def _drive(**drive):
    d = Drive(with_changes(CFG, drive=drive) if drive else CFG)
    d.receive(Hello(version_major=1, version_minor=0, session=S))
    d.receive(Enable(session=S))
    d.tick([])
    return d


def _travel_case(room_beyond_estop: float, trigger: int = 160):
    """DISABLE at top speed with travel_max this far beyond where ESTOP ends."""
    free = run_case(CFG, PRESET, trigger, "disable")
    estop = run_case(CFG, PRESET, trigger, "estop")
    travel_max = free["x_trigger"] + estop["distance"] + room_beyond_estop
    cfg = with_changes(CFG, drive={"travel_max": travel_max})
    return free, estop, travel_max, run_case(cfg, PRESET, trigger, "disable")


def test_a_stop_heading_past_the_travel_limit_uses_the_estop_limits_and_stays_inside():
    free, estop, travel_max, r = _travel_case(3e-3)
    assert free["x_trigger"] + free["distance"] > travel_max       # the normal stop would not fit
    assert r["decel"] == CFG.drive.estop_decel and r["fits_travel"] is True
    assert r["x_trigger"] + r["distance"] <= travel_max
    assert r["distance"] <= r["bound"] and r["at_rest"] is True


def test_a_stop_that_cannot_fit_the_travel_ends_past_it_without_snapping_back():
    free, estop, travel_max, r = _travel_case(-5e-3)
    assert r["decel"] == CFG.drive.estop_decel and r["fits_travel"] is False
    assert r["x_trigger"] + r["distance"] > travel_max             # it could not help it
    assert r["distance"] <= r["bound"]                             # but it stopped as planned
    assert r["peak_force"] < CFG.drive.force_limit                # no snap back at the limit
    assert r["rest_offset"] > r["distance"] - 1.5e-3               # and no return


def test_estop_during_a_stop_switches_to_the_estop_limits():
    d = _drive()
    for i in range(40):
        d.receive(Setpoint(for_tick=d.tick_no - 1, position_counts=round(300 * (i + 1))))
        d.tick([])
    d.receive(Disable())
    d.tick([])
    assert d.stop.profile.A == CFG.drive.stop_decel
    d.receive(Estop())
    d.tick([])
    assert d.stop.profile.A == CFG.drive.estop_decel and d.fault_flags


def test_host_gone_latches_comms_only_while_enabled():
    d = _drive()
    d.host_gone()
    assert d.state == DriveState.STOPPING and d.fault_flags == 1 << (FaultCode.COMMS - 1)
    d2 = _drive()
    d2.receive(Disable())
    d2.tick([])
    d2.host_gone()                                        # already stopping: goes on as it is
    assert d2.fault_flags == 0
    for _ in range(2000):
        d2.tick([])
    assert d2.state == DriveState.DISABLED


def test_shutdown_stops_an_enabled_drive_to_disabled():
    d = _drive()
    d.shutdown()
    for _ in range(2000):
        d.tick([])
    assert d.state == DriveState.DISABLED and d.fault_flags == 0
    assert d.stop.record["cause"] == "SHUTDOWN" and d.stop.record["at_rest"] is True


def test_the_analytic_bounds_are_finite_and_ordered():
    assert bound(CFG, 0.412, 5.0) < bound(CFG, 0.5, 5.0) < bound(CFG, 1.0, 9.5) < math.inf
    c20 = with_changes(CFG, drive={"watchdog_ticks": 20})
    assert host_death_bound(c20, 0.412, 5.0, 15) > bound(CFG, 0.412, 5.0)


@pytest.mark.parametrize("changes, expected", [
    ({"stop_hold": 0.5, "stop_hold_max": 0.1}, "stop_hold_max: must be >= drive.stop_hold"),
    ({"stop_jerk": 0}, "stop_jerk: expected a number > 0"),
    ({"rest_ticks": 0}, "rest_ticks: expected a whole number >= 1 [tick], got 0"),
    ({"stop_hold_max": 11}, "stop_hold_max: expected a number <= 10 [s], got 11"),
])
def test_stop_settings_are_validated(tmp_path, changes, expected):
    import yaml
    f = tmp_path / "c.yaml"
    f.write_text(yaml.safe_dump({"drive": changes}))
    with pytest.raises(ConfigError, match=expected.replace("[", r"\[").replace("]", r"\]")):
        load_config(f)
