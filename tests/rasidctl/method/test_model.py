"""The pendulum model (Eq. 1–5) against physics, not against itself."""

from __future__ import annotations

import dataclasses
import warnings

import numpy as np
import pytest
import scipy.signal
from hypothesis import given, settings
from hypothesis import strategies as st

from rasidctl.config import PlantParams
from rasidctl.method.model import X1, X2, analyse, coefficients, pendulum_state_space, transmission_zeros

TABLE_1 = PlantParams(m1=8.0, m2=2.55, L=0.526, r=0.377, I=0.4367, k=32199.0, b=9.8863)

plants = st.builds(
    PlantParams,
    m1=st.floats(0.5, 50.0),
    m2=st.floats(0.1, 20.0),
    L=st.floats(0.1, 3.0),
    r=st.floats(0.05, 3.0),
    I=st.floats(0.01, 5.0),
    k=st.floats(100.0, 1e6),
    b=st.floats(0.0, 100.0),
)


def lagrangian_state_space(p: PlantParams) -> tuple[np.ndarray, np.ndarray]:
    """An independent derivation: Lagrange's equations in (x1, θ), then x2 = x1 + Lθ.

    T = ½ m1 ẋ1² + ½ m2 (ẋ1 + r θ̇)² + ½ I θ̇²,  V = ½ k θ²,  dissipation ½ b θ̇².
    """
    M = np.array([[p.m1 + p.m2, p.m2 * p.r], [p.m2 * p.r, p.I + p.m2 * p.r**2]])
    K = np.diag([0.0, p.k])
    Bq = np.diag([0.0, p.b])
    F = np.array([1.0, 0.0])
    # q = [x1, θ] = P z with z = [x1, x2]:  θ = (x2 − x1)/L
    P = np.array([[1.0, 0.0], [-1.0 / p.L, 1.0 / p.L]])
    Pinv = np.linalg.inv(P)
    Minv = np.linalg.inv(M)
    stiffness = Pinv @ Minv @ K @ P
    damping = Pinv @ Minv @ Bq @ P
    force = Pinv @ Minv @ F
    A = np.block([[np.zeros((2, 2)), np.eye(2)], [-stiffness, -damping]])
    B = np.concatenate([[0.0, 0.0], force]).reshape(4, 1)
    return A, B


def test_coefficients_match_the_printed_formulas_for_table_1():
    co = coefficients(TABLE_1)
    m1, m2, L, r, I = 8.0, 2.55, 0.526, 0.377, 0.4367
    delta = -m1 * L * (I + m2 * r**2) - m2 * I * L
    assert co.delta == pytest.approx(delta, rel=1e-15)
    assert co.delta == pytest.approx(-3.9484803316, rel=1e-9)  # hand evaluation
    assert co.e == pytest.approx(L * (m2 * r * (L - r) - I) / delta, rel=1e-15)


@settings(max_examples=60, deadline=None)
@given(plants)
def test_eq4_equals_an_independent_lagrangian_derivation(p):
    ss = pendulum_state_space(p)
    A_ref, B_ref = lagrangian_state_space(p)
    np.testing.assert_allclose(ss.A, A_ref, rtol=1e-9, atol=1e-9 * np.abs(A_ref).max())
    np.testing.assert_allclose(ss.B, B_ref, rtol=1e-9, atol=1e-12)


@settings(max_examples=60, deadline=None)
@given(plants, st.floats(-100, 100), st.lists(st.floats(-1, 1), min_size=4, max_size=4))
def test_total_momentum_changes_only_by_the_motor_force(p, force, state):
    """m1 ẍ1 + m2 ẍcg = F with ẍcg = (1 − r/L) ẍ1 + (r/L) ẍ2 (Eq. 1 + Eq. 2)."""
    ss = pendulum_state_space(p)
    xdot = ss.A @ np.array(state) + ss.B[:, 0] * force
    a1, a2 = xdot[2], xdot[3]
    momentum_rate = p.m1 * a1 + p.m2 * ((1 - p.r / p.L) * a1 + (p.r / p.L) * a2)
    scale = abs(force) + p.m2 * np.abs(xdot).max() + 1e-9
    assert momentum_rate == pytest.approx(force, abs=1e-9 * scale)


