"""The learning across cycles (rasidctl/method/learning.py): its bases, its update, its bound, its guard."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from rasidctl.config import load_config
from rasidctl.errors import InputError
from rasidctl.method.laws import build_law
from rasidctl.method.learning import (CycleLearner, LearningPlan, basis_forces, check_learnable,
                                      convergence_radius, lowpass)
from rasidctl.method.trajectory import resolve

RATE = 1000.0


def _move(cycles: int = 4):
    config = load_config(None, law="lqr")
    return config, build_law(config, "lqr", resolve("55mm", config, cycles=cycles))


def _plan(law, trajectory_starts, response_scale=2e-6, gain=1.0, bound=100.0) -> LearningPlan:
    """A plan whose closed loop is known exactly: the tip's response to θ is ``scale × ψ`` (and its
    acceleration the second derivative)."""
    reference = law.reference
    bases = basis_forces(reference.state[:, 3], RATE, 8.0)
    response = response_scale * bases
    accel = lowpass(np.gradient(np.gradient(response, axis=0), axis=0) * RATE ** 2, 8.0, RATE)  # as learning_plan
    return LearningPlan(bases=bases, tip=np.array(reference.state[:, 1]), tip_accel=np.array(reference.tip_accel),
                        response_tip=response, response_accel=accel, template_starts=tuple(trajectory_starts[:2]),
                        cycle_starts=tuple(trajectory_starts), update_before=12, camera_lag=52, gain=gain,
                        cutoff_hz=8.0, max_correction=bound, rate_hz=RATE, camera_sigma=45e-6, accel_sigma=0.05)


def _feed_cycle(learner: CycleLearner, plan: LearningPlan, theta_true: float, noise: float = 0.0, seed: int = 0):
    """One cycle of measurements of a plant whose repeating error is ``R θ*``: the camera every 33
    ticks and the accelerometer every tick, for the learner's current ``θ``."""
    rng = np.random.default_rng(seed)
    lo = plan.cycle_starts[learner.cycle]
    hi = plan.cycle_starts[learner.cycle + 1] if learner.cycle + 1 < plan.cycles else plan.bases.shape[0]
    error = plan.response_tip[:, 0] * (theta_true - learner.theta[0])  # e = R (θ* − θ)
    accel_error = np.gradient(np.gradient(error)) * RATE ** 2
    for row in range(lo, hi):
        learner.fused(learner.run_start + row, plan.tip_accel[row] - accel_error[row])
    for row in range(lo, hi, 33):
        learner.camera(learner.run_start + row, plan.tip[row] - error[row] + noise * rng.standard_normal())


def test_the_acceleration_basis_peaks_at_one_and_a_reference_at_rest_gives_zeros():
    _, law = _move(1)
    bases = basis_forces(law.reference.state[:, 3], RATE, 8.0)
    assert bases.shape == (len(law.reference), 1)
    assert np.max(np.abs(bases)) == pytest.approx(1.0)
    assert not np.any(basis_forces(np.zeros(500), RATE, 8.0))


def test_with_the_true_responses_and_gain_one_the_learning_takes_the_whole_correction_in_one_cycle():
    config, law = _move(4)
    starts = resolve("55mm", config, cycles=4).cycle_ticks(RATE)
    plan = _plan(law, starts)
    learner = CycleLearner(plan, run_start=500, lead=6)
    _feed_cycle(learner, plan, theta_true=7.5)
    assert learner.due == 500 + starts[1] - plan.update_before
    first, forces = learner.update(learner.due)
    assert learner.theta[0] == pytest.approx(7.5, rel=1e-3)
    assert first == starts[1] - plan.update_before + 6 + 1  # the first row not planned at the update's tick
    assert np.allclose(forces, plan.bases[first:first + forces.size, 0] * learner.theta[0])


