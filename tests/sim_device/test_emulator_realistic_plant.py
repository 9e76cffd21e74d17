"""The realistic plant (sim_device/flexplant.py): each effect does what it claims.

Friction decelerates a coasting base at (F_c + b_v v)/M and then holds it;
stiction holds the base below F_s and lets go above; the amplifier's force
constant scales the momentum the command gives; the second mode rings at its
frequency (base held: exactly the configured one; base free: the coupled
eigenfrequency of the three-coordinate model); the integrator agrees with an
independent fine RK4 of the three-coordinate Lagrange equations; the fused
servo loop is bit-identical to the readable step.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import scipy.linalg

from sim_device.config import load_config, with_changes
from sim_device.flexmodel import Effects, balanced_expm
from sim_device.flexplant import FlexPlant
from sim_device.flexservo import FlexServo
from sim_device.plant import TABLE1, Plant
from sim_device.reference import integrate_flex_reference

H = 1e-4          # the PD sub-step [s]
M = TABLE1.m1 + TABLE1.m2

FULL = Effects(kf=0.95, cog_amp=2.0, cog_wavenumber=2 * math.pi / 0.03, cog_phase=0.3,
               friction=True, fc=4.0, fs=5.0, bv=15.0, mode2=True, w2=2 * math.pi * 304.1,
               zeta2=0.01, p2=-0.1838, meff2=0.3464, filt=True, wf=2 * math.pi * 300.0,
               zf=0.7071, forder=2)
#: the default accelerometer: one pole at 1 kHz (AN-377)
FULL1 = dataclasses.replace(FULL, wf=2 * math.pi * 1000.0, forder=1)


def _dominant_frequency(signal: np.ndarray, dt: float, fmin: float, fmax: float) -> float:
    """Frequency of the largest spectral peak in [fmin, fmax] (Hann window, 16x zero padding,
    parabolic interpolation) [Hz]."""
    x = (signal - signal.mean()) * np.hanning(len(signal))
    n = 16 * len(x)
    spec = np.abs(np.fft.rfft(x, n))
    freqs = np.fft.rfftfreq(n, dt)
    band = np.nonzero((freqs >= fmin) & (freqs <= fmax))[0]
    i = band[np.argmax(spec[band])]
    a, b, c = np.log(spec[i - 1:i + 2])
    return float(freqs[i] + 0.5 * (a - c) / (a - 2 * b + c) * (freqs[1] - freqs[0]))


def test_balanced_expm_matches_scipy_on_the_realistic_plants_badly_scaled_matrix():
    """The held-base generator (pendulum, second mode, a 300 Hz two-pole filter on the
    tip acceleration) spans ten decades; built here independently, its exponential
    by balanced_expm equals scipy's, and so does the plant's own held-base step."""
    plant = FlexPlant(TABLE1, FULL, H)
    k, b, J, L = TABLE1.k, TABLE1.b, plant.coef.J, TABLE1.L
    w2, zw, wf2, zwf = FULL.w2 ** 2, 2 * FULL.zeta2 * FULL.w2, FULL.wf ** 2, 2 * FULL.zf * FULL.wf
    a = np.array([[0, 1, 0, 0, 0, 0], [-k / J, -b / J, 0, 0, 0, 0], [0, 0, 0, 1, 0, 0],
                  [0, 0, -w2, -zw, 0, 0], [0, 0, 0, 0, 0, 1],
                  [-wf2 * L * k / J, -wf2 * L * b / J, -wf2 * w2, -wf2 * zw, -wf2, -zwf]]) * H
    assert np.max(np.abs(a)) / np.min(np.abs(a[a != 0])) > 1e9
    ours = np.array(balanced_expm(a.tolist()))
    ref = scipy.linalg.expm(a)
    assert np.max(np.abs(ours - ref) / np.maximum(np.abs(ref), 1e-300)) < 1e-11
    assert np.allclose(np.array(plant.coef.held)[:, :6], ref, rtol=1e-11, atol=0)


@pytest.mark.parametrize("theta0, effects", [(0.002, FULL), (0.005, FULL), (0.002, FULL1)])
def test_integration_error_against_a_fine_rk4_of_the_three_coordinate_equations(theta0, effects):
    """While the base slides (no velocity reversal) every effect is integrated to
    nanometres: Coulomb + viscous friction, cogging, k_f, the second mode, the
    accelerometer's low-pass -- against RK4 with 10 us steps solving the 3 x 3
    mass matrix, with the undriven forces evaluated at every stage."""
    plant = FlexPlant(TABLE1, effects, H)
    plant.set_state(0.0, theta0, v1=0.3, q=2e-6)
    forces = [20.0 * math.sin(2 * math.pi * 25 * i * H) for i in range(2000)]    # 0.2 s
    ref = integrate_flex_reference(TABLE1, effects, (0.0, theta0, 2e-6, 0.3, 0.0, 0.0, 0.0, 0.0),
                                   forces, H, 10)
    assert min(r[3] for r in ref) > 0.05          # the base never reversed: a smooth problem
    err = np.zeros(4)
    for f, r in zip(forces, ref):
        plant.step(f)
        x1, x2, v1, v2, th = plant.state()
        x2_ref = r[0] + TABLE1.L * math.sin(r[1]) + r[2]
        err = np.maximum(err, [abs(x1 - r[0]), abs(x2 - x2_ref), abs(plant.q - r[2]),
                               abs(plant.y - r[6])])
    assert err[0] < 1e-8 and err[1] < 1e-8          # base and tip: nanometres
    assert err[2] < 1e-10                           # the mode's tip displacement
    assert err[3] < 5e-4                            # accelerometer filter: < 0.5 ADC count


def test_with_every_plant_effect_neutral_the_realistic_plant_is_the_ideal_plant():
    neutral = Effects(filt=True)        # only the filter, which does not act on the plant
    flex = FlexPlant(TABLE1, neutral, H)
    flex.set_state(0.0, 0.002, v1=0.3)
    ideal = Plant(TABLE1, H, x1=0.0, theta=0.002, v1=0.3)
    for i in range(2000):
        f = 60.0 * math.sin(2 * math.pi * 25 * i * H)
        flex.step(f)
        ideal.step(f)
    assert flex.state() == pytest.approx(ideal.state(), rel=1e-10, abs=1e-14)


def _pd_tick(plant: FlexPlant, servo: FlexServo, target: float) -> None:
    """One tick written out: the servo's command, then the PD law with exactly the fused
    loop's arithmetic and FlexPlant.step for every integration step."""
    servo.read_encoder(plant)
    f = servo.command(target, True)
    r, dr, x1q_prev = servo.r, servo.dr, servo.x1q_prev
    for j in range(servo.n):
        if j:
            x1q = math.floor(plant.base()[0] * servo.inv_res + 0.5) * servo.res
            r += dr
            f = servo.kp * (r - x1q) + servo.kdT * (dr - x1q + x1q_prev)
            f = max(-servo.limit, min(servo.limit, f))
            x1q_prev = x1q
        for _ in range(plant.substeps):
            plant.step(f)
    servo.r, servo.x1q_prev, servo.force = r, x1q_prev, f


