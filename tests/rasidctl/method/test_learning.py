"""The learning across cycles (rasidctl/method/learning.py): its basis, its estimate, its bound, its guard."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from rasidctl.config import load_config
from rasidctl.errors import ConfigError, InputError
from rasidctl.method.laws import build_law
from rasidctl.method.learning import (CycleLearner, LearningPlan, basis_forces, check_learnable,
                                      convergence_radius)
from rasidctl.method.trajectory import resolve

RATE = 1000.0
SCALE = 2e-6  # the synthetic loop's tip response: 2 µm per N of the basis


def _plan(cycles: int, gain=1.0, bound=100.0) -> LearningPlan:
    """A plan whose closed loop is known exactly: the tip's response to θ is ``SCALE × ψ``."""
    config = load_config(None, law="lqr")
    trajectory = resolve("55mm", config, cycles=cycles)
    reference = build_law(config, "lqr", trajectory).reference
    bases = basis_forces(reference.state[:, 3], RATE, 8.0)
    starts = tuple(trajectory.cycle_ticks(RATE))
    return LearningPlan(bases=bases, tip=np.array(reference.state[:, 1]), response_tip=SCALE * bases,
                        template_starts=starts[:2], cycle_starts=starts, update_before=12, camera_lag=52,
                        gain=gain, cutoff_hz=8.0, max_correction=bound, rate_hz=RATE)


def _feed_cycle(learner: CycleLearner, theta_true: float, noise: float = 0.0, rng=None):
    """One cycle of camera frames (every 33 ticks) of a loop whose repeating error is ``R θ*``,
    run with the learner's current ``θ``."""
    plan = learner.plan
    lo = plan.cycle_starts[learner.cycle]
    hi = plan.cycle_starts[learner.cycle + 1] if learner.cycle + 1 < plan.cycles else plan.tip.size
    error = plan.response_tip[:, 0] * (theta_true - learner.theta)  # e = R (θ* − θ)
    for row in range(lo, hi, 33):
        jitter = noise * rng.standard_normal() if noise else 0.0
        learner.camera(learner.run_start + row, plan.tip[row] - error[row] + jitter)


def test_the_acceleration_basis_peaks_at_one_and_a_reference_at_rest_gives_zeros():
    plan = _plan(1)
    assert plan.bases.shape == (plan.tip.size, 1)
    assert np.max(np.abs(plan.bases)) == pytest.approx(1.0)
    assert not np.any(basis_forces(np.zeros(500), RATE, 8.0))


def test_with_gain_one_and_exact_measurements_one_cycle_learns_the_whole_correction():
    plan = _plan(4)
    learner = CycleLearner(plan, run_start=500, lead=6)
    _feed_cycle(learner, theta_true=7.5)
    assert learner.due == 500 + plan.cycle_starts[1] - plan.update_before
    first, forces = learner.update(learner.due)
    assert learner.theta == pytest.approx(7.5, rel=1e-9)
    assert first == plan.cycle_starts[1] - plan.update_before + 6 + 1  # the first row not planned yet
    assert np.allclose(forces, plan.bases[first:first + forces.size, 0] * 7.5)


def test_a_first_noisy_cycle_moves_the_correction_less_than_its_measurement():
    plan = _plan(3, gain=0.1)
    learner = CycleLearner(plan, run_start=0, lead=6)
    _feed_cycle(learner, theta_true=0.0, noise=45e-6, rng=np.random.default_rng(0))
    learner.update(learner.due)
    fit = learner.history[-1]
    assert 0.0 < fit["filter_gain"] < 1.0
    assert abs(learner.theta) < abs(fit["measured_N"])  # shrunk toward the model by its uncertainty


def test_with_noise_the_estimate_averages_the_cycles_and_its_uncertainty_shrinks():
    plan = _plan(41, gain=0.05)
    learner = CycleLearner(plan, run_start=0, lead=6)
    rng = np.random.default_rng(1)
    for _ in range(40):
        _feed_cycle(learner, theta_true=8.0, noise=45e-6, rng=rng)
        learner.update(learner.due)
    sds = [entry["estimate_sd_N"] for entry in learner.history]
    assert sds[-1] < 0.5 * sds[0]
    assert abs(learner.theta - 8.0) < 3.0 * sds[-1] + 0.5  # unbiased within its own uncertainty