@settings(max_examples=40, deadline=None)
@given(plants)
def test_stiffness_and_damping_act_only_on_the_relative_motion(p):
    """Rows 3–4 of A: equal and opposite columns, so a rigid shift or a rigid
    velocity produces no internal force."""
    A = pendulum_state_space(p).A
    assert np.allclose(A @ [1, 1, 0, 0], 0, atol=1e-12 * np.abs(A).max())
    assert np.allclose(A[2:, 2:] @ [1, 1], 0, atol=1e-12 * np.abs(A).max())
    assert A[2, 0] == -A[2, 1] and A[3, 0] == -A[3, 1]
    assert A[2, 2] == -A[2, 3] and A[3, 2] == -A[3, 3]


def test_free_plant_has_a_rigid_double_integrator_and_one_damped_mode():
    analysis = analyse(TABLE_1)
    assert np.count_nonzero(analysis.poles == 0) == 2
    mode = analysis.poles[analysis.poles != 0]
    assert np.all(mode.real < 0) and np.allclose(mode[0], mode[1].conjugate())
    ss = pendulum_state_space(TABLE_1)
    # Double integrator: the rigid mode [1,1,0,0] is in the kernel and the
    # rigid velocity maps onto it (a Jordan chain of length 2).
    assert np.allclose(ss.A @ [0, 0, 1, 1], [1, 1, 0, 0])


def test_beam_mode_frequency_for_table_1():
    analysis = analyse(TABLE_1)
    # ω² of the free-free mode = k (m1 + m2) / det(M) in (x1, θ) coordinates
    det = TABLE_1.m1 * (TABLE_1.I + TABLE_1.m2 * TABLE_1.r**2) + TABLE_1.m2 * TABLE_1.I
    wn = np.sqrt(TABLE_1.k * (TABLE_1.m1 + TABLE_1.m2) / det)
    assert analysis.mode_frequency_hz == pytest.approx(wn / (2 * np.pi), rel=1e-9)
    assert analysis.mode_frequency_hz == pytest.approx(33.857, abs=1e-3)
    assert analysis.clamped_frequency_hz == pytest.approx(31.947, abs=1e-3)


def test_tip_zeros_match_the_closed_form_numerator():
    co = coefficients(TABLE_1)
    s = co.a * co.e + co.c * co.d
    closed_form = np.roots([co.e, -TABLE_1.b * s, -TABLE_1.k * s])
    zeros = analyse(TABLE_1).tip_zeros
    by_imag = lambda z: z[np.argsort(z.imag)]  # noqa: E731 - conjugate pairs share a real part
    np.testing.assert_allclose(by_imag(zeros), by_imag(closed_form), rtol=1e-9)


def test_table_1_plant_is_minimum_phase_as_the_paper_says():
    analysis = analyse(TABLE_1)
    assert analysis.minimum_phase
    assert np.allclose(analysis.tip_zeros.real, -16.844, atol=1e-3)


def test_tip_becomes_non_minimum_phase_when_inertia_is_below_m2_r_times_L_minus_r():
    threshold = TABLE_1.m2 * TABLE_1.r * (TABLE_1.L - TABLE_1.r)
    below = dataclasses.replace(TABLE_1, I=0.5 * threshold)
    above = dataclasses.replace(TABLE_1, I=2.0 * threshold)
    assert not analyse(below).minimum_phase
    assert analyse(above).minimum_phase


def test_rosenbrock_zeros_agree_with_scipy_on_a_well_conditioned_system():
    A = np.array([[0.0, 1.0], [-4.0, -0.4]])
    B = np.array([[0.0], [1.0]])
    C = np.array([[3.0, 1.0]])  # numerator s + 3
    D = np.zeros((1, 1))
    zeros = transmission_zeros(A, B, C, D)
    with warnings.catch_warnings():  # scipy warns about the leading zero of the numerator
        warnings.simplefilter("ignore", scipy.signal.BadCoefficients)
        z_ref, _, _ = scipy.signal.ss2zpk(A, B, C, D)
    np.testing.assert_allclose(zeros, z_ref, rtol=1e-12)


def test_outputs_are_encoder_tip_acceleration_with_feedthrough_and_camera():
    ss = pendulum_state_space(TABLE_1)
    X = np.array([0.01, 0.012, 0.1, -0.2])
    force = 30.0
    y = ss.C @ X + ss.D[:, 0] * force
    xdot = ss.A @ X + ss.B[:, 0] * force
    assert y[0] == X[X1]
    assert y[1] == pytest.approx(xdot[3], rel=1e-12)
    assert y[2] == X[X2]
    assert ss.D[1, 0] == coefficients(TABLE_1).e
