"""Discretisation, regular form, surface and Eq. 12 gains."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import scipy.integrate
import scipy.linalg
import scipy.signal
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from rasidctl.method import paper
from rasidctl.config import load_config
from rasidctl.method.design import (
    design_vsc,
    discretise,
    lqr_surface,
    pole_placement_surface,
    regular_form_transform,
    switching_gains,
)
from rasidctl.errors import DesignError
from rasidctl.method.model import pendulum_state_space

DT = 1e-3


@pytest.fixture(scope="module")
def plant(default_config):
    return pendulum_state_space(default_config.plant)


@pytest.fixture(scope="module")
def foh(plant):
    return discretise(plant, DT, "foh")


def test_foh_input_matrix_is_gamma1_plus_phi_minus_identity_times_gamma2(plant, foh):
    """Γ1 = ∫₀ᵀ e^{Aτ} dτ B and Γ2 = (1/T) ∫₀ᵀ e^{Aτ} (T − τ) dτ B by quadrature."""
    A, B = plant.A, plant.B[:, 0]
    gamma1 = scipy.integrate.quad_vec(lambda t: scipy.linalg.expm(A * t) @ B, 0, DT, epsabs=1e-16)[0]
    gamma2 = scipy.integrate.quad_vec(
        lambda t: scipy.linalg.expm(A * t) @ B * (DT - t) / DT, 0, DT, epsabs=1e-16
    )[0]
    phi = scipy.linalg.expm(A * DT)
    np.testing.assert_allclose(foh.Ad, phi, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(foh.Bd[:, 0], gamma1 + (phi - np.eye(4)) @ gamma2, rtol=1e-7, atol=1e-16)
    np.testing.assert_allclose(foh.gamma2[:, 0], gamma2, rtol=1e-7, atol=1e-16)
    np.testing.assert_allclose(foh.Dd, plant.D + plant.C @ foh.gamma2, rtol=1e-12)


def test_foh_state_is_x_minus_gamma2_u_for_a_ramped_input(plant, foh):
    """With F ramped linearly between samples, ξ(k) = x(k) − Γ2 u(k) obeys
    ξ(k+1) = Ad ξ(k) + Bd u(k) exactly."""
    u = np.array([0.0, 20.0, -15.0, 40.0, 5.0, 0.0])
    x = np.zeros(4)
    xs = [x]
    for k in range(len(u) - 1):
        ramp = lambda t, k=k: u[k] + (u[k + 1] - u[k]) * t / DT  # noqa: E731
        sol = scipy.integrate.solve_ivp(
            lambda t, s: plant.A @ s + plant.B[:, 0] * ramp(t), (0, DT), xs[-1], rtol=1e-12, atol=1e-15
        )
        xs.append(sol.y[:, -1])
    xi = [xs[k] - foh.gamma2[:, 0] * u[k] for k in range(len(u))]
    for k in range(len(u) - 1):
        np.testing.assert_allclose(xi[k + 1], foh.Ad @ xi[k] + foh.Bd[:, 0] * u[k], rtol=1e-6, atol=1e-12)


def test_zoh_and_foh_share_the_state_matrix_but_not_the_input_column(plant, foh):
    zoh = discretise(plant, DT, "zoh")
    np.testing.assert_allclose(zoh.Ad, foh.Ad, rtol=1e-12)
    assert zoh.gamma2 is None
    assert abs(zoh.Bd[3, 0] / foh.Bd[3, 0] - 1) > 0.01


def _assert_cont2discrete_bits(ss, dt, method):
    ours = discretise(ss, dt, method)
    Ad, Bd, Cd, Dd, _ = scipy.signal.cont2discrete((ss.A, ss.B, ss.C, ss.D), dt, method=method)
    for name, theirs in (("Ad", Ad), ("Bd", Bd), ("Cd", Cd), ("Dd", Dd)):
        mine = getattr(ours, name)
        assert mine.shape == theirs.shape and np.array_equal(mine, theirs), f"{method} {name} differs"


@pytest.mark.parametrize("method", ["foh", "zoh"])
def test_discretise_is_scipy_cont2discrete_to_the_bit_on_the_paper_model(plant, method):
    _assert_cont2discrete_bits(plant, DT, method)
    _assert_cont2discrete_bits(plant, DT / 10, method)         # the drive's PD rate


_entries = st.floats(-1e3, 1e3, allow_nan=False, allow_infinity=False)


@settings(max_examples=60, deadline=None)
@given(data=st.data(), n=st.integers(1, 6), m=st.integers(1, 3), p=st.integers(1, 4),
       dt=st.floats(1e-5, 1e-1), method=st.sampled_from(["foh", "zoh"]))
def test_discretise_is_scipy_cont2discrete_to_the_bit_on_any_system(data, n, m, p, dt, method):
    from rasidctl.method.model import StateSpace

    draw = lambda shape: data.draw(arrays(np.float64, shape, elements=_entries))  # noqa: E731
    _assert_cont2discrete_bits(StateSpace(draw((n, n)), draw((n, m)), draw((p, n)), draw((p, m))), dt, method)


def test_unknown_discretisation_is_refused(plant):
    with pytest.raises(DesignError, match="tustin"):
        discretise(plant, DT, "tustin")


def test_regular_form_zeroes_all_but_the_last_input_row(foh):
    T = regular_form_transform(foh.Bd)
    Bz = T @ foh.Bd
    np.testing.assert_allclose(Bz[:3, 0], 0.0, atol=1e-22)
    assert Bz[3, 0] == foh.Bd[3, 0]
    b = foh.Bd[:, 0]
    np.testing.assert_allclose(T[:3, 3], -b[:3] / b[3])  # the paper's printed T


def test_regular_form_refuses_a_singular_b2():
    with pytest.raises(DesignError, match="singular"):
        regular_form_transform(np.array([[1.0], [0.0]]))


def riccati_by_iteration(A, B, Q, R, steps=200_000):
    """Value iteration of the Riccati difference equation (independent of scipy)."""
    P = Q.copy()
    for _ in range(steps):
        K = np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)
        P_next = Q + A.T @ P @ (A - B @ K)
        if np.allclose(P_next, P, rtol=1e-13, atol=0):
            break
        P = P_next
    return np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)


def test_lqr_surface_gain_equals_riccati_value_iteration(foh, default_config):
    surface = lqr_surface(foh.Ad, foh.Bd, default_config.design.q_matrix, default_config.design.r)
    R = np.array([[default_config.design.r]])
    K_ref = riccati_by_iteration(surface.A11, surface.A12, default_config.design.q_matrix, R)
    np.testing.assert_allclose(surface.S_hat[0, :3], K_ref[0], rtol=1e-6)
    assert surface.S_hat[0, 3] == 1.0
    # S in the original coordinates, through the paper's own T (built here from B,
    # "Higher Level Control Simulation": identity with last column -b_i/b_4)
    b = foh.Bd[:, 0]
    T_paper = np.eye(4)
    T_paper[:3, 3] = -b[:3] / b[3]
    np.testing.assert_allclose(surface.S[0], np.append(K_ref[0], 1.0) @ T_paper, rtol=1e-6)


def test_sliding_dynamics_are_stable_and_equal_the_reduced_closed_loop(foh, default_config):
    surface = lqr_surface(foh.Ad, foh.Bd, default_config.design.q_matrix, default_config.design.r)
    assert np.all(np.abs(surface.sliding_eigenvalues) < 1.0)
    # On σ = 0 the original system evolves with the reduced dynamics: start on
    # the surface, apply the equivalent control (γ: deadbeat), compare.
    gains = switching_gains(surface.S, foh.Ad, foh.Bd, 5.0)
    closed = foh.Ad + foh.Bd @ gains.gamma
    eig = np.linalg.eigvals(closed)
    # n − m eigenvalues are the sliding ones; the remaining one is 0 (deadbeat σ).
    nonzero = np.sort_complex(eig[np.abs(eig) > 1e-9])
    np.testing.assert_allclose(nonzero, surface.sliding_eigenvalues, atol=1e-9)
    assert np.sum(np.abs(eig) <= 1e-9) == 1


def test_gamma_gains_drive_sigma_to_zero_in_one_step(foh, default_config):
    design = design_vsc(default_config)
    rng = np.random.default_rng(1)
    for _ in range(20):
        E = rng.normal(scale=[1e-3, 1e-3, 1e-2, 1e-2])
        u = design.gamma @ E
        sigma_next = design.S @ (foh.Ad @ E + foh.Bd[:, 0] * u)
        assert abs(sigma_next) <= 1e-9 * np.abs(design.S).max() * np.abs(E).max()


def test_switched_gains_reverse_sigma_with_magnitude_eps_sb_times_error_l1(foh, default_config):
    """Eq. 12 on the design model: σ(k+1) = −sign(σ(k)) ε |SB| ‖E‖₁."""
    design = design_vsc(default_config)
    rng = np.random.default_rng(2)
    for _ in range(50):
        E = rng.normal(scale=[1e-3, 1e-3, 1e-2, 1e-2])
        sigma = design.S @ E
        K = np.where(sigma * E > 0, design.alpha, design.beta)
        sigma_next = design.S @ (foh.Ad @ E + foh.Bd[:, 0] * (K @ E))
        expected = -np.sign(sigma) * design.gains.eps * abs(design.SB) * np.abs(E).sum()
        assert sigma_next == pytest.approx(expected, rel=1e-6)


def test_eq12_orders_alpha_and_beta_by_the_sign_of_sb(foh, default_config):
    design = design_vsc(default_config)
    assert design.SB > 0
    assert np.all(design.alpha < design.gamma) and np.all(design.beta > design.gamma)
    flipped = switching_gains(-design.surface.S, foh.Ad, foh.Bd, 5.0)
    assert flipped.SB[0] < 0
    assert np.all(flipped.alpha > flipped.gamma) and np.all(flipped.beta < flipped.gamma)
    np.testing.assert_allclose(flipped.gamma, design.gains.gamma)  # γ is invariant to the scale of S


def test_pole_placement_surface_has_the_requested_sliding_poles(foh):
    poles = [0.9, 0.75 + 0.2j, 0.75 - 0.2j]
    surface = pole_placement_surface(foh.Ad, foh.Bd, poles)
    np.testing.assert_allclose(
        np.sort_complex(surface.sliding_eigenvalues), np.sort_complex(np.array(poles)), atol=1e-8
    )
    assert surface.how == "poles"


def test_pole_placement_refuses_the_wrong_number_of_poles(foh):
    with pytest.raises(DesignError, match="need 3"):
        pole_placement_surface(foh.Ad, foh.Bd, [0.5, 0.5])


def test_multi_input_design_gives_one_surface_row_and_gain_set_per_input():
    """Two carts joined by a spring, each driven by its own force (B2 = diag)."""
    k, c, m1, m2 = 400.0, 2.0, 1.0, 2.0
    A = np.array(
        [[0, 0, 1, 0], [0, 0, 0, 1], [-k / m1, k / m1, -c / m1, c / m1], [k / m2, -k / m2, c / m2, -c / m2]]
    )
    B = np.array([[0, 0], [0, 0], [1 / m1, 0], [0, 1 / m2]])
    from rasidctl.method.model import StateSpace

    d = discretise(StateSpace(A, B, np.eye(4), np.zeros((4, 2))), 0.01, "zoh")
    T = regular_form_transform(d.Bd)
    np.testing.assert_allclose((T @ d.Bd)[:2], 0.0, atol=1e-15)
    surface = lqr_surface(d.Ad, d.Bd, np.eye(2), np.eye(2))
    assert surface.S.shape == (2, 4)
    gains = switching_gains(surface.S, d.Ad, d.Bd, 0.5)
    assert gains.gamma.shape == gains.alpha.shape == gains.beta.shape == (2, 4)
    SBd = surface.S @ d.Bd
    rng = np.random.default_rng(3)
    for _ in range(10):
        E = rng.normal(size=4)
        sigma_next = surface.S @ (d.Ad @ E + d.Bd @ (gains.gamma @ E))
        # Deadbeat per input up to the cross-coupling S_j b_i (i ≠ j), which
        # the paper's per-input rule neglects.
        coupling = (SBd - np.diag(np.diag(SBd))) @ (gains.gamma @ E)
        np.testing.assert_allclose(sigma_next, coupling, atol=1e-9)
    assert np.all(np.abs(surface.sliding_eigenvalues) < 1)


def test_paper_experimental_gains_are_reproduced_within_half_a_percent(default_config):
    """The paper's Experiments section: S, α, β (q = diag[0, 100, 0.01], r = 0.01, ε = 5, FOH)."""
    assert default_config.design.r == 0.01
    assert np.allclose(np.diag(default_config.design.q_matrix), [0.0, 100.0, 0.01])
    design = design_vsc(default_config)
    for ours, published in (
        (design.S, paper.EXPERIMENT_S),
        (design.alpha, paper.EXPERIMENT_ALPHA),
        (design.beta, paper.EXPERIMENT_BETA),
    ):
        np.testing.assert_array_less(np.abs(ours - published) / np.abs(published), 0.005)


def test_the_stated_weights_do_not_reproduce_the_published_surface(default_config):
    """r = 0.001, Q = diag[0 100 0.001] as printed gives a different surface:
    the printed S corresponds to Q/r = diag[0, 1e4, 1], e.g. r = 0.01."""
    config = load_config(overrides=[("test", {"design": {"q": list(paper.EXPERIMENT_Q_STATED), "r": paper.EXPERIMENT_R_STATED}})])
    design = design_vsc(config)
    rel = np.abs(design.S - paper.EXPERIMENT_S) / np.abs(paper.EXPERIMENT_S)
    assert rel.max() > 0.3


def test_only_foh_reproduces_the_published_surface(default_config):
    zoh = dataclasses.replace(default_config, design=dataclasses.replace(default_config.design, method="zoh"))
    rel = np.abs(design_vsc(zoh).S - paper.EXPERIMENT_S) / np.abs(paper.EXPERIMENT_S)
    assert rel.max() > 0.05
