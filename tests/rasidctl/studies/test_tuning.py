"""The tuning procedure (rasidctl/studies/tuning.py) and ``rasidctl tune``."""

from __future__ import annotations

import subprocess
import sys

import pytest
import yaml

from rasidctl.cli import main
from rasidctl.config import load_config
from rasidctl.method.laws import feedforward_mass, shaper_mode
from rasidctl.studies.tuning import (
    MODEL_TABLE, REJECTED, TABLE, TUNING_PLANTS, cost, current_value, layer_for, parameters_of, tune,
)


def test_every_tunable_law_starts_from_its_defaults_inside_its_bounds():
    """(A zero weight searched in log10 starts from the lower bound: only ``lqr_q[3]``.)"""
    for law in TABLE:
        config = load_config(law=law)
        for parameter in parameters_of(law, model=True):
            value = current_value(config, parameter)
            if value == 0.0 and parameter.log:
                assert (law, parameter.key) == ("lqr", "control.lqr_q[3]")
                continue
            assert parameter.low <= value <= parameter.high, (law, parameter.key, value)


def test_a_computed_default_is_the_value_the_law_computes():
    config = load_config(law="shaper-zv")
    by_key = {p.key: p for p in MODEL_TABLE["shaper-zv"]}
    assert (current_value(config, by_key["control.shaper_hz"]),
            current_value(config, by_key["control.shaper_damping"])) == shaper_mode(config)
    pd = load_config(law="pd")
    assert current_value(pd, MODEL_TABLE["pd"][0]) == feedforward_mass(pd)


def test_a_layer_sets_one_element_of_a_vector_and_keeps_the_others():
    config = load_config(law="lqr")
    layer = layer_for(config, TABLE["lqr"], [2e8, 3.0, 0.5, 2e-4])
    assert layer == {"control": {"lqr_q": [config.control.lqr_q[0], 2e8, 3.0, 0.5], "lqr_r": 2e-4}}
    tuned = load_config(overrides=[("test", layer)], law="lqr")
    assert tuned.control.lqr_q == (0.0, 2e8, 3.0, 0.5)
    vsc = layer_for(load_config(law="vsc"), TABLE["vsc"][:1], [400.0])
    assert load_config(overrides=[("test", vsc)]).design.q_matrix[1, 1] == 400.0


def test_the_cost_is_the_mean_log_mse_over_the_plants_and_rejects_a_law_at_the_force_limit():
    config = load_config(law="ff")
    value, scores = cost("ff", layer_for(config, TABLE["ff"], [current_value(config, p) for p in TABLE["ff"]]))
    assert [s["plant"] for s in scores] == [name for name, _ in TUNING_PLANTS]
    import math

    assert value == pytest.approx(sum(math.log10(s["tip_mse_mm2"]) for s in scores) / len(scores))
    # a drive PD whose kd makes every 1 um encoder step a 60 N spike: the sub-steps reach the limit
    value, scores = cost("ff", {"pd": {"kp": 3e5, "kd": 6000.0}})
    assert value == REJECTED and scores[-1]["peak_force_N"] >= 99.9


@pytest.fixture(scope="module")
def short_tuning():
    """One short seeded tuning of ``ff`` (two generations of 4), shared by the tests that read it."""
    return tune("ff", generations=1, popsize=2, seed=3, executor="serial")


def test_a_short_tuning_never_ends_worse_than_the_default_and_its_cost_is_reproducible(short_tuning):
    result = short_tuning
    assert result["best"]["cost"] <= result["default"]["cost"]
    for parameter, value in zip(TABLE["ff"], result["best"]["values"]):
        assert parameter.low <= value <= parameter.high
    again, _ = cost("ff", result["layer"])
    assert again == result["best"]["cost"]  # the same layer, the same simulations, the same number


def test_tune_refuses_a_law_without_parameters_and_a_budget_out_of_range(capsys):
    with pytest.raises(SystemExit) as stop:
        main(["tune", "--controller", "pd-paper"])
    assert stop.value.code == 2
    with pytest.raises(SystemExit) as stop:
        main(["tune", "--controller", "vsc", "--generations", "0"])
    assert stop.value.code == 2
    err = capsys.readouterr().err
    assert "expected 1 to 1000" in err and "Traceback" not in err


