"""Simulation levels 1 and 2: plants, lifted vs explicit PD, results in bands."""

from __future__ import annotations


import numpy as np
import pytest

from rasidctl.method import paper
from rasidctl.config import load_config
from rasidctl.method.model import pendulum_state_space
from rasidctl.sim import simulate_config
from rasidctl.scores import base_oscillation, move_windows, overshoot_pct
from rasidctl.sim.plants import ForceInterpolatingPD, SetpointInterpolatingPD, zoh
from rasidctl.method.trajectory import repetitive, resolve


@pytest.fixture(scope="module")
def trajectory(default_config):
    return resolve("55mm", default_config)


def with_design(config, **design):
    return load_config(overrides=[("test", {"design": design})])


def test_level1_default_design_tracks_within_band(default_config, trajectory):
    m = simulate_config(default_config, 1, trajectory).metrics
    assert 0.15 < m["max_tip_error_mm"] < 0.30
    assert 50.0 < m["peak_force_N"] < 60.0 and m["saturated_ticks"] == 0
    assert not m["diverged"] and m["ticks"] == 2063


def test_level1_paper_initial_design_is_near_the_papers_0_4_mm(default_config, trajectory):
    """Q = diag[0 1 0], r = 1, eps = 5: the paper reports about 0.4 mm."""
    config = with_design(default_config, q=[0, 1, 0], r=1.0, eps=5.0)
    m = simulate_config(config, 1, trajectory).metrics
    assert 0.25 < m["max_tip_error_mm"] < 0.45
    assert m["max_tip_error_mm"] == pytest.approx(paper.LEVEL1_INITIAL_MAX_ERROR_MM, rel=0.3)


def test_lowering_r_improves_tracking_at_level1(default_config, trajectory):
    errors = [
        simulate_config(with_design(default_config, q=[0, 1, 0], r=r), 1, trajectory).metrics["max_tip_error_mm"]
        for r in (1.0, 1e-2, 1e-4)
    ]
    assert errors[0] > errors[1] > errors[2]


def test_level2_with_pd_loop_is_close_to_level1(default_config, trajectory):
    l1 = simulate_config(default_config, 1, trajectory).metrics["max_tip_error_mm"]
    l2 = simulate_config(default_config, 2, trajectory).metrics["max_tip_error_mm"]
    assert l2 == pytest.approx(l1, rel=0.2)


def test_penalising_the_base_velocity_raises_overshoot_and_base_vibration_unlike_the_paper(
        default_config, trajectory):
    """Figure 6: x2 and v1 penalised, the v1 weight equal to r (the default
    Q = diag[0, 100, 0.01], r = 0.01). The paper says it reduces the base
    oscillation (overshoot 0.36 %); here it raises overshoot ~10x and the base
    oscillation too, against Q = diag[0, 100, 0] (docs/results.md)."""
    penalised = simulate_config(default_config, 2, trajectory).metrics
    plain = simulate_config(with_design(default_config, q=[0, 100, 0]), 2, trajectory).metrics
    assert 0.15 < penalised["overshoot_pct"] < 0.5 and plain["overshoot_pct"] < 0.05
    assert penalised["base_oscillation_mm"] > 1.1 * plain["base_oscillation_mm"]


def test_a_small_base_velocity_weight_does_reduce_the_base_vibration(default_config, trajectory):
    """The paper's effect, partly: a v1 weight of 1 % of r (not equal to it) lowers the
    base oscillation by a quarter, at the price of more overshoot."""
    plain = simulate_config(with_design(default_config, q=[0, 1, 0], r=1e-4), 2, trajectory).metrics
    small = simulate_config(with_design(default_config, q=[0, 1, 1e-6], r=1e-4), 2, trajectory).metrics
    assert small["base_oscillation_mm"] < 0.85 * plain["base_oscillation_mm"]
    assert small["overshoot_pct"] > plain["overshoot_pct"]


def test_a_slightly_heavier_true_tip_degrades_tracking_by_a_bounded_amount(default_config, trajectory):
    """+5 % tip mass: still stable, a few per cent worse (a regression that made the
    law blind to the plant, or unstable, fails this)."""
    nominal = simulate_config(default_config, 2, trajectory).metrics["max_tip_error_mm"]
    heavy = simulate_config(default_config, 2, trajectory, true_params=default_config.plant.scaled(m2=1.05)).metrics
    assert not heavy["diverged"]
    assert 1.02 * nominal < heavy["max_tip_error_mm"] < 1.2 * nominal


def test_the_papers_heavier_tip_is_beyond_the_paper_pd_models_stability_cliff(default_config, trajectory):
    """+15.8 %: with the paper's level-2 PD model the law loses the tip (Table 3's
    m2 bound is ~110 % here); the drive-like PD model keeps it (docs/results.md)."""
    heavy = default_config.plant.scaled(m2=1.158)
    paper_pd = simulate_config(default_config, 2, trajectory, true_params=heavy).metrics
    drive_pd = simulate_config(default_config, 2, trajectory, true_params=heavy, pd_model="rasid").metrics
    assert paper_pd["max_tip_error_mm"] > 5.0 and paper_pd["peak_force_N"] == 100.0
    assert drive_pd["max_tip_error_mm"] < 1.0


