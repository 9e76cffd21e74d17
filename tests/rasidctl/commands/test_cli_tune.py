"""``rasidctl tune``'s gate: the final population's candidates in turn, in the loop, until one is accepted."""

from __future__ import annotations

import pytest

from rasidctl.commands.tune import gate
from rasidctl.config import load_config
from rasidctl.studies.tuning import TABLE, current_value, layer_for

pytestmark = pytest.mark.slow  # each candidate is four lockstep runs of the daemon against the emulator


def test_a_candidate_that_trips_on_the_realistic_drive_gives_way_to_the_next_one_the_loop_accepts():
    """The ``lqr`` weights of the 2026-12-22 tuning (best on the simulation, trip 26 on the realistic
    drive, docs/tuning.md) first, the defaults second: the gate takes the second and says why not the first."""
    config = load_config(law="lqr")
    parameters = TABLE["lqr"]
    tripping = layer_for(config, parameters, [1.531e8, 1.248, 0.1876, 2.871e-6])
    default_values = [current_value(config, p) for p in parameters]
    default = layer_for(config, parameters, default_values)
    result = {"candidates": [
        {"values": [1.531e8, 1.248, 0.1876, 2.871e-6], "cost": -5.0, "scores": [], "layer": tripping},
        {"values": default_values, "cost": -4.9, "scores": [], "layer": default},
    ], "best": None, "layer": tripping}
    gate("lqr", result)
    first, second = result["gate"]
    assert not first["accepted"]
    assert any(run["profile"] == "realistic" and run["exit_code"] != 0 for run in first["runs"])
    assert second["accepted"] and result["accepted"]
    assert result["layer"] == default and result["best"]["values"] == default_values
    assert result["verified"] == second["runs"] and len(second["runs"]) == 4