def test_write_sets_the_laws_tuned_section_and_keeps_every_other_key(tmp_path):
    from rasidctl.commands.tune import write_tuned

    path = tmp_path / "site.yaml"
    path.write_text("runtime:\n  device: /dev/rasid\ntuned:\n  lqr:\n    control: {lqr_r: 0.001}\n")
    write_tuned(str(path), "ff", {"pd": {"kp": 3e5, "kd": 900.0}})
    document = yaml.safe_load(path.read_text())
    assert document["runtime"] == {"device": "/dev/rasid"}
    assert document["tuned"] == {"lqr": {"control": {"lqr_r": 0.001}}, "ff": {"pd": {"kp": 3e5, "kd": 900.0}}}
    assert load_config(path, law="ff").pd.kp == 3e5  # the file's tuned section is applied for that law


def test_write_to_a_directory_is_refused_in_one_line_with_exit_2_before_any_tuning(tmp_path):
    proc = subprocess.run(
        [sys.executable, "-m", "rasidctl", "tune", "--controller", "vsc", "--generations", "1000",
         "--write", str(tmp_path)], capture_output=True, text=True, timeout=60,
    )
    assert proc.returncode == 2
    assert proc.stderr.strip() == f"rasidctl tune: error: --write {tmp_path}: not a regular file"


def test_a_drive_pd_loop_tuned_to_ring_is_rejected_before_any_simulation():
    """kp 1.23e6 N/m with kd 100 N s/m: the nominal MSE improves (the optimiser's first find),
    the base servo has ζ = 0.018 at 59 Hz — a real drive would ring."""
    from rasidctl.studies.tuning import DRIVE_DAMPING_MIN, drive_damping

    assert drive_damping(load_config()) == pytest.approx(0.078, abs=1e-3)  # the beam under the default gains
    value, scores = cost("ff", {"pd": {"kp": 1.232e6, "kd": 100.5}})
    assert value == REJECTED and len(scores) == 1 and "damping 0.0181" in scores[0]["rejected"]
    assert drive_damping(load_config(overrides=[("test", {"pd": {"kp": 1.932e5, "kd": 609.4}})])) > DRIVE_DAMPING_MIN


def test_a_tuning_is_accepted_only_if_every_run_in_the_loop_completed_below_the_force_limit():
    from rasidctl.studies.tuning import accepted

    good = {"exit_code": 0, "tip_mse_mm2": 1e-6, "peak_force_N": 80.0, "force_limit_ticks": 0}
    assert accepted([good, good], 100.0)
    assert not accepted([good, {**good, "exit_code": 26, "tip_mse_mm2": None}], 100.0)  # tripped (realistic drive)
    assert not accepted([good, {**good, "peak_force_N": 100.0}], 100.0)  # completed, but at the limit
    assert not accepted([good, {**good, "force_limit_ticks": 1}], 100.0)  # one tick at the limit
    assert not accepted([good], 80.0)  # the configured limit, not 100 N
    assert not accepted([], 100.0)  # nothing verified is not accepted


def test_write_keeps_the_files_permissions_and_refuses_a_file_whose_tuned_is_not_a_mapping(tmp_path):
    from rasidctl.commands.tune import check_writable, write_tuned
    from rasidctl.errors import InputError

    path = tmp_path / "site.yaml"
    path.write_text("runtime:\n  settle: 0.3\n")
    path.chmod(0o640)
    write_tuned(str(path), "pd", {"pd": {"kp": 2e5}})
    assert path.stat().st_mode & 0o777 == 0o640
    assert [p.name for p in tmp_path.iterdir()] == ["site.yaml"]  # no temporary left behind
    bad = tmp_path / "bad.yaml"
    bad.write_text("tuned: [1]\n")
    with pytest.raises(InputError, match="its tuned: is not a mapping"):
        check_writable(str(bad))


def test_a_model_scale_moves_the_tip_mass_and_the_clamped_frequency_independently():
    from rasidctl.method.model import analyse
    from rasidctl.studies.tuning import scaled_model

    plant = load_config().plant
    nominal = analyse(plant).clamped_frequency_hz
    heavier = scaled_model(plant, tip_mass=1.2)
    assert heavier.m2 == pytest.approx(1.2 * plant.m2)
    assert analyse(heavier).clamped_frequency_hz == pytest.approx(nominal, rel=1e-12)  # the tip alone
    softer = scaled_model(plant, tip_mass=1.2, frequency=0.9)
    assert softer.m2 == pytest.approx(1.2 * plant.m2)
    assert analyse(softer).clamped_frequency_hz == pytest.approx(0.9 * nominal, rel=1e-12)
    assert (softer.m1, softer.L, softer.r, softer.I, softer.b) == (plant.m1, plant.L, plant.r, plant.I, plant.b)


