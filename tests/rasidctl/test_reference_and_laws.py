"""The model-based reference (flatness) and the choice of control law."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.integrate

from rasidctl.errors import InputError
from rasidctl.laws import LAWS, build_law
from rasidctl.model import pendulum_state_space
from rasidctl.reference import plan_reference
from rasidctl.sim import simulate_config
from rasidctl.trajectory import resolve


@pytest.fixture(scope="module")
def trajectory(default_config):
    return resolve("55mm", default_config, cycles=1)


def test_paper_reference_is_the_tip_trajectory_for_every_state(default_config, trajectory):
    ref = plan_reference(trajectory, 1000.0, default_config.plant, "paper")
    t, x_d, v_d, _ = trajectory.sampled(1000.0)
    np.testing.assert_array_equal(ref.state, np.column_stack([x_d, x_d, v_d, v_d]))
    assert not np.any(ref.force)


def test_model_reference_force_makes_the_model_tip_follow_the_trajectory(default_config, trajectory):
    """Integrate Eq. 4 from X_d(0) with F_d (linear between ticks): x2 stays on x_d."""
    ref = plan_reference(trajectory, 1000.0, default_config.plant, "model")
    ss = pendulum_state_space(default_config.plant)
    t = ref.t

    def rhs(s, x):
        return ss.A @ x + ss.B[:, 0] * np.interp(s, t, ref.force)

    sol = scipy.integrate.solve_ivp(rhs, (0, t[-1]), ref.state[0], t_eval=t, rtol=1e-10, atol=1e-13, max_step=2e-4)
    tip_error = sol.y[1] - ref.state[:, 1]
    assert np.abs(tip_error).max() < 2e-6  # 2 µm over a 55 mm move, from sampling F_d alone
    np.testing.assert_allclose(sol.y[0], ref.state[:, 0], atol=5e-6)


def test_model_reference_bends_the_beam_against_the_acceleration(default_config, trajectory):
    ref = plan_reference(trajectory, 1000.0, default_config.plant, "model")
    lag = ref.state[:, 0] - ref.state[:, 1]
    _, _, _, a_d = trajectory.sampled(1000.0)
    accelerating = a_d > 4.0
    # the base leads the tip while accelerating forward (≈ 0.08 mm at 5 m/s²)
    assert np.all(lag[accelerating] > 0) and 5e-5 < lag.max() < 1.2e-4
    # at rest the base settles under the tip (the 52 Hz ringing of the tip
    # zeros, ζ = 0.05, has decayed to tens of nm after the 0.2 s dwell)
    assert abs(lag[-1]) < 1e-7 and abs(ref.force[-1]) < 0.1


def test_unknown_reference_mode_is_refused(default_config, trajectory):
    with pytest.raises(ValueError, match="unknown reference mode"):
        plan_reference(trajectory, 1000.0, default_config.plant, "magic")


def test_every_law_builds_and_an_unknown_one_is_refused(default_config, trajectory):
    for name in LAWS:
        law = build_law(default_config, name, trajectory)
        assert len(law.reference) == 1132
    with pytest.raises(InputError, match="unknown controller"):
        build_law(default_config, "mpc", trajectory)


def test_ours_beats_half_the_pd_baseline_robustly_at_level3_on_the_drive_loop(default_config):
    """The goal of the project, offline: tip MSE of vsc ≤ 0.5 × pd at nominal,
    +10.5 % and +15.8 % tip mass, on estimates, with the drive's PD loop."""
    trajectory = resolve("55mm", default_config)
    for factor in (1.0, 1.105, 1.158):
        plant = default_config.plant.scaled(m2=factor)
        ours = simulate_config(default_config, 3, trajectory, plant, "rasid", controller="vsc").metrics
        pd = simulate_config(default_config, 3, trajectory, plant, "rasid", controller="pd").metrics
        assert not ours["diverged"]
        assert ours["tip_mse_mm2"] <= 0.5 * pd["tip_mse_mm2"]


def test_the_model_reference_cuts_the_papers_error_at_least_fourfold_at_level3(default_config):
    """Same surface and gains, same estimator: the flat reference with
    feed-forward (ours) against [x_d x_d v_d v_d] (the paper's)."""
    trajectory = resolve("55mm", default_config)
    ours = simulate_config(default_config, 3, trajectory, None, "rasid", controller="vsc").metrics
    paper = simulate_config(default_config, 3, trajectory, None, "rasid", controller="vsc-paper").metrics
    assert ours["tip_mse_mm2"] * 4 <= paper["tip_mse_mm2"]