NO_FRICTION = dataclasses.replace(FULL, friction=False)


@pytest.mark.parametrize("effects, substeps, small_angle", [
    (FULL, 1, False), (FULL, 2, False), (FULL1, 1, False), (FULL, 1, True),
    (NO_FRICTION, 1, False), (dataclasses.replace(NO_FRICTION, cog_amp=0.0, filt=False), 1, False),
    (dataclasses.replace(FULL, mode2=False, cog_amp=0.0), 1, False)])
def test_fused_servo_loop_is_bit_identical_to_the_readable_step(effects, substeps, small_angle):
    """Over a move from rest (stuck), through sliding, to rest again (stuck), with
    every effect on (either accelerometer filter) or some off, and with the small-angle
    pendulum: the same state to the last bit, tick after tick."""
    fused = FlexPlant(TABLE1, effects, H, substeps=substeps, small_angle=small_angle)
    plain = FlexPlant(TABLE1, effects, H, substeps=substeps, small_angle=small_angle)
    s_fused = FlexServo(150000.0, 1200.0, 100.0, 10, 1e-3, 1e-6)
    s_plain = FlexServo(150000.0, 1200.0, 100.0, 10, 1e-3, 1e-6)
    s_fused.reset_reading(fused)
    s_plain.reset_reading(plain)
    transitions = 0
    was = fused.stuck
    for tick in range(600):
        target = 0.01 * min(max((tick - 20) / 200.0, 0.0), 1.0)
        s_fused.read_encoder(fused)
        s_fused.command(target, True)
        s_fused.integrate(fused)
        _pd_tick(plain, s_plain, target)
        names = ("Xc", "Vc", "th", "om", "q", "qd", "stuck", "x1s", "g_prev") + (("y", "yd") if effects.filt else ())
        for name in names:  # (without the filter its output is not used: the fused loop skips it)
            assert getattr(fused, name) == getattr(plain, name), (tick, name)
        assert s_fused.force == s_plain.force, tick
        transitions += fused.stuck != was
        was = fused.stuck
    if effects.friction:
        assert transitions >= 2        # broke away and stuck again: the transitions were tested


