"""Prediction through the drive's PD loop equals the drive's sub-steps."""

from __future__ import annotations

import numpy as np
import pytest

from rasidctl.estimator.pd_predictor import PDPredictor
from rasidctl.model import pendulum_state_space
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
