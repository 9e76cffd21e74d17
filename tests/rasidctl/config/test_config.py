"""Loading, merging and validating configuration files and flags."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from rasidctl.config import Config, load_config
from rasidctl.config.files import parse_yaml
from rasidctl.errors import ConfigError, RasidctlError


def write(tmp_path, text: str):
    path = tmp_path / "user.yaml"
    path.write_text(text, encoding="utf-8")
    return path


def test_defaults_hold_table_1_table_2_rates_and_limits(default_config: Config):
    """Table 1's plant; Table 2's encoder and camera variances in the filter and its
    accelerometer noise in the simulated sensor (the filter's accelerometer variance is ours,
    1 (m/s^2)^2, for what the model lacks: docs/estimator.md)."""
    p = default_config.plant
    assert (p.m1, p.m2, p.L, p.r, p.I, p.k, p.b) == (8.0, 2.55, 0.526, 0.377, 0.4367, 32199.0, 9.8863)
    e = default_config.estimator
    assert (e.camera_hz, e.camera_delay) == (30.0, 0.025)
    assert e.measurement_variances == (2.08e-12, 1.0, 2.03e-9)
    assert default_config.sensors.accel_noise ** 2 == pytest.approx(2.41e-3, rel=1e-4)
    assert (default_config.rates.control_hz, default_config.rates.pd_hz) == (1000.0, 10000.0)
    assert default_config.rates.pd_substeps == 10
    assert default_config.actuator.force_limit == 100.0
    assert default_config.trajectory.presets["55mm"].distance == 0.055


def test_config_objects_are_frozen(default_config: Config):
    with pytest.raises(dataclasses.FrozenInstanceError):
        default_config.plant.m1 = 1.0  # type: ignore[misc]


def test_user_file_overrides_one_key_and_keeps_the_rest(tmp_path, default_config):
    config = load_config(write(tmp_path, "plant:\n  m2: 2.95\n"))
    assert config.plant.m2 == 2.95
    assert config.plant.m1 == default_config.plant.m1
    assert config.design == default_config.design


def test_flags_override_the_file(tmp_path):
    config = load_config(
        write(tmp_path, "design:\n  r: 0.5\n  eps: 2\n"), [("command line (--r)", {"design": {"r": 0.02}})]
    )
    assert config.design.r == 0.02 and config.design.eps == 2.0


def test_q_accepts_a_full_symmetric_matrix(tmp_path):
    config = load_config(write(tmp_path, "design:\n  q: [[1, 0.5, 0], [0.5, 1, 0], [0, 0, 0]]\n"))
    assert np.allclose(config.design.q_matrix, [[1, 0.5, 0], [0.5, 1, 0], [0, 0, 0]])


def test_a_new_trajectory_preset_can_be_added(tmp_path):
    config = load_config(write(tmp_path, "trajectory:\n  presets:\n    short:\n      distance: 0.01\n      vmax: 0.1\n"))
    assert config.trajectory.presets["short"].vmax == 0.1
    assert config.trajectory.presets["short"].jmax is None
    assert "55mm" in config.trajectory.presets


def test_empty_file_means_all_defaults(tmp_path, default_config):
    assert load_config(write(tmp_path, "# nothing\n")) == default_config


BAD_FILES = [
    # (what, YAML text, key path in the message, phrase in the message)
    ("yaml syntax", "plant: [1, 2\n", "", "invalid YAML: line"),
    ("top level not a mapping", "- 1\n- 2\n", "", "expected a mapping of sections"),
    ("unknown top-level key", "plnat:\n  m1: 8\n", "plnat", "did you mean 'plant'"),
    ("unknown nested key", "plant:\n  m_1: 8\n", "plant.m_1", "did you mean 'm1'"),
    ("string for a number", "plant:\n  m1: heavy\n", "plant.m1", "expected a number > 0 and <= 10000 [kg]"),
    ("bool for a number", "plant:\n  k: true\n", "plant.k", "expected a number > 0"),
    ("negative mass", "plant:\n  m2: -2.55\n", "plant.m2", "expected a number > 0 [kg]"),
    ("not finite", "actuator:\n  force_limit: .inf\n", "actuator.force_limit", "finite"),
    ("NaN", "design:\n  r: .nan\n", "design.r", "finite"),
    ("zero input weight", "design:\n  r: 0\n", "design.r", "expected a number > 0"),
    ("non-PSD Q", "design:\n  q: [[1, 2, 0], [2, 1, 0], [0, 0, 1]]\n", "design.q", "smallest eigenvalue"),
    ("negative Q diagonal", "design:\n  q: [0, -1, 0]\n", "design.q", "positive semi-definite"),
    ("asymmetric Q", "design:\n  q: [[1, 1, 0], [0, 1, 0], [0, 0, 1]]\n", "design.q", "not symmetric"),
    ("all-zero Q", "design:\n  q: [0, 0, 0]\n", "design.q", "all zero"),
    ("wrong Q order", "design:\n  q: [0, 100]\n", "design.q", "a list of 3"),
    ("unknown method", "design:\n  method: tustin\n", "design.method", "one of foh, zoh"),
    ("pd rate not a multiple", "rates:\n  pd_hz: 2500\n", "rates.pd_hz", "whole multiple of control_hz"),
    ("section given as a scalar", "plant: 5\n", "plant", "expected a mapping (section)"),
    ("duplicate key", "plant:\n  m1: 8\n  m1: 9\n", "", "duplicate key 'm1'"),
    ("unstable sliding pole", "design:\n  surface: poles\n  sliding_poles: [1.2, 0.5, 0.5]\n", "design.sliding_poles", "|z| >= 1"),
    ("poles without sliding_poles", "design:\n  surface: poles\n", "design.sliding_poles", "expected 3 poles"),
    ("unpaired complex pole", "design:\n  sliding_poles: [[0.5, 0.1], 0.5, 0.4]\n", "design.sliding_poles", "conjugate pairs"),
    ("float cycles", "trajectory:\n  cycles: 2.5\n", "trajectory.cycles", "a whole number >= 1"),
    ("wrong-length variances", "estimator:\n  measurement_variances: [1e-12, 1e-3]\n", "estimator.measurement_variances", "a list of 3"),
    ("preset without distance", "trajectory:\n  presets:\n    x:\n      vmax: 1\n", "trajectory.presets.x.distance", "missing required key"),
    # physical and work bounds: the bound crossed is named
    ("huge base mass", "plant:\n  m1: 1.0e300\n", "plant.m1", "expected a number <= 10000 [kg], got 1e+300"),
    ("huge beam", "plant:\n  L: 1.0e300\n", "plant.L", "expected a number <= 10 [m]"),
    ("centre of mass beyond the tip", "plant:\n  r: 0.6\n", "plant.r", "expected r <= L (0.526 m)"),
    ("control rate beyond uint16", "rates:\n  control_hz: 100000\n", "rates.control_hz", "<= 65535 [Hz]"),
    ("weight beyond 1e12", "design:\n  q: [0, 1.0e300, 0]\n", "design.q", "elements at most 1e+12"),
    ("too many cycles", "trajectory:\n  cycles: 1000000\n", "trajectory.cycles", "a whole number <= 10000"),
    ("a dwell of a day", "trajectory:\n  dwell: 1.0e5\n", "trajectory.dwell", "expected a number <= 600 [s]"),
    ("a preset of 10 km", "trajectory:\n  presets:\n    far:\n      distance: 1.0e4\n",
     "trajectory.presets.far.distance", "<= 1 [m]"),
    ("an hour of settling", "runtime:\n  settle: 3600\n", "runtime.settle", "<= 60 [s]"),
    ("NUL in the device path", 'runtime:\n  device: "/dev/tty\\0S0"\n', "runtime.device", "without NUL"),
    ("device path beyond PATH_MAX", f"runtime:\n  device: /{('é' * 100 + '/') * 21}tty\n", "runtime.device",
     "at most 4095 bytes"),
    ("device path component beyond NAME_MAX", f"runtime:\n  device: /dev/{'d' * 256}\n", "runtime.device",
     "255 per component"),
]


@pytest.mark.parametrize("what,text,path,phrase", BAD_FILES, ids=[case[0] for case in BAD_FILES])
def test_bad_config_file_is_refused_naming_file_path_and_expectation(tmp_path, what, text, path, phrase):
    file = write(tmp_path, text)
    with pytest.raises(ConfigError) as info:
        load_config(file)
    error = info.value
    assert isinstance(error, RasidctlError) and isinstance(error, ValueError)
    assert error.source == str(file)
    assert error.path == path
    assert phrase in str(error)
    assert "\n" not in str(error)


def test_missing_file_is_refused(tmp_path):
    with pytest.raises(ConfigError, match="no such file"):
        load_config(tmp_path / "absent.yaml")


def test_directory_instead_of_file_is_refused(tmp_path):
    with pytest.raises(ConfigError, match="is a directory"):
        load_config(tmp_path)


def test_binary_file_is_refused(tmp_path):
    path = tmp_path / "blob.yaml"
    path.write_bytes(b"\xff\xfe\x00garbage")
    with pytest.raises(ConfigError, match="not UTF-8"):
        load_config(path)


def test_error_in_a_flag_names_the_flag():
    with pytest.raises(ConfigError) as info:
        load_config(overrides=[("command line (--q)", {"design": {"q": [0, -5, 0]}})])
    assert str(info.value).startswith("command line (--q): design.q: ")


def test_yaml_tags_that_build_objects_are_refused():
    with pytest.raises(ConfigError, match="invalid YAML"):
        parse_yaml("plant: !!python/object:os.system {}\n", "evil.yaml")


def _alias_bomb(levels: int) -> str:
    """'Billion laughs': level k is a list of nine aliases of level k - 1."""
    parts = ['&a ["lol","lol","lol","lol","lol","lol","lol","lol","lol"]']
    names = "abcdefghijklmnop"
    for prev, cur in zip(names[: levels - 1], names[1:levels]):
        parts.append(f"&{cur} [" + ",".join([f"*{prev}"] * 9) + "]")
    return "plant:\n  m1: [" + ", ".join(parts) + "]\n"


HOSTILE_DOCUMENTS = [
    # (what, YAML text, phrase in the one-line message)
    ("complex key", "? [1, 2]\n: 3\n", "a key must be a name or a number, not a list"),
    ("mapping as key", "? {a: 1}\n: 3\n", "not a mapping"),
    ("nested 5000 deep", "plant:\n  m1: " + "[" * 5000 + "]" * 5000 + "\n", "nested deeper than 20 levels"),
    ("5000-digit integer", "plant:\n  m1: " + "9" * 5000 + "\n", "longer than 4096 characters"),
    ("100-digit integer", "plant:\n  m1: " + "9" * 100 + "\n", "a number longer than 64 characters"),
    ("alias bomb", _alias_bomb(9), "more than 20000 values (each alias counted expanded)"),
    ("recursive alias", "plant: &p\n  m1: *p\n", "a recursive alias"),
    ("too many aliases", "a: &a 1\nb: [" + ", ".join(["*a"] * 101) + "]\n", "more than 100 aliases"),
    ("unprintable key", 'plant:\n  "m\\n1": 8\n', "a key must be printable"),
    ("key of 200 characters", "plant:\n  " + "m" * 200 + ": 8\n", "at most 100 characters"),
    ("NUL in the text", "plant:\n  m1: 8\x00\n", "character #x0000"),
    ("undefined alias of 10 kB", "plant: *" + "x" * 10_000 + "\n", "undefined alias"),
]


@pytest.mark.parametrize("what,text,phrase", HOSTILE_DOCUMENTS, ids=[case[0] for case in HOSTILE_DOCUMENTS])
def test_hostile_yaml_is_refused_in_one_short_line(what, text, phrase):
    with pytest.raises(ConfigError) as info:
        parse_yaml(text, "hostile.yaml")
    message = str(info.value)
    assert message.startswith("hostile.yaml: invalid YAML: ")
    assert phrase in message
    assert "\n" not in message and len(message) < 300


def test_a_bad_value_is_quoted_in_at_most_about_80_characters(tmp_path):
    # the alias bomb under the node bound still stands for 9**4 strings; the
    # message quotes a few of them, not all (repr() would render megabytes)
    with pytest.raises(ConfigError) as info:
        load_config(write(tmp_path, _alias_bomb(4)))
    got = str(info.value).split(", got ", 1)[1]
    assert got.startswith("[['lol'") and len(got) <= 80


def test_an_anchor_shared_by_presets_is_accepted(tmp_path):
    config = load_config(write(tmp_path, "trajectory:\n  presets:\n    a: &move {distance: 0.02, vmax: 0.2}\n"
                                         "    b: *move\n"))
    assert config.trajectory.presets["a"] == config.trajectory.presets["b"]


@pytest.mark.parametrize("special", ["/dev/zero", "/dev/null", "fifo", "directory"])
def test_a_file_that_is_not_regular_is_refused_without_reading_it(tmp_path, special):
    import os

    if special == "fifo":
        path = tmp_path / "config.yaml"
        os.mkfifo(path)  # nobody writes it: a blocking open or read would hang
    elif special == "directory":
        path = tmp_path
    else:
        path = special
    with pytest.raises(ConfigError, match=r"is a (FIFO \(named pipe\)|character device|directory), expected a YAML file"):
        load_config(path)


def test_a_file_larger_than_the_cap_is_refused(tmp_path):
    from yamlconf import MAX_CONFIG_BYTES

    path = write(tmp_path, "# padding\n" * (MAX_CONFIG_BYTES // 10 + 1))
    with pytest.raises(ConfigError, match=f"larger than {MAX_CONFIG_BYTES} bytes"):
        load_config(path)


def test_reading_reads_at_most_cap_plus_one_bytes_of_a_growing_file(tmp_path):
    # /proc files report st_size 0 but are regular: the read itself is bounded
    from rasidctl.errors import FileRefused
    from rasidctl.files.reading import read_text

    path = write(tmp_path, "x" * 1000)
    assert read_text(path, 1000) == "x" * 1000
    with pytest.raises(FileRefused, match="larger than 999 bytes"):
        read_text(path, 999)


def test_the_estimator_history_must_hold_the_largest_bridged_tick_gap(tmp_path):
    from rasidctl.config import load_config
    from rasidctl.errors import ConfigError

    path = tmp_path / "short.yaml"
    path.write_text("estimator:\n  window: 10\n")
    with pytest.raises(ConfigError, match=r"estimator.window: expected at least runtime.max_sensor_gap \+ 3 = 23"):
        load_config(path)


def test_a_laws_tuned_parameters_apply_only_to_that_law_below_the_file_and_the_flags(tmp_path):
    from rasidctl.config import load_config

    path = tmp_path / "tuned.yaml"
    path.write_text("tuned:\n  lqr:\n    control:\n      lqr_r: 2.0e-4\n      lqr_q: [0, 1.0e7, 1, 0]\n"
                    "control:\n  lqr_q: [0, 2.0e8, 1, 0]\n")
    lqr = load_config(path, law="lqr")
    assert lqr.control.lqr_r == 2e-4  # from tuned.lqr
    assert lqr.control.lqr_q == (0.0, 2e8, 1.0, 0.0)  # the file's own key wins over its tuned section
    assert load_config(path, law="vsc").control.lqr_r == load_config().control.lqr_r  # not vsc's section
    flagged = load_config(path, [("command line (--x)", {"control": {"lqr_r": 3e-4}})], law="lqr")
    assert flagged.control.lqr_r == 3e-4


def test_a_tuned_section_that_is_not_a_mapping_of_laws_is_refused_naming_it(tmp_path):
    from rasidctl.config import load_config
    from rasidctl.errors import ConfigError

    path = tmp_path / "bad.yaml"
    path.write_text("tuned:\n  lqr: 3\n")
    with pytest.raises(ConfigError, match="tuned.lqr: expected a mapping of sections"):
        load_config(path, law="lqr")
    path.write_text("tuned:\n  lqr:\n    control:\n      lqr_r: -1\n")
    with pytest.raises(ConfigError, match=r"bad.yaml \(tuned.lqr\): control.lqr_r"):
        load_config(path, law="lqr")


def test_the_papers_law_runs_on_the_papers_filter_and_every_other_law_on_the_disturbance_state():
    """``tuned.vsc-paper`` in the defaults: Table 2's variances, four states."""
    paper = load_config(law="vsc-paper").estimator
    assert paper.disturbance_noise == 0.0 and paper.measurement_variances == (2.08e-12, 2.41e-3, 2.03e-9)
    for law in ("vsc", "lqr", "pd", "ff", "shaper-zv", "pd-paper"):
        ours = load_config(law=law).estimator
        assert ours.disturbance_noise == 100.0 and ours.measurement_variances == (2.08e-12, 1.0, 2.03e-9)
