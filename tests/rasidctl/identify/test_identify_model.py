"""The identification's model: the tick map, its fast simulation, and what is identifiable."""

import dataclasses

import numpy as np
import pytest

from rasidctl.config import PDGains
from rasidctl.estimator.pd_predictor import PDPredictor
from rasidctl.identify.identifiability import (IDENTIFIED, combinations_of, jacobian_rank, model_entries,
                                               parameters_from)
from rasidctl.identify.tick_model import DriveLoop, TickModel, run_linear
from rasidctl.method.design import zoh
from rasidctl.method.drive_pd import lifted_tick
from rasidctl.method.model import pendulum_state_space
from rasidctl.sim.plants import SetpointInterpolatingPD

from identify_synthetic import TABLE1, scaled

DRIVE = DriveLoop(kp=150000.0, kd=1200.0, period=1e-3, substeps=10)


def _targets(n=4000):
    t = np.arange(n) * 1e-3
    return 1e-3 * np.sin(2 * np.pi * 3 * t) + 2e-4 * np.sin(2 * np.pi * 31 * t) + 1e-4 * np.sin(2 * np.pi * 57 * t)


def test_tick_model_matches_the_sub_step_pd_simulation():
    plant = scaled(m2=1.1, k=0.8)
    r = _targets()
    pred = TickModel(plant, DRIVE).simulate(r, 0.0, np.zeros(5))
    ref = SetpointInterpolatingPD(pendulum_state_space(plant), PDGains(kp=DRIVE.kp, kd=DRIVE.kd), 1e-3, 10, 1e9)
    ref.reset((0.0, 0.0, 0.0, 0.0))
    states, mean_forces = [], []
    for target in r:
        states.append(ref.state)
        ref.advance_substeps(0.0, target)  # the explicit sub-steps, not the lift
        mean_forces.append(ref.mean_force)
    assert np.abs(np.array(states) - pred.state[:, :4]).max() < 1e-12
    assert np.abs(np.array(mean_forces[:-1]) - pred.force_mean[1:]).max() < 1e-8


def test_modal_simulation_equals_the_plain_loop():
    M = TickModel(scaled(k=0.4, b=0.1), DRIVE).M
    rng = np.random.default_rng(3)
    drive = rng.normal(size=(3000, 5)) * 1e-6
    z0 = rng.normal(size=5) * 1e-4
    modal = run_linear(M[:, :5], drive, z0)
    loop = run_linear(M[:, :5], drive, z0, modal=False)
    assert np.abs(modal - loop).max() <= 1e-9 * np.abs(loop).max()


def test_disturbance_column_is_the_predictors_and_leaves_the_other_columns_alone():
    ss = pendulum_state_space(TABLE1)
    phi, gamma = zoh(ss, 1e-4)
    M7, G7 = lifted_tick(phi, gamma, 150000.0, 1200.0 / 1e-4, 10)
    M8, G8 = lifted_tick(phi, gamma, 150000.0, 1200.0 / 1e-4, 10, disturbance=True)
    assert np.array_equal(M7, M8[:, :7]) and np.array_equal(G7, G8[:, :7])
    predictor = PDPredictor(TABLE1, PDGains(kp=150000.0, kd=1200.0), 1e-3, 10)
    assert np.allclose(M8[:, 7], predictor._disturbance_column, rtol=1e-12, atol=1e-18)
    assert M8[:, 7][2] > 0.0  # a push on the base speeds it up


def test_five_parameters_are_identifiable_given_the_geometry():
    rank, singular = jacobian_rank(TABLE1)
    assert rank == 5 and singular[-1] > 1e-3


def test_beam_length_and_centre_of_mass_are_not():
    rank, singular = jacobian_rank(TABLE1, IDENTIFIED + ("L", "r"))
    assert rank == 5 and singular[4] > 1e-3 and singular[5] < 1e-9


@pytest.mark.parametrize("factors", [{}, {"m1": 1.4, "k": 0.3}, {"m2": 0.25, "I": 1.75, "b": 2.0}])
def test_combinations_map_back_to_the_parameters(factors):
    p = scaled(**factors)
    back = parameters_from(combinations_of(p), p.L, p.r)
    for name in IDENTIFIED:
        assert getattr(back, name) == pytest.approx(getattr(p, name), rel=1e-12)


def test_another_geometry_with_the_same_combinations_is_the_same_model():
    other = parameters_from(combinations_of(TABLE1), L=0.6, r=0.3)
    assert other.m2 != pytest.approx(TABLE1.m2, rel=0.1)
    assert np.allclose(model_entries(other), model_entries(TABLE1), rtol=1e-12)


def test_a_force_constant_scales_every_parameter_together():
    # dividing m1, m2, I, k, b by k_f leaves A unchanged and multiplies B by k_f:
    # a drive delivering k_f F behaves as the scaled model driven by F
    kf = 0.95
    p = TABLE1
    q = dataclasses.replace(p, **{n: getattr(p, n) / kf for n in IDENTIFIED})
    a, b = pendulum_state_space(p), pendulum_state_space(q)
    assert np.allclose(a.A, b.A, rtol=1e-12, atol=1e-9)
    assert np.allclose(kf * a.B, b.B, rtol=1e-12)
