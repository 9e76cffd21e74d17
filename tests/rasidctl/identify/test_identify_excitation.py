"""The identification experiment: a multisine that starts and ends at rest and stays inside the limits."""

import dataclasses

import numpy as np
import pytest

from rasidctl.config import load_config
from rasidctl.errors import InputError
from rasidctl.identify.excitation import ExcitationSpec, design_excitation, excitation_lines
from rasidctl.identify.experiment import write_excitation_csv
from rasidctl.method.trajectory import from_csv
from rasidctl.method.motion_check import MotionError

CONFIG = load_config(None)


def test_excitation_starts_and_ends_at_rest():
    ex = design_excitation(CONFIG, ExcitationSpec())
    seg = ex.trajectory.segments
    for values in (seg.p0, seg.v0, seg.a0):
        assert abs(values[0]) < 1e-12 and abs(values[-1]) < 1e-9
    assert ex.trajectory.duration == pytest.approx(ExcitationSpec().duration)


def test_excitation_stays_within_every_bound_it_was_scaled_to():
    spec = ExcitationSpec()
    ex = design_excitation(CONFIG, spec)
    x = ex.trajectory.segments.p0
    assert np.max(np.abs(x)) <= spec.amplitude * (1 + 1e-9)
    assert np.max(np.abs(ex.motion.force)) <= spec.force_fraction * CONFIG.actuator.force_limit * (1 + 1e-9)
    deflection = np.abs(ex.motion.state[:, 1] - ex.motion.state[:, 0])
    assert np.max(deflection) <= 0.5 * CONFIG.runtime.tip_error_limit * (1 + 1e-9)
    assert ex.limited_by in ("amplitude", "force", "tip deflection", "tip following", "base following", "speed",
                             "acceleration")


def test_excitation_lines_cover_the_band_and_the_beam_mode_on_the_grid():
    spec = ExcitationSpec()
    lines = excitation_lines(spec, 33.7)
    assert lines[0] >= spec.f_low and lines[-1] <= spec.f_high
    assert np.allclose(lines * spec.period, np.round(lines * spec.period))
    near_mode = lines[(lines > 0.6 * 33.7) & (lines < 1.4 * 33.7)]
    assert np.all(np.diff(near_mode) <= 1.0 / spec.period + 1e-9)  # every grid line around the mode


def test_other_seeds_give_other_signals_with_the_same_lines():
    a = design_excitation(CONFIG, ExcitationSpec(seed=1))
    b = design_excitation(CONFIG, ExcitationSpec(seed=2))
    assert np.array_equal(a.frequencies, b.frequencies)
    assert np.abs(a.trajectory.segments.p0 - b.trajectory.segments.p0).max() > 1e-4


@pytest.mark.parametrize("field, value, words", [
    ("amplitude", 0.5, "amplitude"), ("amplitude", float("nan"), "amplitude"), ("periods", 0, "periods"),
    ("periods", 10**6, "periods"), ("f_high", 0.5, "band"), ("period", 1e9, "period"),
    ("force_fraction", 1.5, "force_fraction"), ("lines", 10**7, "lines"), ("f_low", 0.1, "grid"),
])
def test_bad_excitation_settings_are_refused_naming_the_setting(field, value, words):
    with pytest.raises(InputError, match=words):
        design_excitation(CONFIG, dataclasses.replace(ExcitationSpec(), **{field: value}))


def test_an_excitation_beyond_the_travel_is_refused_before_anything_moves():
    config = dataclasses.replace(CONFIG, runtime=dataclasses.replace(CONFIG.runtime, travel=(-0.0005, 0.0005)))
    with pytest.raises(MotionError, match="travel"):
        design_excitation(config, ExcitationSpec())


def test_excitation_csv_reads_back_bit_for_bit(tmp_path):
    ex = design_excitation(CONFIG, ExcitationSpec())
    back = from_csv(write_excitation_csv(ex, tmp_path / "e.csv"), rate_hz=1000)
    for name in ("t0", "p0", "v0", "a0"):
        assert np.array_equal(getattr(back.segments, name), getattr(ex.trajectory.segments, name))
