"""The emulator's plant: its own equations of motion checked against the paper
(Eq. 4), against physics (energy, momentum) and against a fine reference."""

from __future__ import annotations

import math
import random

import numpy as np
import pytest
import scipy.linalg

from sim_device.pd import Servo, pd_force
from sim_device.plant import TABLE1, Plant, PlantParams, expm, zoh_coefficients
from sim_device.reference import integrate_reference, lagrange_rhs

H = 1e-4   # PD sub-step [s]


def paper_eq4(p: PlantParams):
    """Eq. 4 written out from the paper's printed a, c, d, e, delta."""
    m1, m2, L, r, I, k, b = p.m1, p.m2, p.L, p.r, p.I, p.k, p.b
    delta = -m1 * L * (I + m2 * r ** 2) - m2 * I * L
    a = m2 * r / delta
    c = (m1 * L + m2 * (L - r)) / delta
    d = -L * (I + m2 * r ** 2) / delta
    e = L * (m2 * r * (L - r) - I) / delta
    A = np.array([[0, 0, 1, 0], [0, 0, 0, 1],
                  [a * k, -a * k, a * b, -a * b], [-c * k, c * k, -c * b, c * b]])
    B = np.array([0, 0, d, e])
    return A, B


@pytest.mark.parametrize("params", [TABLE1, PlantParams(m2=2.95), PlantParams(m1=5, r=0.3, I=0.2)])
@pytest.mark.parametrize("small_angle", [False, True])
def test_linearisation_of_own_equations_equals_paper_eq4(params, small_angle):
    A, B = Plant(params, H, small_angle=small_angle).linearised()
    A_p, B_p = paper_eq4(params)
    np.testing.assert_allclose(np.array(A), A_p, rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(np.array(B), B_p, rtol=1e-9, atol=1e-15)


def test_small_angle_plant_is_the_exact_zoh_discretisation_of_eq4():
    A_p, B_p = paper_eq4(TABLE1)
    M = np.zeros((5, 5))
    M[:4, :4] = A_p * H
    M[:4, 4] = B_p * H
    E = scipy.linalg.expm(M)
    rng = random.Random(3)
    for _ in range(5):
        x1, th, v1, om = (rng.uniform(-0.01, 0.01), rng.uniform(-1e-3, 1e-3),
                          rng.uniform(-0.1, 0.1), rng.uniform(-0.3, 0.3))
        force = rng.uniform(-100, 100)
        p = Plant(TABLE1, H, small_angle=True, x1=x1, theta=th, v1=v1, omega=om)
        X0 = np.array([x1, x1 + TABLE1.L * th, v1, v1 + TABLE1.L * om])
        p.step(force)
        X1 = E[:4, :4] @ X0 + E[:4, 4] * force
        x1n, x2n, v1n, v2n, _ = p.state()
        np.testing.assert_allclose([x1n, x2n, v1n, v2n], X1, rtol=1e-10, atol=1e-15)


def test_pure_python_expm_matches_scipy():
    plant = Plant(TABLE1, H)
    aug = [[0.0, H, 0.0, 0.0], [plant.a_th * H, plant.a_om * H, H, 0.0],
           [0.0, 0.0, 0.0, 1.0], [0.0, 0.0, 0.0, 0.0]]
    np.testing.assert_allclose(np.array(expm(aug)), scipy.linalg.expm(np.array(aug)),
                               rtol=1e-13, atol=1e-18)
    coef = zoh_coefficients(plant.a_th, plant.a_om, H)
    assert coef == plant.coef


def test_free_undamped_plant_conserves_energy_within_integrator_error():
    # 0.05 rad is ~25x the beam deflection of a 55 mm move: nonlinear terms matter.
    p = Plant(PlantParams(b=0.0), H, theta=0.05, v1=0.02)
    e0 = p.energy()
    drift = 0.0
    for _ in range(10000):          # 1 s, ~34 oscillations
        p.step(0.0)
        drift = max(drift, abs(p.energy() - e0) / e0)
    assert drift < 1e-6, drift


def test_total_momentum_changes_only_by_the_applied_force():
    rng = random.Random(7)
    forces = [rng.uniform(-100, 100) for _ in range(2000)]
    p = Plant(TABLE1, H, theta=0.01, omega=0.5)
    p0 = p.momentum()
    impulse = 0.0
    for f in forces:
        p.step(f)
        impulse += f * H
        assert abs(p.momentum() - p0 - impulse) < 1e-9
    # the independent Lagrange integrator agrees (not a tautology there)
    state = (0.0, 0.01, -TABLE1.m2 * TABLE1.r * 0.5 / (TABLE1.m1 + TABLE1.m2), 0.5)
    ref = integrate_reference(TABLE1, state, forces[:200], H, 4)

    def mom(s):
        return (TABLE1.m1 + TABLE1.m2) * s[2] + TABLE1.m2 * TABLE1.r * math.cos(s[1]) * s[3]

    assert abs(mom(ref[-1]) - mom(state) - sum(forces[:200]) * H) < 1e-9


@pytest.mark.parametrize("theta0, x1_tol, th_tol", [
    (0.002, 1e-12, 1e-11),     # realistic amplitude: picometres
    (0.05, 2e-9, 2e-8),        # large amplitude: nonlinear residual dominates
])
def test_integration_error_against_fine_rk4_reference(theta0, x1_tol, th_tol):
    forces = [60 * math.sin(2 * math.pi * 25 * i * H) for i in range(2000)]   # 0.2 s
    p = Plant(TABLE1, H, theta=theta0)
    ref = integrate_reference(TABLE1, (0.0, theta0, 0.0, 0.0), forces, H, 10)
    err_x1 = err_th = 0.0
    for f, rs in zip(forces, ref):
        p.step(f)
        err_x1 = max(err_x1, abs(p.x1 - rs[0]))
        err_th = max(err_th, abs(p.th - rs[1]))
    assert err_x1 < x1_tol and err_th < th_tol, (err_x1, err_th)


def test_tip_acceleration_agrees_with_the_lagrange_equations():
    p = Plant(TABLE1, H, x1=0.01, theta=0.02, v1=0.3, omega=-1.5)
    a1, alpha, a2 = p.accelerations(40.0)
    v1, om, a1_ref, alpha_ref = lagrange_rhs(TABLE1, (0.01, 0.02, 0.3, -1.5), 40.0)
    assert a1 == pytest.approx(a1_ref, rel=1e-12)
    assert alpha == pytest.approx(alpha_ref, rel=1e-12)
    L = TABLE1.L
    a2_ref = a1_ref + L * (math.cos(0.02) * alpha_ref - math.sin(0.02) * om ** 2)
    assert a2 == pytest.approx(a2_ref, rel=1e-12)


def test_fused_servo_loop_equals_plant_step_with_the_reference_pd_law():
    period, n = 1e-3, 10
    fused = Plant(TABLE1, period / n, theta=0.003)
    plain = Plant(TABLE1, period / n, theta=0.003)
    servo = Servo(150000.0, 1200.0, 100.0, n, period, 1e-6)
    servo.reset_reading(fused)
    r_prev, x1q_prev = servo.r_end, servo.x1q_prev
    for tick in range(300):
        target = 2e-4 if tick > 10 else 0.0
        servo.read_encoder(fused)
        servo.command(target, True)
        servo.integrate(fused)
        # the same tick written out with the reference law and Plant.step
        dr = (target - r_prev) / n
        r = r_prev
        for _j in range(n):
            x1q = math.floor(plain.x1 * 1e6 + 0.5) * 1e-6
            f, _ = pd_force(150000.0, 1200.0, period / n, r + dr, r, x1q, x1q_prev, 100.0)
            r += dr
            x1q_prev = x1q
            plain.step(f)
        r_prev = target
        assert (fused.Xc, fused.Vc, fused.th, fused.om) == pytest.approx(
            (plain.Xc, plain.Vc, plain.th, plain.om), rel=1e-12, abs=1e-15)


@pytest.mark.parametrize("small_angle", [False, True])
def test_sample_equals_accelerations_and_state(small_angle):
    p = Plant(TABLE1, H, small_angle=small_angle, x1=0.01, theta=0.02, v1=0.3, omega=-1.5)
    a2, x1, x2, v1, v2 = p.sample(-35.0)
    assert a2 == pytest.approx(p.accelerations(-35.0)[2], rel=1e-14)
    assert (x1, x2, v1, v2) == pytest.approx(p.state()[:4], rel=1e-14)