def test_the_correction_never_exceeds_its_bound_and_the_update_says_so():
    plan = _plan(3, bound=2.0)
    learner = CycleLearner(plan, run_start=500, lead=6)
    _feed_cycle(learner, theta_true=50.0)
    _, forces = learner.update(learner.due)
    assert np.max(np.abs(forces)) == pytest.approx(2.0)
    assert learner.history[-1]["bounded"] is True and learner.history[-1]["correction_peak_N"] == pytest.approx(2.0)


def test_a_cycle_without_enough_camera_frames_leaves_the_correction_as_it_was():
    learner = CycleLearner(_plan(3), run_start=500, lead=6)
    learner.camera(500 + 300, 0.0)  # one frame only
    learner.update(learner.due)
    assert learner.theta == 0.0 and "camera frames" in learner.history[-1]["skipped"]


def test_a_camera_error_that_keeps_growing_freezes_the_learning_at_the_best_cycles_correction():
    learner = CycleLearner(_plan(6), run_start=0, lead=6)
    _feed_cycle(learner, theta_true=1.0)  # a small error: the best cycle, run with θ = 0
    learner.update(learner.due)
    for _ in range(2):  # then a camera that reports 40x that, cycle after cycle
        _feed_cycle(learner, theta_true=learner.theta + 40.0)
        learner.update(learner.due)
    assert learner.frozen is not None and learner.theta == 0.0
    assert learner.report()["state"].startswith("frozen")
    _feed_cycle(learner, theta_true=5.0)
    learner.update(learner.due)
    assert learner.theta == 0.0  # frozen stays frozen


def test_the_last_cycle_has_no_update_and_a_frame_outside_the_run_is_ignored():
    learner = CycleLearner(_plan(2), run_start=0, lead=6)
    learner.camera(-5, 0.0)
    learner.camera(10 ** 7, 0.0)
    assert learner.cameras == {}
    learner.update(learner.due)
    assert learner.due == -1


def test_a_repeated_capture_tick_counts_once_and_an_outlier_is_left_out_of_the_fit():
    plan = _plan(3, gain=1.0)
    clean = CycleLearner(plan, run_start=0, lead=6)
    _feed_cycle(clean, theta_true=4.0, noise=45e-6, rng=np.random.default_rng(5))
    clean.update(clean.due)
    hostile = CycleLearner(plan, run_start=0, lead=6)
    _feed_cycle(hostile, theta_true=4.0, noise=45e-6, rng=np.random.default_rng(5))
    row = next(iter(hostile.cameras))
    first = hostile.cameras[row]
    hostile.camera(row, first + 0.3)  # the same capture tick again, 0.3 m off: ignored
    assert hostile.cameras[row] == first
    other = sorted(hostile.cameras)[10]
    hostile.cameras[other] += 0.3  # one frame 0.3 m off (as a frame the estimator did not gate could be)
    hostile.update(hostile.due)
    assert hostile.history[-1]["camera_outliers"] == 1
    assert hostile.theta == pytest.approx(clean.theta, abs=1.0)
    assert hostile.history[-1]["estimate_sd_N"] < 2.0 * clean.history[-1]["estimate_sd_N"]


def test_a_camera_that_floods_frames_cannot_grow_the_learner():
    from rasidctl.method.learning import MAX_FRAMES

    plan = _plan(2)
    learner = CycleLearner(plan, run_start=0, lead=6)
    for row in range(plan.tip.size):
        learner.camera(row, 0.0)
    assert len(learner.cameras) == min(MAX_FRAMES, plan.tip.size)


@pytest.mark.parametrize("gain", [0.3, 1.0])
def test_with_the_models_own_response_the_step_contracts_by_one_minus_the_gain(gain):
    response = np.random.default_rng(3).standard_normal(200)
    assert convergence_radius(response, response, gain) == pytest.approx(1.0 - gain)
    assert convergence_radius(response, 3.0 * response, 1.0) == pytest.approx(2.0)  # 3x the model: diverges


@pytest.mark.parametrize("law", ["pd", "shaper-zv", "pd-paper", "vsc-paper"])
def test_a_law_without_a_force_feed_forward_is_refused_naming_the_ones_that_learn(law):
    with pytest.raises(InputError, match="learning works with vsc, lqr, ff"):
        check_learnable(law, (0, 1000), 200, 64)


