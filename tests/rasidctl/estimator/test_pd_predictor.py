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


def test_the_written_out_horizons_equal_the_sum_of_the_map_bit_for_bit(default_config):
    """Each horizon's function (literals, summed left to right) against the map itself, and the
    estimate's variant (``x̂`` with its disturbance) against the state's."""
    import numpy as np

    def total(h, u):  # left to right, from 0 (what CPython 3.11's sum does; 3.12's compensates)
        acc = 0.0
        for a, b in zip(h, u):
            acc = acc + a * b
        return acc

    from rasidctl.estimator.pd_predictor import PDPredictor

    c = default_config
    p = PDPredictor(c.plant, c.pd, c.rates.control_period, c.rates.pd_substeps)
    rng = np.random.default_rng(4)
    for n in range(0, 9):
        rows, d = p._horizon(n), p._disturbance_horizon(n)
        for _ in range(50):
            x = tuple(float(v) for v in rng.normal(size=5) * 1e-2)
            targets = [float(v) for v in rng.normal(size=n) * 1e-2]
            r_prev = float(rng.normal() * 1e-2)
            u = (x[0], x[1], x[2], x[3], x[0] - x[2] * p.fine_period, r_prev, *targets)
            expected = tuple(total(h, u) + c_i * x[4] for h, c_i in zip(rows, d))
            assert p.horizon(n)(x[:4], targets, r_prev, x[4]) == expected
            assert p.horizon(n, estimate=True)(x, targets, r_prev) == expected
            assert p.predict(x[:4], targets, r_prev) == tuple(total(h, u) for h in rows)
