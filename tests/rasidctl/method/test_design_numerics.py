"""A design that cannot be computed is one DesignError, never a numpy/float exception.

The schema bounds the plant (``rasidctl/config/schema.py``), but the design must be
safe against anything: these tests bypass the schema (``dataclasses.replace``)
with values far beyond it, and the corners of what the schema lets through.
"""

from __future__ import annotations

import dataclasses
import itertools
import warnings

import numpy as np
import pytest

from rasidctl.method.design import design_vsc
from rasidctl.errors import DesignError
from rasidctl.method.laws import build_law
from rasidctl.method.trajectory import resolve

EXTREMES = [1e-300, 1e-12, 1e12, 1e300]
LAWS = ("vsc", "vsc-paper", "lqr")


def with_plant(config, **values):
    return dataclasses.replace(config, plant=dataclasses.replace(config.plant, **values))


def outcome(config, law, trajectory):
    """'ok' or 'DesignError'; any other exception or a warning fails the test."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a RuntimeWarning would be a line on stderr
        try:
            built = build_law(config, law, trajectory)
        except DesignError as exc:
            assert "\n" not in str(exc) and len(str(exc)) < 300
            return "DesignError"
    assert np.all(np.isfinite(built.reference.state)) and np.all(np.isfinite(built.reference.force))
    return "ok"


@pytest.mark.parametrize("name", ["m1", "m2", "L", "r", "I", "k", "b"])
def test_extreme_plant_values_beyond_the_schema_are_a_design_error_or_a_finite_design(default_config, name):
    trajectory = resolve("55mm", default_config, cycles=1)
    for value, law in itertools.product(EXTREMES, LAWS):
        outcome(with_plant(default_config, **{name: value}), law, trajectory)


@pytest.mark.parametrize("values, phrase", [
    ({"m1": 1e300}, "singular"),                                  # was: accepted, B2 lost in round-off
    ({"L": 1e300}, "cannot be computed"),                         # was: LinAlgError (SVD did not converge)
    ({"r": 1e300}, r"cannot be computed for these values \(OverflowError"),  # was: OverflowError
    ({"k": 1e300}, "overflows"),
    ({"m1": 1e-300, "m2": 1e-300}, "overflows"),
])
def test_the_reported_numerical_failures_are_design_errors(default_config, values, phrase):
    with pytest.raises(DesignError, match=phrase):
        design_vsc(with_plant(default_config, **values))


def test_a_non_minimum_phase_tip_refuses_the_model_reference_but_not_the_paper_one(default_config):
    # I = m2 r (L - r) exactly: e = 0, the flat-output filter was a ZeroDivisionError;
    # I tiny: the filter is unstable and its response overflowed (20 warning lines, exit 0)
    trajectory = resolve("55mm", default_config, cycles=1)
    for plant in ({"m2": 1.0, "r": 0.5, "L": 1.0, "I": 0.25}, {"I": 1e-300}):
        config = with_plant(default_config, **plant)
        with pytest.raises(DesignError, match="minimum-phase tip zeros"):
            build_law(config, "vsc", trajectory)
        assert outcome(config, "vsc-paper", trajectory) == "ok"


def test_the_corners_of_the_schema_box_design_or_refuse_cleanly(default_config):
    box = {"m1": (1e-3, 1e4), "m2": (1e-3, 1e4), "L": (1e-3, 10.0), "I": (1e-9, 1e5), "k": (1e-3, 1e9),
           "b": (0.0, 1e6)}
    trajectory = resolve("55mm", default_config, cycles=1)
    seen = set()
    for corner in itertools.product(*box.values()):
        plant = dict(zip(box, corner))
        plant["r"] = plant["L"] / 2
        seen.add(outcome(with_plant(default_config, **plant), "vsc", trajectory))
    assert seen <= {"ok", "DesignError"}