def test_friction_decelerates_a_coasting_base_at_the_coulomb_plus_viscous_rate_then_holds_it():
    e = Effects(friction=True, fc=4.0, fs=5.0, bv=15.0)
    plant = FlexPlant(TABLE1, e, H)
    v0 = 0.2
    plant.set_state(0.0, 0.0, v1=v0)
    t, vc, x = [], [], []
    for i in range(8000):                          # 0.8 s, power off
        plant.step(0.0)
        t.append((i + 1) * H)
        vc.append(plant.Vc)
        x.append(plant.base()[0])
    t, vc, x = np.array(t), np.array(vc), np.array(x)
    # the generalised momentum obeys M Vc' = -F_c - b_v v1; v1 ripples about Vc with the
    # beam, so compare with the rigid mass: v = (v0 + Fc/bv) exp(-bv t / M) - Fc/bv
    moving = vc > 0.01
    rigid = (v0 + 4.0 / 15.0) * np.exp(-15.0 * t / M) - 4.0 / 15.0
    assert np.max(np.abs(vc[moving] - rigid[moving])) < 2e-4          # within 0.1 % of v0
    # mean deceleration over the first 0.1 s: (F_c + b_v v_mean) / M
    k = int(0.1 / H)
    decel = (v0 - vc[k - 1]) / t[k - 1]
    v_mean = np.mean(vc[:k])
    assert decel == pytest.approx((4.0 + 15.0 * v_mean) / M, rel=2e-3)
    # it stops where the rigid solution stops, and is then held (stuck, not creeping)
    t_stop = M / 15.0 * math.log(1 + 15.0 * v0 / 4.0)
    d_stop = (M / 15.0) * (v0 + 4.0 / 15.0) * (1 - math.exp(-15.0 * t_stop / M)) - 4.0 / 15.0 * t_stop
    assert plant.stuck
    assert x[-1] == pytest.approx(d_stop, abs=2e-5)
    held = x[t > t_stop + 0.05]
    assert np.ptp(held) == 0.0


def test_stiction_holds_the_base_below_the_breakaway_force_and_lets_go_above_it():
    e = Effects(friction=True, fc=4.0, fs=5.0, bv=15.0)
    below = FlexPlant(TABLE1, e, H)
    above = FlexPlant(TABLE1, e, H)
    for _ in range(2000):
        below.step(4.9)
        above.step(5.1)
    assert below.stuck and below.base() == (0.0, 0.0)
    assert not above.stuck
    # once sliding, Coulomb + viscous oppose: v = (F - F_c)/b_v (1 - exp(-b_v t / M)) (rigid mass)
    x1, v1 = above.base()
    assert v1 > 0 and x1 > 0
    assert above.Vc == pytest.approx((5.1 - 4.0) / 15.0 * (1 - math.exp(-15.0 * 0.2 / M)), rel=0.01)


def test_force_constant_scales_the_momentum_a_command_gives():
    e = Effects(kf=0.95)
    plant = FlexPlant(TABLE1, e, H)
    p0 = plant.momentum()
    for _ in range(1000):                       # 10 N for 0.1 s
        plant.step(10.0)
    assert plant.momentum() - p0 == pytest.approx(0.95 * 10.0 * 0.1, rel=1e-9)


def test_cogging_force_is_periodic_in_position_with_its_amplitude_and_pitch():
    # an unpowered base coasting across the magnets: M Vc' = A sin(2 pi x1 / pitch + phase),
    # so the kinetic energy ripples with the pitch and a peak-to-peak of 2 A / k = A pitch / pi
    e = Effects(cog_amp=2.0, cog_wavenumber=2 * math.pi / 0.03, cog_phase=0.3)
    plant = FlexPlant(TABLE1, e, H)
    plant.set_state(0.0, 0.0, v1=0.5)
    xs, ek = [], []
    for _ in range(3000):                       # 0.3 s, ~5 pitches
        plant.step(0.0)
        xs.append(plant.base()[0])
        ek.append(0.5 * M * plant.Vc ** 2)
    xs, ek = np.array(xs), np.array(ek)
    # energy + cogging potential is constant (the potential of A sin(kx + phase) is (A/k) cos(kx + phase))
    pot = 2.0 / e.cog_wavenumber * np.cos(e.cog_wavenumber * xs + 0.3)
    total = ek + pot
    assert np.ptp(total) < 0.01 * np.ptp(ek)
    assert np.ptp(ek) == pytest.approx(2.0 * 0.03 / math.pi, rel=0.02)
    # its period in position is the pitch
    spacing = _dominant_frequency(ek, float(np.mean(np.diff(xs))), 10.0, 100.0)
    assert 1.0 / spacing == pytest.approx(0.03, rel=0.01)


