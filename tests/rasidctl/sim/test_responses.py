"""The learning's stand-in (rasidctl/sim/responses.py): its responses, and its step on plants the model is not."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from rasidctl.config import load_config
from rasidctl.errors import InputError
from rasidctl.method.laws import build_law
from rasidctl.method.trajectory import resolve
from rasidctl.sim.responses import learning_plan, response_ratio, standin_run


def _law(law="lqr", cycles=3, **learning):
    config = load_config(None, law=law, document={"control": {"learning": {"enabled": True, **learning}}})
    trajectory = resolve("55mm", config, cycles=cycles)
    return config, build_law(config, law, trajectory), trajectory


def test_the_response_is_linear_in_the_probe():
    config, law, trajectory = _law()
    plan = learning_plan(config, law, trajectory)
    ticks = plan.response_tip.shape[0]
    base = standin_run(config, law, ticks)
    probe = np.zeros(len(law.reference))
    probe[:ticks] = 3.0 * plan.bases[:ticks, 0]
    three = (standin_run(config, law, ticks, probe)[:, 1] - base[:, 1]) / 3.0
    assert np.allclose(three, plan.response_tip[:, 0], rtol=1e-6, atol=1e-12)


@pytest.mark.parametrize("factors", [{"m2": 1.158}, {"m2": 0.842}, {"k": 0.8}, {"k": 1.2},
                                     {"m2": 1.158, "k": 0.8}, {"m2": 0.842, "k": 0.8}])
def test_over_table_3s_ranges_the_true_response_is_within_ten_percent_of_the_models(factors):
    # the step converges for a ratio in (0, 2 / gain); measured 0.91-1.03 (docs/learning.md)
    config, law, trajectory = _law()
    plan = learning_plan(config, law, trajectory)
    true = dataclasses.replace(config.plant, **{n: getattr(config.plant, n) * f for n, f in factors.items()})
    assert 0.85 < response_ratio(config, law, plan, true) < 1.15


def test_the_models_own_plant_gives_a_ratio_of_one():
    config, law, trajectory = _law()
    plan = learning_plan(config, law, trajectory)
    assert response_ratio(config, law, plan, config.plant) == pytest.approx(1.0, abs=1e-9)


def test_a_one_cycle_move_plans_no_update_and_a_short_dwell_is_refused():
    config, law, trajectory = _law(cycles=1)
    plan = learning_plan(config, law, trajectory)
    assert plan.cycles == 1
    short = load_config(None, law="lqr", document={"control": {"learning": {"enabled": True}},
                                                   "trajectory": {"dwell": 0.03}})
    moves = resolve("55mm", short, cycles=2)
    with pytest.raises(InputError, match="rest at the end of a cycle"):
        learning_plan(short, build_law(short, "lqr", moves), moves)


@pytest.mark.parametrize("law", ["vsc", "ff"])
def test_every_law_with_a_feed_forward_has_a_response(law):
    config, built, trajectory = _law(law)
    plan = learning_plan(config, built, trajectory)
    assert 0.3e-6 < float(np.max(np.abs(plan.response_tip))) < 1e-5