def test_no_law_tunes_its_model_unless_asked_and_then_every_law_does():
    model_keys = {"model.tip_mass", "model.frequency", "control.shaper_hz", "control.shaper_damping",
                  "control.pd_accel_ff"}
    for law, parameters in TABLE.items():
        assert not {p.key for p in parameters} & model_keys, law  # the shipped rule: gains only
        assert {p.key for p in parameters_of(law, model=True)} & model_keys, law  # --tune-model: every law


def test_a_model_based_law_tunes_its_model_as_its_plant_and_reads_the_scales_back():
    by_key = {p.key: p for p in parameters_of("lqr", model=True)}
    assert {"model.tip_mass", "model.frequency"} <= set(by_key)
    config = load_config(law="lqr")
    layer = layer_for(config, (by_key["model.tip_mass"], by_key["model.frequency"]), [1.1, 0.95])
    assert set(layer) == {"plant"} and set(layer["plant"]) == {"m2", "k"}
    model = load_config(overrides=[("test", layer)], law="lqr")
    assert current_value(model, by_key["model.tip_mass"]) == pytest.approx(1.1, rel=1e-5)
    assert current_value(model, by_key["model.frequency"]) == pytest.approx(0.95, rel=1e-5)


def test_the_costs_truth_is_the_configured_plant_whatever_model_the_law_tunes():
    """A model 10 % heavier in the tip than the configured plant: the nominal column's truth stays
    the configured plant, so the model's error shows in the score (were the truth the law's model,
    the nominal column would be the model's own, error-free)."""
    configured = load_config().plant
    as_is = cost("ff", {"plant": {"m2": configured.m2, "k": configured.k}})[1]  # the model: the configured plant
    wrong = cost("ff", {"plant": {"m2": 1.158 * configured.m2, "k": configured.k}})[1]
    # the model now says +15.8 %: its nominal column is the old +15.8 % column's error, mirrored
    assert wrong[0]["tip_mse_mm2"] > 10 * as_is[0]["tip_mse_mm2"]
    assert wrong[1]["tip_mse_mm2"] < as_is[1]["tip_mse_mm2"] / 10  # the +15.8 % tip, now the model's own


def test_the_tunings_stand_in_has_the_loops_delay_predicted_over():
    from rasidctl.sim.loop import with_loop_delay

    config = load_config()
    delayed = with_loop_delay(config)
    delay = config.runtime.setpoint_lead / config.rates.control_hz
    assert delayed.sensors.sensor_delay == delayed.estimator.sensor_delay == delay == 0.006
    assert (delayed.plant, delayed.pd, delayed.control) == (config.plant, config.pd, config.control)


def test_the_gate_is_offered_the_final_populations_best_distinct_admissible_candidates_in_cost_order(short_tuning):
    from rasidctl.studies.tuning import GATE_CANDIDATES

    result = short_tuning
    candidates = result["candidates"]
    assert 1 <= len(candidates) <= GATE_CANDIDATES
    costs = [c["cost"] for c in candidates]
    assert costs == sorted(costs) and all(c < REJECTED for c in costs)
    assert len({tuple(c["values"]) for c in candidates}) == len(candidates)
    assert candidates[0]["layer"] == result["layer"] and candidates[0]["cost"] == result["best"]["cost"]
    for candidate in candidates:  # each as stored: its cost is its rounded values'
        assert cost("ff", candidate["layer"])[0] == candidate["cost"]


def test_tune_model_on_the_command_line_tunes_the_laws_model_from_its_current_gains(capsys):
    import json

    assert main(["tune", "--controller", "ff", "--tune-model", "--generations", "1", "--popsize", "2",
                 "--executor", "serial", "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["model"] is True
    assert result["parameters"] == ["pd.kp", "pd.kd", "model.tip_mass", "model.frequency"]
    config = load_config(law="ff")
    assert result["default"]["values"][:2] == [config.pd.kp, config.pd.kd]  # the shipped gains: round two's start
    assert result["best"]["cost"] <= result["default"]["cost"]