def test_second_mode_rings_at_its_frequency_with_the_base_held():
    # stiction holds the base: the mode is then exactly q'' + 2 z w q' + w^2 q = 0
    e = dataclasses.replace(FULL, cog_amp=0.0, kf=1.0, filt=False, fs=1e4)
    plant = FlexPlant(TABLE1, e, H)
    plant.set_state(0.0, 0.0, q=1e-6)
    qs = []
    for _ in range(2000):
        plant.step(0.0)
        qs.append(plant.q)
        assert plant.stuck
    qs = np.array(qs)
    w = 2 * math.pi * 304.1
    wd = w * math.sqrt(1 - 0.01 ** 2)
    t = np.arange(1, 2001) * H
    expected = 1e-6 * np.exp(-0.01 * w * t) * (np.cos(wd * t) + 0.01 * w / wd * np.sin(wd * t))
    assert np.max(np.abs(qs - expected)) < 1e-12
    # and it is what the tip shows on top of the (still) beam
    x1, x2, *_ = plant.state()
    assert x2 - x1 - TABLE1.L * math.sin(plant.th) == pytest.approx(qs[-1], abs=1e-18)


def test_second_mode_rings_at_the_coupled_eigenfrequency_with_the_base_free():
    e = dataclasses.replace(FULL, cog_amp=0.0, kf=1.0, friction=False, filt=False)
    plant = FlexPlant(TABLE1, e, H)
    plant.set_state(0.0, 0.0, q=1e-6)
    qs = []
    for _ in range(4000):
        plant.step(0.0)
        qs.append(plant.q)
    measured = _dominant_frequency(np.array(qs), H, 200.0, 450.0)
    # independent: the linear (x1, theta, q) model's eigenvalues
    p = TABLE1
    m_q, c2 = e.meff2 / e.p2 ** 2, e.meff2 / e.p2
    mass = np.array([[M, p.m2 * p.r, c2], [p.m2 * p.r, p.I + p.m2 * p.r ** 2, 0], [c2, 0, m_q]])
    stiff = np.diag([0.0, p.k, m_q * e.w2 ** 2])
    damp = np.diag([0.0, p.b, m_q * 2 * e.zeta2 * e.w2])
    a = np.block([[np.zeros((3, 3)), np.eye(3)],
                  [-np.linalg.solve(mass, stiff), -np.linalg.solve(mass, damp)]])
    freqs = sorted(abs(ev.imag) / (2 * math.pi) for ev in np.linalg.eigvals(a) if ev.imag > 0)
    assert measured == pytest.approx(freqs[-1], rel=2e-3)
    assert freqs[-1] > 304.1                  # a free base stiffens the mode (less mass to move)


