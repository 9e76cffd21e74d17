"""Input shapers: impulse sequences, residual vibration, the shaped trajectory, the beam mode."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rasidctl.config import PDGains
from rasidctl.errors import DesignError
from rasidctl.method.model import analyse, pendulum_state_space
from rasidctl.method.shaping import (SHAPERS, ei, mzv, pd_beam_mode, residual_vibration, shape_trajectory, shaper, zv,
                              zvd)
from rasidctl.method.trajectory import TrajectoryError, repetitive, resolve

MODES = [(33.7, 0.078), (10.0, 0.0), (40.0, 0.1), (60.0, 0.2), (25.0, 0.4)]


def damped_period(f, zeta):
    return 1.0 / (f * math.sqrt(1.0 - zeta * zeta))


@pytest.mark.parametrize("name", SHAPERS)
@pytest.mark.parametrize("f, zeta", MODES)
def test_amplitudes_are_positive_and_sum_to_one_and_times_rise_from_zero(name, f, zeta):
    s = shaper(name, f, zeta)
    assert sum(s.amplitudes) == pytest.approx(1.0, abs=1e-12)
    assert min(s.amplitudes) > 0.0
    assert s.times[0] == 0.0 and all(b > a for a, b in zip(s.times, s.times[1:]))
    assert s.delay == pytest.approx(sum(a * t for a, t in zip(s.amplitudes, s.times)))
    assert 0.0 < s.delay < s.duration == s.times[-1]


@pytest.mark.parametrize("name", ["zv", "zvd", "mzv"])
@pytest.mark.parametrize("f, zeta", MODES)
def test_zv_zvd_mzv_leave_no_vibration_at_the_design_mode(name, f, zeta):
    s = shaper(name, f, zeta)
    assert residual_vibration(s, f)[0] < 1e-12
    # and a 10 % frequency error leaves some (the measure can tell)
    assert residual_vibration(s, 1.1 * f)[0] > 1e-3


@pytest.mark.parametrize("f, zeta", MODES)
@pytest.mark.parametrize("tolerance", [0.05, 0.02, 0.1])
def test_ei_leaves_its_tolerance_at_the_mode_as_a_hump_between_two_zeros(f, zeta, tolerance):
    s = ei(f, zeta, tolerance)
    v = residual_vibration(s, f * np.linspace(0.0, 2.0, 20001))
    centre = residual_vibration(s, f)[0]
    assert centre == pytest.approx(tolerance, abs=1e-9)
    # a local maximum at the mode: flat there, lower on both sides
    step = 1e-4 * f
    assert residual_vibration(s, f + step)[0] < centre and residual_vibration(s, f - step)[0] < centre
    assert abs(residual_vibration(s, f + step)[0] - residual_vibration(s, f - step)[0]) < 1e-7
    # two zeros, one below and one above the mode
    below, above = v[: 10000], v[10001:]
    assert below.min() < 1e-4 and above.min() < 1e-4


def test_zvd_sensitivity_is_flat_at_the_mode_and_zv_is_not():
    f, zeta, h = 33.7, 0.078, 1e-3
    slope = {name: (residual_vibration(shaper(name, f, zeta), f * (1 + h))[0]
                    - residual_vibration(shaper(name, f, zeta), f * (1 - h))[0]) / (2 * h) for name in SHAPERS}
    assert abs(slope["zvd"]) < 1e-5  # V and dV/dω vanish at the mode
    assert residual_vibration(zv(f, zeta), f * (1 + h))[0] > 1e-3  # ZV's V is a V-shaped notch: it rises at once
    # ZVD's V grows quadratically: 1 % off gives a hundredth of what 10 % off gives
    s = zvd(f, zeta)
    ratio = residual_vibration(s, 1.01 * f)[0] / residual_vibration(s, 1.1 * f)[0]
    assert 0.005 < ratio < 0.02


def test_the_insensitive_band_widens_from_zv_to_mzv_to_zvd_to_ei():
    """Frequency band (relative) with V ≤ 5 %, undamped: the textbook 0.06 (ZV), 0.29 (ZVD), 0.40 (EI)."""
    r = np.linspace(0.5, 1.5, 20001)

    def width(s):
        ok = residual_vibration(s, 30.0 * r) <= 0.05
        lo = hi = int(np.argmin(np.abs(r - 1.0)))
        while lo > 0 and ok[lo - 1]:
            lo -= 1
        while hi < r.size - 1 and ok[hi + 1]:
            hi += 1
        return r[hi] - r[lo]

    widths = [width(shaper(name, 30.0, 0.0)) for name in ("zv", "mzv", "zvd", "ei")]
    assert widths == sorted(widths)
    assert widths[0] == pytest.approx(0.064, abs=0.002)
    assert widths[2] == pytest.approx(0.287, abs=0.002)
    assert widths[3] == pytest.approx(0.399, abs=0.002)


def test_undamped_shapers_are_the_closed_forms():
    f, period = 25.0, 0.04
    assert zv(f).amplitudes == pytest.approx((0.5, 0.5)) and zv(f).times == pytest.approx((0.0, period / 2))
    assert zvd(f).amplitudes == pytest.approx((0.25, 0.5, 0.25))
    assert zvd(f).times == pytest.approx((0.0, period / 2, period))
    assert ei(f, 0.0, 0.05).amplitudes == pytest.approx((1.05 / 4, 0.95 / 2, 1.05 / 4), abs=1e-12)
    assert ei(f, 0.0, 0.05).times == pytest.approx((0.0, period / 2, period), abs=1e-12)
    a = 1 - 1 / math.sqrt(2)
    assert mzv(f).amplitudes == pytest.approx((a, math.sqrt(2) - 1, a))
    assert mzv(f).times == pytest.approx((0.0, 0.375 * period, 0.75 * period))


# Klipper's shapers (klippy/extras/shaper_defs.py, get_zv/zvd/mzv/ei_shaper, amplitudes
# normalised to sum 1 as its input_shaper applies them), evaluated by hand from its
# published formulas: (f [Hz], ζ) → amplitudes, times in damped periods T_d.
KLIPPER = {
    (40.0, 0.1): {"zv": (0.578286, 0.421714), "zvd": (0.334415, 0.487743, 0.177843),
                  "mzv": (0.365128, 0.407489, 0.227383), "ei": ((0.35488, 0.45300, 0.19212), 0.5047)},
    (25.0, 0.0): {"zv": (0.5, 0.5), "zvd": (0.25, 0.5, 0.25), "mzv": (0.292893, 0.414214, 0.292893),
                  "ei": ((0.26216, 0.47561, 0.26223), 0.4999)},
    (60.0, 0.2): {"zv": (0.655042, 0.344958), "zvd": (0.429079, 0.451924, 0.118996),
                  "mzv": (0.443181, 0.387453, 0.169366), "ei": ((0.46070, 0.40516, 0.13415), 0.51391)},
}
KLIPPER_TIMES = {"zv": (0.0, 0.5), "zvd": (0.0, 0.5, 1.0), "mzv": (0.0, 0.375, 0.75)}


@pytest.mark.parametrize("mode", sorted(KLIPPER))
def test_zv_zvd_mzv_equal_klippers_and_ei_its_curve_fit(mode):
    f, zeta = mode
    td = damped_period(f, zeta)
    for name in ("zv", "zvd", "mzv"):
        s = shaper(name, f, zeta)
        assert s.amplitudes == pytest.approx(KLIPPER[mode][name], abs=1e-6)
        assert np.array(s.times) / td == pytest.approx(KLIPPER_TIMES[name], abs=1e-12)
    # Klipper's EI is Singhose's fit (t3 = T_d exactly); ours solves the EI conditions
    amplitudes, t2 = KLIPPER[mode]["ei"]
    s = ei(f, zeta)
    assert s.amplitudes == pytest.approx(amplitudes, abs=1e-3)
    assert s.times[1] / td == pytest.approx(t2, abs=0.01)
    assert s.times[2] / td == pytest.approx(1.0, abs=0.015)


@pytest.mark.parametrize("name", SHAPERS)
@pytest.mark.parametrize("error", [0.8, 0.95, 1.0, 1.07, 1.3])
def test_residual_vibration_is_what_a_shaped_step_leaves_on_a_damped_oscillator(name, error):
    """Independent of the formula: the step response of ÿ + 2ζω ẏ + ω² y = ω² u, summed over the
    impulses, rings after the last one with V times the unshaped step issued at the last impulse."""
    f, zeta = 33.7, 0.078
    s = shaper(name, f, zeta)
    w = 2 * math.pi * f * error
    wd = w * math.sqrt(1 - zeta ** 2)

    def step(t):
        t = np.maximum(t, 0.0)
        return 1.0 - np.exp(-zeta * w * t) * (np.cos(wd * t) + zeta / math.sqrt(1 - zeta ** 2) * np.sin(wd * t))

    t = s.duration + np.linspace(0.0, 2 * 2 * math.pi / wd, 4001)
    shaped = sum(a * step(t - ti) for a, ti in zip(s.amplitudes, s.times)) - 1.0
    # the ringing amplitude of the unshaped step issued at the last impulse (Singer & Seering's reference)
    envelope = np.exp(-zeta * w * (t - s.duration)) / math.sqrt(1 - zeta ** 2)
    measured = np.max(np.abs(shaped) / envelope)
    assert measured == pytest.approx(residual_vibration(s, f * error, zeta)[0], abs=2e-4)


def test_impossible_modes_are_refused():
    for bad in (0.0, -1.0, math.nan, math.inf):
        with pytest.raises(DesignError, match="frequency"):
            zv(bad, 0.0)
    for bad in (-0.1, 0.5, math.nan):
        with pytest.raises(DesignError, match="damping"):
            zvd(30.0, bad)
    with pytest.raises(DesignError, match="tolerance"):
        ei(30.0, 0.05, 0.0)
    with pytest.raises(ValueError, match="unknown shaper"):
        shaper("zvdd", 30.0)


# ---------------------------------------------------------------- the shaped trajectory


@pytest.fixture(scope="module")
def move(default_config):
    return resolve("55mm", default_config, cycles=1)


@pytest.mark.parametrize("name", SHAPERS)
def test_shaped_command_is_the_advanced_superposition_and_rests_where_the_move_does(move, name):
    s = shaper(name, 33.7, 0.078)
    shaped = shape_trajectory(move, s, 1000.0)
    assert shaped.pre_ticks == shaped.post_ticks == 0  # the 0.2 s dwells cover τ and t_n − τ
    assert shaped.tip is move and shaped.command.duration == pytest.approx(move.duration)
    t = np.random.default_rng(1).uniform(0.0, move.duration, 500)
    direct = sum(a * move.sample(t - ti + s.delay)[0] for a, ti in zip(s.amplitudes, s.times))
    assert np.max(np.abs(shaped.command.sample(t)[0] - direct)) < 1e-12
    x, v, a, _ = shaped.command.sample(np.array([0.0, move.duration]))
    assert x == pytest.approx(move.sample(np.array([0.0, move.duration]))[0], abs=1e-12)
    assert np.all(v == 0.0) and np.all(a == 0.0)


def test_shaped_command_has_no_lag_only_the_second_moment_and_is_never_faster():
    move = repetitive(0.2, 0.5, 5.0, 100.0, 0.2, 1)  # reaches 0.5 m/s and cruises
    s = zvd(33.7, 0.078)
    command = shape_trajectory(move, s, 1000.0).command
    t = np.linspace(0.0, move.duration, 200001)
    x_d, v_d, a_d, _ = move.sample(t)
    x_s, v_s, a_s, _ = command.sample(t)
    # where x_d is linear over the whole shaper window the centroid advance leaves no error
    # where x_d is quadratic over the whole shaper window (constant acceleration, here
    # 0 or ±5 m/s²) the centroid advance leaves exactly ẍ_d Σ A_i (t_i − τ)² / 2: no lag
    second = sum(a * (ti - s.delay) ** 2 for a, ti in zip(s.amplitudes, s.times))
    quadratic = np.ones_like(t, dtype=bool)
    for ti in s.times:
        quadratic &= move.sample(t - ti + s.delay)[2] == a_d
    accelerating = quadratic & (np.abs(a_d) == 5.0)
    cruising = quadratic & (a_d == 0.0) & (np.abs(v_d) > 0.499)
    assert accelerating.sum() > 1000 and cruising.sum() > 1000
    np.testing.assert_allclose((x_s - x_d)[quadratic], a_d[quadratic] * second / 2, atol=1e-12)
    assert np.max(np.abs(x_s - x_d)) <= 5.0 * second / 2 * 1.001
    # a convex combination of time shifts: no faster, no harder
    assert np.max(np.abs(v_s)) <= np.max(np.abs(v_d)) + 1e-12
    assert np.max(np.abs(a_s)) <= np.max(np.abs(a_d)) + 1e-12


def test_shaped_velocity_and_acceleration_are_those_of_its_position(move):
    command = shape_trajectory(move, mzv(33.7, 0.078), 1000.0).command
    h = 1e-6
    t = np.random.default_rng(2).uniform(0.01, move.duration - 0.01, 2000)
    x0, v0, a0, j0 = command.sample(t)
    xp, vp, ap, _ = command.sample(t + h)
    xm, vm, am, _ = command.sample(t - h)
    assert np.max(np.abs((xp - xm) / (2 * h) - v0)) < 1e-6
    assert np.max(np.abs((vp - vm) / (2 * h) - a0)) < 1e-5
    smooth = np.abs((ap - am) / (2 * h) - j0) < 1e-3  # away from the jerk steps
    assert smooth.mean() > 0.99


def test_a_move_without_rests_gets_whole_ticks_before_and_after(default_config):
    move = repetitive(0.055, 0.5, 5.0, 100.0, 0.0, 1)
    s = zvd(33.7, 0.078)
    shaped = shape_trajectory(move, s, 1000.0)
    assert shaped.pre_ticks == math.ceil(s.delay * 1000)
    assert shaped.post_ticks == math.ceil((s.duration - s.delay) * 1000)
    lead_in = shaped.pre_ticks / 1000.0
    assert shaped.tip.duration == pytest.approx(move.duration + (shaped.pre_ticks + shaped.post_ticks) / 1000.0)
    t = np.linspace(0.0, shaped.tip.duration, 5001)
    # the tip trajectory is the move delayed by the lead-in, the command starts and ends at rest
    assert np.max(np.abs(shaped.tip.sample(t)[0] - move.sample(t - lead_in)[0])) < 1e-12
    x, v, a, _ = shaped.command.sample(np.array([0.0, shaped.command.duration]))
    assert np.all(v == 0.0) and np.all(a == 0.0) and x == pytest.approx([0.0, 0.0], abs=1e-12)


def test_a_shaped_move_beyond_the_duration_bound_is_refused():
    cycle = repetitive(0.01, 0.5, 5.0, 100.0, 0.0, 1).duration
    move = repetitive(0.01, 0.5, 5.0, 100.0, 0.0, int(599.9 // cycle))  # just under 600 s, no rests
    assert 599.0 < move.duration <= 600.0
    with pytest.raises(TrajectoryError, match="600"):
        shape_trajectory(move, zvd(1.0, 0.0), 1000.0)  # a 1 s shaper: ~0.5 s before and after


# ---------------------------------------------------------------- the mode to shape


def test_beam_mode_is_the_closed_loop_pair_where_the_tip_swings_over_a_held_base(default_config):
    f, zeta = pd_beam_mode(default_config.plant, default_config.pd)
    ss = pendulum_state_space(default_config.plant)
    closed = ss.A - ss.B @ np.array([[default_config.pd.kp, 0, default_config.pd.kd, 0]])
    poles = np.linalg.eigvals(closed)
    pole = 2 * math.pi * f * (-zeta + 1j * math.sqrt(1 - zeta ** 2))
    assert np.min(np.abs(poles - pole)) < 1e-9 * abs(pole)
    assert f == pytest.approx(33.71, abs=0.01) and zeta == pytest.approx(0.0781, abs=1e-4)
    # not the servo mode (the other pair, 19.1 Hz)
    others = [p for p in poles if p.imag > 0 and abs(p - pole) > 1.0]
    assert abs(others[0]) / (2 * math.pi) == pytest.approx(19.06, abs=0.01)


def test_a_stiff_drive_holds_the_base_and_the_beam_mode_tends_to_the_clamped_one(default_config):
    clamped = analyse(default_config.plant).clamped_frequency_hz
    f, _ = pd_beam_mode(default_config.plant, PDGains(kp=1e8, kd=2e4))
    assert f == pytest.approx(clamped, rel=0.01)
    # a soft drive: the base moves with the beam, the mode tends to the free-base one (higher)
    free = analyse(default_config.plant).mode_frequency_hz
    f_soft, _ = pd_beam_mode(default_config.plant, PDGains(kp=1.0, kd=0.1))
    assert f_soft == pytest.approx(free, rel=0.01) and free > clamped
