"""The accelerometer's low-pass as a state of the estimator (``drive.accel_lag``): its model is Eq. 5's
acceleration through a first-order pole, the disturbance force still is state 4 and still cancelled,
and without a lag nothing changes."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from rasidctl.config import load_config
from rasidctl.errors import ConfigError
from rasidctl.estimator import build_estimator, filter_model
from rasidctl.method.model import coefficients, pendulum_state_space

TAU = 1.59e-4  # an ADXL50's pole near 1 kHz [s]


def _with_lag(lag: float, law: str = "vsc"):
    return load_config(overrides=[("test", {"drive": {"accel_lag": lag}})], law=law)


def test_the_accelerometer_state_is_eq5s_acceleration_through_a_first_order_pole():
    """The discrete model (force linear over each tick, d held) against an independent integration
    of ``Ẋ = A X + B (F + d)``, ``ẏ = (A[3] X + e (F + d) − y) / τ``: a force ramp and a held d."""
    config = _with_lag(TAU)
    plant, dt = config.plant, config.rates.control_period
    model = filter_model(plant, dt, config.estimator, TAU)
    assert model.n == 6 and model.accel_state and model.has_disturbance
    assert list(model.h_accel) == [0.0, 0.0, 0.0, 0.0, 0.0, 1.0] and model.d_accel == 0.0
    ss, e = pendulum_state_space(plant), coefficients(plant).e
    a, b = ss.A, ss.B[:, 0]
    d = 3.0
    force = lambda t: 40.0 * t / dt if t < dt else 40.0 * (1.0 - 0.3 * (t - dt) / dt)  # a ramp up, then down

    def rhs(t, z):
        x, y = z[:4], z[4]
        f = force(t) + d
        return np.append(a @ x + b * f, (a[3] @ x + e * f - y) / TAU)

    ticks = 5
    exact = solve_ivp(rhs, (0.0, ticks * dt), np.zeros(5), t_eval=dt * np.arange(1, ticks + 1), rtol=1e-11,
                      atol=1e-14, max_step=dt / 200)
    z = np.zeros(6)
    z[4] = d
    for k in range(ticks):
        z = model.phi @ z + model.g0 * force(k * dt) + model.g1 * force((k + 1) * dt - 1e-15)
        np.testing.assert_allclose(z[:4], exact.y[:4, k], rtol=1e-6, atol=1e-13)
        assert z[4] == d  # held
        assert z[5] == pytest.approx(exact.y[4, k], rel=1e-6, abs=1e-9)
    # the pole is really there: after one tick the reading is behind the unfiltered acceleration
    unfiltered = a[3] @ exact.y[:4, 0] + e * (force(dt - 1e-15) + d)
    assert abs(exact.y[4, 0] - unfiltered) > 1e-3 * abs(unfiltered)


def test_without_a_lag_the_filter_is_the_one_of_eq5_and_the_four_state_paper_filter_gets_one_too():
    plain = filter_model(load_config().plant, 1e-3, load_config().estimator)
    assert plain.n == 5 and not plain.accel_state and plain.has_disturbance
    paper = load_config(overrides=[("test", {"drive": {"accel_lag": TAU}})], law="vsc-paper")
    model = build_estimator(paper).model
    assert model.n == 5 and model.accel_state and not model.has_disturbance  # X, then y_a
    assert build_estimator(paper).disturbance == 0.0


def test_the_tick_pipeline_still_cancels_the_disturbance_with_the_accelerometer_state():
    """The pipeline reads d from state 4 and predicts over the loop delay with it, whatever follows it."""
    from rasidctl.method.laws import build_law
    from rasidctl.method.trajectory import resolve
    from rasidctl.tick.pipeline import TickPipeline

    for lag in (0.0, TAU):
        config = _with_lag(lag)
        estimator = build_estimator(config)
        law = build_law(config, "vsc", resolve("55mm", config, cycles=1))
        pipe = TickPipeline(law, estimator, delay=0)
        assert estimator.has_disturbance and pipe.rejects_disturbance, lag
        estimator.reset((0.0, 0.0, 0.0, 0.0, 4.0))
        assert estimator.disturbance == 4.0 and len(estimator.state) == 4


@pytest.mark.parametrize("lag", [-1e-6, 0.002, float("nan")])
def test_an_accel_lag_beyond_one_tick_or_negative_is_refused_naming_the_key(lag):
    with pytest.raises(ConfigError, match="accel_lag"):
        _with_lag(lag)


def test_the_offline_simulations_read_their_pole_free_accelerometer_without_the_configurations_pole():
    """Level 3's simulated accelerometer has no pole, so it builds its estimator without one: a
    commissioned file's ``drive.accel_lag`` describes the real sensor, not the simulated one."""
    from rasidctl.method.trajectory import resolve
    from rasidctl.sim.loop import simulate_config

    plain, lagged = _with_lag(0.0), _with_lag(TAU)
    trajectory = resolve("55mm", plain, cycles=1)
    a = simulate_config(plain, 3, trajectory, pd_model="rasid", controller="vsc").metrics
    b = simulate_config(lagged, 3, trajectory, pd_model="rasid", controller="vsc").metrics
    assert a["tip_mse_mm2"] == b["tip_mse_mm2"] and a["max_tip_error_mm"] == b["max_tip_error_mm"]


def test_the_layout_follows_the_disturbance_noise_not_its_initial_variance():
    """A disturbance state whose initial sd squares to 0 is still state 4 (the layout is declared,
    not inferred), with and without the accelerometer's state."""
    for lag in (0.0, TAU):
        config = load_config(overrides=[("test", {"estimator": {"disturbance_initial": 1e-170},
                                                  "drive": {"accel_lag": lag}})])
        estimator = build_estimator(config)
        assert estimator.has_disturbance and estimator.n == (6 if lag else 5)
        estimator.step(1, 0.0, 0.0, 0.0)
        assert len(estimator.x) == estimator.n and estimator.disturbance == estimator.x[4]


def test_a_lag_too_short_to_model_is_refused_and_zero_is_no_pole():
    with pytest.raises(ConfigError, match="must be 0 .no pole. or at least"):
        _with_lag(1e-9)
    assert build_estimator(_with_lag(0.0)).n == 5