def test_a_rest_too_short_for_the_update_is_refused():
    with pytest.raises(InputError, match="rest at the end of a cycle"):
        check_learnable("lqr", (0, 1000), 50, 64)


def test_the_learnings_settings_are_checked_as_every_key():
    for bad in ({"gain": 0.0}, {"gain": 1.5}, {"q_filter_hz": 0.1}, {"max_correction_N": -1.0}, {"unknown": 1}):
        with pytest.raises(ConfigError):
            load_config(None, document={"control": {"learning": {"enabled": True, **bad}}})
    assert dataclasses.asdict(load_config(None).control.learning) == {
        "enabled": False, "gain": 0.03, "q_filter_hz": 8.0, "max_correction_N": 20.0}


def test_the_plan_of_a_run_holds_the_closed_loops_response_and_the_cycles():
    from rasidctl.sim.responses import learning_plan

    config = load_config(None, law="lqr", document={"control": {"learning": {"enabled": True}}})
    trajectory = resolve("55mm", config, cycles=3)
    plan = learning_plan(config, build_law(config, "lqr", trajectory), trajectory)
    assert plan.cycle_starts == tuple(trajectory.cycle_ticks(RATE))
    peak = float(np.max(np.abs(plan.response_tip)))
    assert 0.5e-6 < peak < 5e-6  # about 1.3 µm of tip per N of correction (measured, docs/learning.md)
    assert math.isfinite(peak) and plan.response_tip.shape[0] == plan.cycle_starts[2]
    off = load_config(None, law="lqr")
    assert learning_plan(off, build_law(off, "lqr", trajectory), trajectory) is None


def test_a_run_that_starts_from_an_earlier_estimate_runs_its_correction_from_the_first_row():
    from rasidctl.method.learning import Learned

    plan = _plan(3)
    learner = CycleLearner(plan, run_start=0, lead=6, learned=Learned(5.0, 4.0, 7))
    assert learner.theta == 5.0 and learner.report()["started_from"] == {"estimate_N": 5.0, "sd_N": 2.0,
                                                                         "cycles": 7}
    first, forces = learner.initial()
    assert first == 0 and forces.size == learner.due + 6 + 1
    assert np.allclose(forces, 5.0 * plan.bases[:forces.size, 0])
    bounded = CycleLearner(_plan(3, bound=2.0), run_start=0, lead=6, learned=Learned(50.0, 4.0, 7))
    assert bounded.theta == 2.0  # the bound holds for a carried estimate too


def test_the_last_cycle_is_measured_after_a_completed_run_and_only_once():
    plan = _plan(2)
    learner = CycleLearner(plan, run_start=0, lead=6)
    _feed_cycle(learner, theta_true=6.0)
    learner.update(learner.due)
    _feed_cycle(learner, theta_true=6.0)  # the last cycle: no update in the run
    learned = learner.finish(completed=True)
    assert learned.cycles == 2 and learner.history[-1]["after_the_run"] is True
    assert learner.finish(completed=True) == learned  # once only
    interrupted = CycleLearner(plan, run_start=0, lead=6)
    _feed_cycle(interrupted, theta_true=6.0)
    assert interrupted.finish(completed=False).cycles == 0  # a run that did not complete its last cycle


@pytest.mark.parametrize("data", [None, [], {"estimate_N": 1.0}, {"estimate_N": "x", "sd_N": 1.0, "cycles": 1},
                                  {"estimate_N": float("nan"), "sd_N": 1.0, "cycles": 1},
                                  {"estimate_N": 1e9, "sd_N": 1.0, "cycles": 1},
                                  {"estimate_N": 1.0, "sd_N": 0.0, "cycles": 1},
                                  {"estimate_N": 1.0, "sd_N": 1.0, "cycles": True},
                                  {"estimate_N": 1.0, "sd_N": 1.0, "cycles": -1},
                                  {"estimate_N": 1.0, "sd_N": 1.0, "cycles": 1, "extra": 0}])
def test_a_hostile_learned_start_is_refused_naming_it(data):
    from rasidctl.method.learning import Learned

    with pytest.raises(InputError, match="the learning's start"):
        Learned.from_dict(data, "x.frames: metadata")
