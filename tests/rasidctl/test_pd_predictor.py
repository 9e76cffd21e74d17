"""Prediction through the drive's PD loop equals the drive's sub-steps."""

from __future__ import annotations

import numpy as np
import pytest

from rasidctl.estimator.pd_predictor import PDPredictor
from rasidctl.method.model import pendulum_state_space
from rasidctl.sim.plants import SetpointInterpolatingPD


@pytest.mark.parametrize("ticks", [1, 3, 6, 12])
def test_prediction_equals_the_explicit_pd_substeps(default_config, ticks):
    cfg = default_config
    predictor = PDPredictor(cfg.plant, cfg.pd, cfg.rates.control_period, cfg.rates.pd_substeps)
    plant = SetpointInterpolatingPD(pendulum_state_space(cfg.plant), cfg.pd, cfg.rates.control_period,
                                    cfg.rates.pd_substeps, force_limit=1e9)
    rng = np.random.default_rng(ticks)
    x0 = tuple(rng.normal(scale=[1e-4, 1e-4, 1e-2, 1e-2]))
    plant.reset(x0)
    plant.x1_prev_fine = x0[0] - x0[2] * cfg.rates.control_period / cfg.rates.pd_substeps
    plant.r_prev = r_prev = float(rng.normal(scale=1e-4))
    targets = list(rng.normal(scale=1e-4, size=ticks))
    for r in targets:
        state = plant.advance_substeps(0.0, r)
    np.testing.assert_allclose(predictor.predict(x0, targets, r_prev), state, rtol=1e-9, atol=1e-15)


@pytest.mark.parametrize("ticks", [1, 4, 9])
def test_a_held_disturbance_force_adds_the_pd_loops_response_to_it(default_config, ticks):
    """``predict(…, disturbance=d)``: the drive's sub-steps with ``d`` [N] added to the
    PD's force on the base at every sub-step (written out here, independently)."""
    from rasidctl.method.design import zoh

    cfg = default_config
    substeps = cfg.rates.pd_substeps
    fine = cfg.rates.control_period / substeps
    predictor = PDPredictor(cfg.plant, cfg.pd, cfg.rates.control_period, substeps)
    phi, gamma = zoh(pendulum_state_space(cfg.plant), fine)
    kp, kd = cfg.pd.kp, cfg.pd.kd / fine
    rng = np.random.default_rng(100 + ticks)
    x0 = tuple(rng.normal(scale=[1e-4, 1e-4, 1e-2, 1e-2]))
    r_prev = float(rng.normal(scale=1e-4))
    targets = list(rng.normal(scale=1e-4, size=ticks))
    d = 7.5
    x, x1_prev, r_last, r_from = np.array(x0), x0[0] - x0[2] * fine, r_prev, r_prev
    for r in targets:
        for j in range(1, substeps + 1):
            r_j = r_from + (r - r_from) * j / substeps
            force = kp * (r_j - x[0]) + kd * (r_j - r_last - x[0] + x1_prev) + d
            r_last, x1_prev = r_j, x[0]
            x = phi @ x + gamma * force
        r_from = r
    predicted = predictor.predict(x0, targets, r_prev, disturbance=d)
    np.testing.assert_allclose(predicted, x, rtol=1e-9, atol=1e-15)
    without = predictor.predict(x0, targets, r_prev)
    assert predictor.predict(x0, targets, r_prev, disturbance=0.0) == without  # d = 0: the same bits
    assert not np.allclose(predicted, without, rtol=1e-6, atol=0.0)  # d moves the prediction