@pytest.mark.parametrize("gain", [0.3, 0.5])
def test_with_a_gain_below_one_the_parameter_error_shrinks_by_one_minus_the_gain_each_cycle(gain):
    config, law = _move(5)
    starts = resolve("55mm", config, cycles=5).cycle_ticks(RATE)
    plan = _plan(law, starts, gain=gain)
    learner = CycleLearner(plan, run_start=500, lead=6)
    errors = []
    for _ in range(4):
        _feed_cycle(learner, plan, theta_true=10.0)
        learner.update(learner.due)
        errors.append(10.0 - learner.theta[0])
    for before, after in zip(errors, errors[1:]):
        assert after == pytest.approx((1 - gain) * before, rel=1e-2)


def test_the_correction_never_exceeds_its_bound_and_the_update_says_so():
    config, law = _move(3)
    starts = resolve("55mm", config, cycles=3).cycle_ticks(RATE)
    plan = _plan(law, starts, bound=2.0)
    learner = CycleLearner(plan, run_start=500, lead=6)
    _feed_cycle(learner, plan, theta_true=50.0)
    _, forces = learner.update(learner.due)
    assert np.max(np.abs(forces)) == pytest.approx(2.0)
    assert learner.history[-1]["bounded"] is True and learner.history[-1]["correction_peak_N"] == 2.0


def test_a_cycle_without_measurements_leaves_the_correction_as_it_was():
    config, law = _move(3)
    plan = _plan(law, resolve("55mm", config, cycles=3).cycle_ticks(RATE))
    learner = CycleLearner(plan, run_start=500, lead=6)
    learner.update(learner.due)
    assert learner.theta[0] == 0.0 and learner.history[-1]["skipped"] == "too few samples in the cycle"


def test_a_camera_error_that_keeps_growing_freezes_the_learning_at_the_best_cycles_correction():
    config, law = _move(6)
    plan = _plan(law, resolve("55mm", config, cycles=6).cycle_ticks(RATE), gain=1.0)
    learner = CycleLearner(plan, run_start=500, lead=6)
    best = learner.theta.copy()  # the correction the best cycle ran with
    _feed_cycle(learner, plan, theta_true=1.0)  # a small error: the best cycle
    learner.update(learner.due)
    for _ in range(2):  # then a camera that reports 40x that, cycle after cycle
        _feed_cycle(learner, plan, theta_true=learner.theta[0] + 40.0)
        learner.update(learner.due)
    assert learner.frozen is not None and "frozen" in learner.frozen
    assert np.array_equal(learner.theta, best)
    assert learner.report()["state"].startswith("frozen")


def test_the_last_cycle_has_no_update():
    config, law = _move(2)
    plan = _plan(law, resolve("55mm", config, cycles=2).cycle_ticks(RATE))
    learner = CycleLearner(plan, run_start=0, lead=6)
    learner.update(learner.due)
    assert learner.due == -1


@pytest.mark.parametrize("gain", [0.3, 1.0])
def test_with_exact_responses_the_convergence_radius_is_one_minus_the_gain(gain):
    responses = np.random.default_rng(3).standard_normal((200, 1))
    assert convergence_radius(responses, responses, gain) == pytest.approx(1.0 - gain)
    assert convergence_radius(responses, 3.0 * responses, 1.0) == pytest.approx(2.0)  # 3x the model: diverges


@pytest.mark.parametrize("law", ["pd", "shaper-zv", "pd-paper", "vsc-paper"])
def test_a_law_without_a_force_feed_forward_is_refused_naming_the_ones_that_learn(law):
    with pytest.raises(InputError, match="learning works with vsc, lqr, ff"):
        check_learnable(law, (0, 1000), 200, 64)


def test_a_rest_too_short_for_the_update_is_refused():
    with pytest.raises(InputError, match="rest at the end of a cycle"):
        check_learnable("lqr", (0, 1000), 50, 64)


def test_the_learnings_settings_are_checked_as_every_key():
    from rasidctl.errors import ConfigError

    for bad in ({"gain": 0.0}, {"gain": 1.5}, {"q_filter_hz": 0.1}, {"max_correction_N": -1.0}, {"unknown": 1}):
        with pytest.raises(ConfigError):
            load_config(None, document={"control": {"learning": {"enabled": True, **bad}}})
    assert dataclasses.asdict(load_config(None).control.learning) == {
        "enabled": False, "gain": 0.3, "q_filter_hz": 8.0, "max_correction_N": 20.0}