def test_an_aggressive_move_saturates_at_exactly_the_force_limit(default_config):
    fast = repetitive(0.055, vmax=2.0, amax=20.0, jmax=2000.0, dwell=0.1, cycles=1)
    for level in (1, 2):
        m = simulate_config(default_config, level, fast).metrics
        assert m["saturated_ticks"] > 0
        assert m["peak_force_N"] == pytest.approx(default_config.actuator.force_limit, abs=1e-9)


def test_a_far_off_plant_is_reported_as_diverged_without_overflow(default_config, trajectory):
    with np.errstate(all="raise"):
        result = simulate_config(default_config, 1, trajectory, true_params=default_config.plant.scaled(I=0.2))
    assert result.metrics["diverged"] or result.metrics["max_tip_error_mm"] > 1.0


def _drive_both(plant_cls, config, forces, setpoints):
    ss = pendulum_state_space(config.plant)
    args = (ss, config.pd, config.rates.control_period, config.rates.pd_substeps, config.actuator.force_limit)
    fast, reference = plant_cls(*args), plant_cls(*args)
    for plant in (fast, reference):
        plant.reset((0.0, 0.0, 0.0, 0.0))
    for u, r in zip(forces, setpoints):
        a = fast.advance(u, r)
        b = reference.advance_substeps(u, r)
        np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-13)
    return fast, reference


def test_lifted_paper_pd_equals_explicit_substeps(default_config):
    rng = np.random.default_rng(4)
    forces = np.clip(np.cumsum(rng.normal(0, 10, 300)), -150, 150)  # includes saturating ticks
    fast, reference = _drive_both(ForceInterpolatingPD, default_config, forces, np.zeros_like(forces))
    assert fast.peak_force == pytest.approx(reference.peak_force)
    assert reference.saturated_substeps > 0


def test_lifted_rasid_pd_equals_explicit_substeps_including_saturated_ticks(default_config):
    rng = np.random.default_rng(5)
    setpoints = np.cumsum(rng.normal(0, 2e-4, 300))
    fast, reference = _drive_both(SetpointInterpolatingPD, default_config, np.zeros(300), setpoints)
    assert reference.saturated_substeps > 0
    assert fast.peak_force == pytest.approx(reference.peak_force)


def test_paper_pd_applies_the_linearly_interpolated_force(default_config):
    """Eq. 13 then the PD law at 10 kHz reproduce u_j exactly: compare with a
    plant driven directly by the interpolated forces."""
    ss = pendulum_state_space(default_config.plant)
    n = default_config.rates.pd_substeps
    plant = ForceInterpolatingPD(ss, default_config.pd, 1e-3, n, 100.0)
    phi, gamma = zoh(ss, 1e-3 / n)
    x = np.zeros(4)
    u_prev = 0.0
    for u in (10.0, -30.0, 55.0, 0.0):
        plant.advance_substeps(u, 0.0)
        for j in range(1, n + 1):
            x = phi @ x + gamma * (u_prev + (u - u_prev) * j / n)
        u_prev = u
        np.testing.assert_allclose(plant.state, x, rtol=1e-9, atol=1e-15)


def test_rasid_pd_holds_a_constant_setpoint_like_a_stiff_spring(default_config):
    """A step of setpoint: the PD alone settles on it (servo at ≈ 19 Hz)."""
    ss = pendulum_state_space(default_config.plant)
    plant = SetpointInterpolatingPD(ss, default_config.pd, 1e-3, 10, 100.0)
    plant.reset((0, 0, 0, 0))
    for _ in range(1500):
        state = plant.advance(0.0, 1e-4)
    assert state[0] == pytest.approx(1e-4, rel=1e-3)
    assert state[1] == pytest.approx(1e-4, rel=1e-3)


def test_overshoot_metric_on_a_synthetic_response():
    x_d = np.concatenate([np.zeros(10), np.linspace(0, 1, 11)[1:], np.ones(30)])
    v_d = np.gradient(x_d)
    x2 = x_d.copy()
    x2[25] = 1.02  # 2 % past the target after the move
    assert overshoot_pct(x2, x_d, v_d) == pytest.approx(2.0)
    assert len(list(move_windows(v_d, x_d))) == 1


