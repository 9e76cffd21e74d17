"""The tuning procedure (rasidctl/studies/tuning.py) and ``rasidctl tune``."""

from __future__ import annotations

import subprocess
import sys

import pytest
import yaml

from rasidctl.cli import main
from rasidctl.config import load_config
from rasidctl.method.laws import feedforward_mass, shaper_mode
from rasidctl.studies.tuning import REJECTED, TABLE, TUNING_PLANTS, cost, current_value, layer_for, tune


def test_every_tunable_law_starts_from_its_defaults_inside_its_bounds():
    """(A zero weight searched in log10 starts from the lower bound: only ``lqr_q[3]``.)"""
    for law, parameters in TABLE.items():
        config = load_config(law=law)
        for parameter in parameters:
            value = current_value(config, parameter)
            if value == 0.0 and parameter.log:
                assert (law, parameter.key) == ("lqr", "control.lqr_q[3]")
                continue
            assert parameter.low <= value <= parameter.high, (law, parameter.key, value)


def test_a_computed_default_is_the_value_the_law_computes():
    config = load_config(law="shaper-zv")
    by_key = {p.key: p for p in TABLE["shaper-zv"]}
    assert (current_value(config, by_key["control.shaper_hz"]),
            current_value(config, by_key["control.shaper_damping"])) == shaper_mode(config)
    pd = load_config(law="pd")
    assert current_value(pd, TABLE["pd"][2]) == feedforward_mass(pd)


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


def test_a_short_tuning_never_ends_worse_than_the_default_and_its_cost_is_reproducible():
    result = tune("ff", generations=1, popsize=2, seed=3, executor="serial")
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