@pytest.mark.parametrize("mode, order", [("pendulum", 2), ("mode2", 2), ("pendulum", 1), ("mode2", 1)])
def test_accelerometer_filter_is_the_low_pass_at_its_bandwidth(mode, order):
    """Base held, one mode ringing freely: the tip acceleration is exactly
    Re(A e^(s t)) with s the mode's eigenvalue, so after the filter's own transient its
    output is Re(H(s) A e^(s t)). Two poles at 300 Hz (the datasheet's post filter),
    H(s) = wf^2 / (s^2 + 2 zf wf s + wf^2): at 32 Hz (the pendulum on a held base) a
    0.75 ms lag, at 304 Hz (the second mode) the corner, |H| ~ 0.7. One pole at 1 kHz
    (the sensor's own, the default), H(s) = wf / (s + wf): a 0.16 ms lag, |H| 0.96 at
    304 Hz."""
    e = dataclasses.replace(FULL if order == 2 else FULL1, cog_amp=0.0, kf=1.0, fs=1e4)
    plant = FlexPlant(TABLE1, e, H)
    if mode == "pendulum":
        plant.set_state(0.0, 1e-4)
        J = TABLE1.I + TABLE1.m2 * TABLE1.r ** 2
        s = np.roots([1.0, TABLE1.b / J, TABLE1.k / J])
    else:
        plant.set_state(0.0, 0.0, q=1e-6)
        s = np.roots([1.0, 2 * e.zeta2 * e.w2, e.w2 ** 2])
    s = s[np.argmax(s.imag)]
    ys = []
    for _ in range(600):
        plant.step(0.0)
        assert plant.stuck
        ys.append(plant.y)
    t = np.arange(1, 601) * H
    keep = t > 0.02                         # the filter's own transient: exp(-zf wf t) < 1e-11
    basis = np.column_stack([np.exp(s.real * t) * np.cos(s.imag * t),
                             np.exp(s.real * t) * np.sin(s.imag * t)])[keep]
    (cy, sy), *_ = np.linalg.lstsq(basis, np.array(ys)[keep], rcond=None)
    ratio = complex(cy, -sy)
    # compare with the same fit of the true input over the same window
    ref = FlexPlant(TABLE1, dataclasses.replace(e, filt=False), H)
    if mode == "pendulum":
        ref.set_state(0.0, 1e-4)
    else:
        ref.set_state(0.0, 0.0, q=1e-6)
    a2 = []
    for _ in range(600):
        ref.step(0.0)
        a2.append(ref.sample(0.0)[0])
    (ca, sa), *_ = np.linalg.lstsq(basis, np.array(a2)[keep], rcond=None)
    measured = ratio / complex(ca, -sa)
    wf, zf = e.wf, e.zf
    if order == 2:
        expected = wf ** 2 / (s ** 2 + 2 * zf * wf * s + wf ** 2)
    else:
        expected = wf / (s + wf)
    assert abs(measured) == pytest.approx(abs(expected), rel=1e-4)
    assert np.angle(measured) == pytest.approx(np.angle(expected), abs=1e-4)
    lag, gain = -np.angle(expected) / s.imag, abs(expected)
    if mode == "pendulum":
        assert lag == pytest.approx(0.75e-3 if order == 2 else 0.159e-3, rel=0.03)
    else:
        assert (0.6 < gain < 0.8) if order == 2 else (0.95 < gain < 0.97)


def test_the_drive_builds_the_realistic_plant_only_for_profiles_that_move_it():
    from sim_device.drive import Drive
    assert type(Drive(load_config()).plant) is Plant
    assert type(Drive(with_changes(load_config(), profile="accel-bias+camera-jitter")).plant) is Plant
    assert type(Drive(with_changes(load_config(), profile="friction")).plant) is FlexPlant


def test_the_second_modes_defaults_follow_from_a_clamped_free_beam_with_a_tip_mass():
    """docs/emulator.md §2 "Profiles": a uniform Euler-Bernoulli beam of length L with a
    point tip mass, the tip/beam mass ratio from Table 1's r and L (r = L (m_b/2 + m_t) /
    (m_b + m_t)); frequency equation 1 + cos l cosh l + mu l (cos l sinh l - sin l cosh l)
    = 0. f2 = (l2 / l1)^2 times the emulator's own clamped-base first mode sqrt(k / J) / 2 pi;
    the tip participation and effective mass from the second mode shape."""
    from scipy.integrate import quad
    from scipy.optimize import brentq

    p = TABLE1
    mu = (p.r / p.L - 0.5) / (1 - p.r / p.L)

    def freq_eq(x):
        return 1 + math.cos(x) * math.cosh(x) + mu * x * (math.cos(x) * math.sinh(x) - math.sin(x) * math.cosh(x))

    grid = np.linspace(0.1, 6.0, 600)
    roots = [brentq(freq_eq, a, b) for a, b in zip(grid[:-1], grid[1:]) if freq_eq(a) * freq_eq(b) < 0]
    l1, l2 = roots[:2]
    sigma = (math.cosh(l2) + math.cos(l2)) / (math.sinh(l2) + math.sin(l2))

    def phi(x):
        return math.cosh(l2 * x) - math.cos(l2 * x) - sigma * (math.sinh(l2 * x) - math.sin(l2 * x))

    tip = phi(1.0)
    mass_b = p.m2 / (1 + mu)                      # the beam's share of m2
    modal = mass_b * (quad(lambda x: phi(x) ** 2, 0, 1)[0] + mu * tip ** 2)
    first = mass_b * (quad(phi, 0, 1)[0] + mu * tip)
    gamma = first / modal
    f1 = math.sqrt(p.k / (p.I + p.m2 * p.r ** 2)) / (2 * math.pi)
    r = load_config().realistic
    assert r.mode2_frequency == pytest.approx(f1 * (l2 / l1) ** 2, abs=0.05)
    assert r.mode2_participation == pytest.approx(gamma * tip, abs=5e-5)
    assert r.mode2_effective_mass == pytest.approx(gamma ** 2 * modal, abs=5e-5)