def test_base_oscillation_metric_recovers_a_beam_mode_amplitude():
    """A 34 Hz ringing of 10 µm on top of a 2 Hz lag of 1 mm: the lag is removed."""
    t = np.arange(2000) / 1000.0
    x_d = 0.05 * t
    burst = (t > 0.3) & (t < 1.7)  # vibration while moving, rest at both ends as in a run
    lag = 1e-3 * np.sin(np.pi * t) ** 2
    x1 = x_d + lag + np.where(burst, 1e-5 * np.sin(2 * np.pi * 34 * (t - 0.3)), 0.0)
    assert base_oscillation(x1, x_d, 1000.0) == pytest.approx(1e-5, rel=0.05)


def test_level3_on_estimates_tracks_as_well_as_level2_within_band(default_config, trajectory):
    """Figure 5 (paper: ≈ 0.15 mm, worse than its level 2); ours stays at the level-2 result."""
    l2 = simulate_config(default_config, 2, trajectory).metrics["max_tip_error_mm"]
    m = simulate_config(default_config, 3, trajectory).metrics
    assert 0.15 < m["max_tip_error_mm"] < 0.35
    assert m["max_tip_error_mm"] == pytest.approx(l2, rel=0.15)
    rms = m["estimation_rms"]
    assert rms["x1_um"] < 2.0 and rms["x2_um"] < 2.0
    assert m["estimator"]["encoder_outliers"] == 0
    assert m["estimator"]["camera_fused"] >= 55  # 62 frames in 2.06 s, most in O(1)


def test_level3_with_the_drive_pd_loop_and_its_setpoint_interpolation(default_config, trajectory):
    m = simulate_config(default_config, 3, trajectory, pd_model="rasid").metrics
    assert 0.15 < m["max_tip_error_mm"] < 0.35
    assert m["estimation_rms"]["x2_um"] < 2.0


def test_table2_process_noise_loses_the_state_when_the_tip_is_heavier_than_modelled(trajectory):
    """The paper's (0.01) B Bᵀ (0.01): far too confident in the model, so with
    the +15.8 % tip mass the encoder innovations stay beyond the gate and the
    estimate drifts by about a millimetre; the default 2 N follows (both on the paper
    law's 4-state filter, ``tuned.vsc-paper``)."""
    paper_tuning = load_config(overrides=[("test", {"estimator": {"input_noise": 0.01}})], law="vsc-paper")
    heavy = paper_tuning.plant.scaled(m2=1.158)
    m = simulate_config(paper_tuning, 3, trajectory, heavy, "rasid").metrics
    assert m["estimator"]["encoder_outliers"] > 1000
    assert m["estimation_rms"]["x2_um"] > 100.0
    default = load_config(law="vsc-paper")
    assert default.estimator.disturbance_noise == 0.0
    m = simulate_config(default, 3, trajectory, heavy, "rasid").metrics
    assert m["estimator"]["encoder_outliers"] == 0 and m["estimation_rms"]["x2_um"] < 20.0


def test_level3_sensor_delay_is_compensated_by_prediction(trajectory):
    """A 2 ms transport delay on encoder and accelerometer, predicted over;
    not predicting over it (the paper's situation) loses the loop (the paper's law on its filter)."""
    delayed = load_config(overrides=[("test", {"sensors": {"sensor_delay": 0.002}})], law="vsc-paper")
    m = simulate_config(delayed, 3, trajectory).metrics
    assert not m["diverged"] and m["max_tip_error_mm"] < 0.5
    ignored = load_config(overrides=[("test", {"sensors": {"sensor_delay": 0.002}, "estimator": {"sensor_delay": 0.0}})],
                          law="vsc-paper")
    assert simulate_config(ignored, 3, trajectory).metrics["max_tip_error_mm"] > 5.0


def test_level3_drive_loop_delay_is_predicted_through_the_pd(trajectory):
    """With the drive's PD loop, prediction through the PD makes a 3 ms delay cost nothing."""
    base = simulate_config(load_config(), 3, trajectory, None, "rasid", controller="vsc").metrics
    delayed = load_config(overrides=[("test", {"sensors": {"sensor_delay": 0.003}, "estimator": {"sensor_delay": 0.003}})])
    m = simulate_config(delayed, 3, trajectory, None, "rasid", controller="vsc").metrics
    assert m["tip_mse_mm2"] < 1.5 * base["tip_mse_mm2"]


def test_cycle_scores_split_the_error_by_the_cycle_of_each_tick_and_skip_an_unreached_one():
    from rasidctl.scores import cycle_scores, tip_scores

    error = np.array([1e-3, -2e-3, 3e-4, 4e-4, -5e-4, 1e-5])
    index = np.array([0, 1, 5, 6, 7, 12])
    rows = cycle_scores(error, index, [0, 5, 10, 15])
    assert [row["cycle"] for row in rows] == [1, 2, 3]  # the fourth cycle has no scored tick
    assert rows[0]["tip_mse_mm2"] == tip_scores(error[:2])["tip_mse_mm2"]
    assert rows[1]["max_tip_error_mm"] == pytest.approx(0.5)
    assert rows[2]["tip_mse_mm2"] == pytest.approx(1e-4)
