"""The bake-off grid, its commands and its per-column verdict (the runs themselves: test_reproduce)."""

from __future__ import annotations

from dataclasses import asdict

import pytest

from rasidctl.config import load_config
from rasidctl.studies.bakeoff import (
    COMPETITORS, OURS, PLANT_ERRORS, SHAPERS, Cell, cells, command, misset_layer, summarise, true_values,
)


def run(controller, mse, profile="ideal", plant="nominal", code=0, peak=50.0, misset=None, at_limit=0):
    return {"cell": asdict(Cell(controller, profile, plant, misset)), "exit_code": code, "tip_mse_mm2": mse,
            "peak_force_N": peak, "force_limit_ticks": at_limit}


def test_the_full_grid_is_every_law_on_both_drives_and_every_plant_error_plus_the_misset_shapers():
    grid = cells()
    laws = COMPETITORS + (OURS,)
    assert len(grid) == len(laws) * 2 * len(PLANT_ERRORS) + len(SHAPERS) * 2 * 2
    assert len(set(grid)) == len(grid)
    assert {c.misset for c in grid if c.controller not in SHAPERS} == {None}
    assert {(c.plant, c.misset) for c in grid if c.misset is not None} == {("nominal", 0.9), ("nominal", 1.1)}


def test_each_column_is_the_command_a_user_types(default_config):
    heavy = command(default_config, Cell("lqr", "realistic", "m2 +15.8 %"))
    assert heavy == ["rasidctl", "run", "--clock", "lockstep", "--controller", "lqr", "--sim-profile", "realistic",
                     "--true", "m2=2.953", "--json"]
    assert true_values(default_config, "m2 +10.5 %") == {"m2": 2.818}  # the paper's tip masses, to the gram
    assert true_values(default_config, "k −20 %") == {"k": 25759.2}
    assert command(default_config, Cell("vsc", "ideal", "nominal")) == [
        "rasidctl", "run", "--clock", "lockstep", "--controller", "vsc", "--json"]


def test_a_misset_shaper_is_told_a_frequency_off_by_the_factor():
    config = load_config(law="shaper-zv")
    from rasidctl.method.laws import shaper_mode

    frequency, damping = shaper_mode(config)
    layer = misset_layer(config, 1.1)
    assert layer["control"]["shaper_hz"] == pytest.approx(1.1 * frequency, abs=1e-4)
    assert layer["control"]["shaper_damping"] == pytest.approx(damping, abs=1e-5)


def test_the_best_competitor_is_the_lowest_mse_that_completed_within_the_force_limit():
    runs = [
        run("vsc", 2e-6), run("lqr", 1e-6, peak=120.0),  # beyond the force limit: does not count
        run("ff", 5e-6), run("pd", None, code=26),  # a trip does not count
        run("shaper-zv", 1e-8, misset=0.9),  # a mis-set shaper is not a column's competitor
        run("shaper-ei", 1e-9, peak=99.95), run("shaper-mzv", 1e-9, at_limit=2),  # at the limit: do not count
        run("shaper-zv", 8e-6),
    ]
    (column,) = summarise(runs, force_limit=100.0)["columns"]
    assert column["best"] == "ff" and column["best_mse"] == 5e-6
    assert column["ratio"] == pytest.approx(0.4)


def test_the_goal_is_met_only_when_ours_is_at_most_half_the_best_in_every_column():
    won = [run("vsc", 1e-6), run("ff", 2e-6), run("vsc", 1e-6, plant="k +20 %"), run("ff", 2.1e-6, plant="k +20 %")]
    result = summarise(won, 100.0)
    assert result["goal_met"] and result["goal_met_columns"] == 2
    lost = won[:2] + [run("vsc", 1e-6, plant="k +20 %"), run("ff", 1.9e-6, plant="k +20 %")]
    result = summarise(lost, 100.0)
    assert not result["goal_met"] and result["goal_met_columns"] == 1


def test_our_trip_leaves_the_columns_ratio_empty_and_the_goal_unmet():
    result = summarise([run("vsc", None, code=22), run("ff", 2e-6)], 100.0)
    (column,) = result["columns"]
    assert column["ratio"] is None and not column["ours_completed"] and column["best"] == "ff"
    assert not result["goal_met"]


def test_the_held_out_columns_are_apart_from_the_tunings_plants_and_include_two_table3_corners():
    from rasidctl.method.paper import TABLE3_RANGES_PCT
    from rasidctl.studies.bakeoff import HEAVY_CORNER, HELD_OUT, TIGHT_CORNER
    from rasidctl.studies.tuning import TUNING_PLANTS

    trained = {name for name, _ in TUNING_PLANTS}
    assert not trained & set(HELD_OUT)
    assert trained | set(HELD_OUT) == {name for name, _ in PLANT_ERRORS}
    assert dict(TUNING_PLANTS).items() <= dict(PLANT_ERRORS).items()  # the same factors where they share a name
    assert {"m2 +10.5 %", TIGHT_CORNER, HEAVY_CORNER} <= set(HELD_OUT)
    for corner in (TIGHT_CORNER, HEAVY_CORNER):  # every factor at one end of Table 3's range
        factors = dict(PLANT_ERRORS)[corner]
        assert len(factors) >= 2
        for name, factor in factors.items():
            assert round(100 * factor) in TABLE3_RANGES_PCT[name], (corner, name)


def test_a_corners_command_tells_the_emulator_every_true_parameter(default_config):
    from rasidctl.studies.bakeoff import TIGHT_CORNER

    args = command(default_config, Cell("ff", "ideal", TIGHT_CORNER))
    assert args[-7:] == ["--true", "I=0.419", "--true", "L=0.537", "--true", "m2=2.677", "--json"]
