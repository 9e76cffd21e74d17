"""The output-error fit on synthetic experiments: it finds the parameters from Table 1's start
anywhere in Table 3's ranges, and refuses experiments that cannot determine them."""

import dataclasses

import numpy as np
import pytest

from rasidctl.identify.errors import IdentifyError
from rasidctl.identify.fit import check_held_out, fit, fit_percent
from rasidctl.identify.identifiability import IDENTIFIED

from identify_synthetic import TABLE1, scaled, synthetic_experiment

# Table 3's ranges (percent of Table 1), each end; and two sets far off in several at once
TABLE3_CORNERS = [
    {"m1": 0.4}, {"m1": 1.4}, {"m2": 0.25}, {"m2": 1.05}, {"k": 0.3}, {"k": 1.35}, {"b": 0.1}, {"b": 2.0},
    {"I": 0.96}, {"I": 1.75}, {"m1": 0.7, "m2": 0.5, "k": 0.4, "b": 1.8, "I": 1.5},
    {"m1": 1.3, "m2": 1.05, "k": 1.3, "b": 0.2, "I": 1.0},
]


@pytest.mark.parametrize("factors", TABLE3_CORNERS, ids=lambda f: ",".join(f"{k}{v:g}" for k, v in f.items()))
def test_fit_converges_from_table1_anywhere_in_table3(factors):
    true = scaled(**factors)
    result = fit(synthetic_experiment(true), TABLE1)
    for name in IDENTIFIED:
        tolerance = 0.15 if name == "b" else 0.03
        assert getattr(result.plant, name) == pytest.approx(getattr(true, name), rel=tolerance), name


def test_noise_free_data_gives_the_parameters_to_round_off_and_standard_errors_near_zero():
    true = scaled(m2=1.1, k=0.8)
    result = fit(synthetic_experiment(true, noise=False), TABLE1)
    for name in IDENTIFIED:
        assert getattr(result.plant, name) == pytest.approx(getattr(true, name), rel=1e-5)
    assert max(result.relative_stderr().values()) < 1e-5


def test_standard_errors_are_of_the_size_of_the_errors():
    true = scaled(m2=1.1, k=0.8)
    errors = []
    for seed in (1, 2, 3):
        result = fit(synthetic_experiment(true, seed=seed), TABLE1)
        errors.append([(getattr(result.plant, n) - getattr(true, n)) / result.stderr[n] for n in IDENTIFIED])
    z = np.abs(np.array(errors))
    assert np.all(z < 5.0)          # not grossly optimistic
    assert np.median(z) > 0.05      # not absurdly pessimistic


def test_held_out_fit_is_high_for_the_identified_model_and_low_for_the_nominal():
    true = scaled(m2=1.1, k=0.8)
    result = fit(synthetic_experiment(true, seed=1), TABLE1)
    held_out = synthetic_experiment(true, seed=2)
    identified = fit_percent(held_out, result.plant, result.nuisance)
    nominal = fit_percent(held_out, TABLE1)
    assert identified["accel"] > 95 and identified["camera"] > 80
    assert nominal["accel"] < identified["accel"] - 30


def test_a_model_that_explains_the_held_out_experiment_badly_is_refused():
    # fitted on one beam, checked on another (a heavier tip added between the experiments)
    result = fit(synthetic_experiment(TABLE1, seed=1), TABLE1)
    other = synthetic_experiment(scaled(m2=1.3, k=0.7), seed=2)
    with pytest.raises(IdentifyError, match="explains the held-out experiment badly"):
        check_held_out(fit_percent(other, result.plant, result.nuisance))
    check_held_out(fit_percent(synthetic_experiment(TABLE1, seed=2), result.plant, result.nuisance))


def test_a_held_out_fit_without_a_channel_is_refused():
    with pytest.raises(IdentifyError, match="camera nan"):
        check_held_out({"encoder": 99.0, "force": 90.0, "accel": 97.0})


def _cut(exp, n):
    return exp.window(0, n)


def test_a_too_short_experiment_is_refused():
    with pytest.raises(IdentifyError, match="too short"):
        fit(_cut(synthetic_experiment(TABLE1), 1500), TABLE1)


def test_a_saturated_experiment_is_refused():
    exp = synthetic_experiment(TABLE1)
    exp.saturated[100:200] = True
    with pytest.raises(IdentifyError, match="clamp"):
        fit(exp, TABLE1)


def test_an_experiment_without_camera_frames_is_refused():
    exp = synthetic_experiment(TABLE1)
    exp = dataclasses.replace(exp, camera_index=exp.camera_index[:5], camera_tip=exp.camera_tip[:5])
    with pytest.raises(IdentifyError, match="camera"):
        fit(exp, TABLE1)


def test_an_experiment_that_does_not_excite_the_beam_is_refused():
    # a slow 1 Hz sine: the rigid body moves, the beam barely bends
    t = np.arange(3000) * 1e-3
    exp = synthetic_experiment(TABLE1, targets=2e-4 * np.sin(2 * np.pi * t) ** 2)
    with pytest.raises(IdentifyError, match="does not excite"):
        fit(exp, TABLE1)


def test_an_experiment_that_lost_more_than_one_percent_of_its_frames_is_refused():
    exp = synthetic_experiment(TABLE1)
    exp.lost_frames = len(exp) // 50  # (the reader's count of them: tests/rasidctl/identify/test_identify_data.py)
    with pytest.raises(IdentifyError, match="missing"):
        fit(exp, TABLE1)
