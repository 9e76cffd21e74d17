"""Configuration and fault-spec validation: defaults, overrides, one-line errors."""

from __future__ import annotations

import math

import pytest

from sim_device.config import load_config, parse_true
from sim_device.errors import ConfigError, FaultSpecError
from sim_device.faults import parse_fault
from sim_device.plant import TABLE1


def test_defaults_are_paper_table1_and_the_binding_drive_constants():
    cfg = load_config()
    assert cfg.plant.params == TABLE1
    d = cfg.drive
    assert (d.tick_rate, d.pd_substeps, d.kp, d.kd, d.force_limit) == (1000, 10, 150000.0, 1200.0, 100.0)
    assert (d.encoder_resolution, d.watchdog_ticks) == (1e-6, 5)
    assert cfg.accelerometer.noise_std == pytest.approx(math.sqrt(2.41e-3), rel=1e-3)
    assert cfg.camera.noise_std == pytest.approx(math.sqrt(2.03e-9), rel=1e-3)
    assert (cfg.camera.rate, cfg.camera_delay_ticks, cfg.latency_ticks) == (30.0, 25, 2)
    assert cfg.clock.mode == "realtime" and cfg.faults == ()


def test_file_overrides_key_by_key(tmp_path):
    f = tmp_path / "c.yaml"
    f.write_text("plant:\n  m2: 2.95\nclock:\n  mode: lockstep\nfaults:\n"
                 "  - drop:type=SENSOR,rate=0.01\n  - {kind: stall, at: 1.5, ms: 200}\n")
    cfg = load_config(f)
    assert cfg.plant.params.m2 == 2.95 and cfg.plant.params.m1 == 8.0
    assert cfg.clock.mode == "lockstep"
    assert [s.kind for s in cfg.faults] == ["drop", "stall"]
    assert cfg.faults[1].at == 1.5 and cfg.faults[1].ms == 200


@pytest.mark.parametrize("text, expected", [
    ("plant:\n  m3: 1\n", "plant.m3: unknown key"),
    ("drive:\n  kp: -1\n", "drive.kp: expected a number >= 0 [N/m], got -1"),
    ("plant:\n  m1: -8\n", "plant.m1: expected a number > 0 [kg], got -8"),
    ("clock:\n  mode: fast\n", "clock.mode: expected one of realtime, lockstep"),
    ("bogus: 1\n", "bogus: unknown key"),
    ("camera:\n  delay: 0.0255\n", "camera.delay: must be a whole number of ticks"),
    ("faults:\n  - explode:at=1\n", "faults[0]: unknown fault kind 'explode'"),
    ("plant: [1, 2\n", "invalid YAML: line 2, column 1"),
    # read by yamlconf, as rasidctl reads its files: the same YAML in both programs
    ("plant:\n  m1: 8\n  m1: 9\n", "invalid YAML: line 3, column 3: duplicate key 'm1'"),
    ("? [1, 2]\n: 3\n", "a key must be a name or a number, not a list"),
    ("plant:\n  m1: " + "[" * 5000 + "]" * 5000 + "\n", "nested deeper than 20 levels"),
    ("plant:\n  m1: " + "9" * 5000 + "\n", "a value longer than 4096 characters"),
    ("plant:\n  m1: 1.0e300\n", "plant.m1: expected a number <= 10000 [kg], got 1e+300"),
    ("faults:\n  - " + "x" * 1000 + "\n", "faults[0]: expected a spec string or a mapping of values"),
])
def test_bad_file_is_refused_with_one_line_naming_the_key(tmp_path, text, expected):
    f = tmp_path / "bad.yaml"
    f.write_text(text)
    with pytest.raises(ConfigError) as info:
        load_config(f)
    msg = str(info.value)
    assert expected in msg and "\n" not in msg and str(f) in msg


def test_yaml_12_floats_are_numbers_now(tmp_path):
    # PyYAML's safe_load read 1.5e5 as the string '1.5e5' ("expected a number")
    f = tmp_path / "c.yaml"
    f.write_text("drive:\n  kp: 1.5e5\n")
    assert load_config(f).drive.kp == 150000.0


def _bomb(levels: int) -> str:
    parts = ['&a ["lol","lol","lol","lol","lol","lol","lol","lol","lol"]']
    for prev, cur in zip("abcdefghij"[: levels - 1], "abcdefghij"[1:levels]):
        parts.append(f"&{cur} [" + ",".join([f"*{prev}"] * 9) + "]")
    return "[" + ", ".join(parts) + "]"


@pytest.mark.parametrize("key", ["plant:\n  m1", "faults:\n  - kind: drop\n    rate", "seed"])
def test_an_alias_bomb_is_quoted_in_at_most_about_80_characters(tmp_path, key):
    # 8 levels were 6.4 s, 1 GB and a megabyte-long error line; 4 levels pass
    # the node bound and are still quoted briefly
    f = tmp_path / "bomb.yaml"
    for levels, phrase in ((8, "more than 20000 values"), (4, "[[")):
        f.write_text(f"{key}: {_bomb(levels)}\n")
        with pytest.raises(ConfigError) as info:
            load_config(f)
        msg = str(info.value)
        assert phrase in msg and "\n" not in msg and len(msg) < len(str(f)) + 200


@pytest.mark.parametrize("special", ["/dev/zero", "fifo"])
def test_a_special_file_is_refused_without_blocking(tmp_path, special):
    import os

    path = special
    if special == "fifo":
        path = tmp_path / "c.yaml"
        os.mkfifo(path)
    with pytest.raises(ConfigError, match="is a (FIFO|character device)"):
        load_config(path)


@pytest.mark.parametrize("items, expected", [
    (["mass=3"], "unknown parameter 'mass'"),
    (["m2=-1"], "expected a number > 0 [kg]"),
    (["m2=0"], "expected a number > 0 [kg]"),
    (["m2"], "expected name=value"),
    (["k=abc"], "is not a number"),
])
def test_bad_true_overrides_are_refused(items, expected):
    with pytest.raises(ConfigError) as info:
        parse_true(items)
    assert expected in str(info.value)


def test_true_overrides_replace_plant_parameters():
    cfg = load_config(true=["m2=2.95", "k=30000"])
    assert (cfg.plant.params.m2, cfg.plant.params.k) == (2.95, 30000.0)


@pytest.mark.parametrize("spec, expected", [
    ("corrupt:rate=0.001", dict(kind="corrupt", rate=0.001, dir="tx", type="ANY")),
    ("drop:type=SENSOR,rate=0.01", dict(kind="drop", type="SENSOR", rate=0.01)),
    ("drop:type=setpoint,rate=0.5,dir=rx", dict(type="SETPOINT", dir="rx")),
    ("duplicate:rate=0.01,from=0.5,until=1", dict(start=0.5, until=1.0)),
    ("delay:ms=5,rate=0.01", dict(kind="delay", ms=5.0)),
    ("stall:at=1.5,ms=200", dict(kind="stall", at=1.5, ms=200.0)),
    ("disconnect:at=2.0", dict(kind="disconnect", at=2.0)),
    ("fault:at=1.0,code=OVERCURRENT", dict(kind="fault", code=5)),
    ("nodetect:rate=0.2", dict(kind="nodetect", rate=0.2)),
    ("drop:rate=0.1,from=2,until=inf", dict(start=2.0, until=math.inf)),
    ("stall:at=1000000,ms=3600000", dict(at=1e6, ms=3.6e6)),
])
def test_fault_specs_parse(spec, expected):
    f = parse_fault(spec, "--fault")
    for k, v in expected.items():
        assert getattr(f, k) == v


@pytest.mark.parametrize("spec, expected", [
    ("explode", "unknown fault kind"),
    ("drop:rate=2", "out of range"),
    ("drop", "drop needs rate"),
    ("drop:rate=0.1,colour=red", "unknown key 'colour'"),
    ("drop:type=BOGUS,rate=0.1", "unknown message"),
    ("drop:type=SETPOINT,rate=0.1", "not sent in direction tx"),
    ("stall:at=1", "stall needs ms"),
    ("fault:at=1,code=MELTDOWN", "expected one of"),
    ("delay:ms=0,rate=0.1", "ms must be > 0"),
    ("drop:rate", "expected key=value"),
    # times become tick numbers: at / from must be finite and bounded, until may be inf
    ("stall:at=inf,ms=10", "at='inf' out of range [0, 1e+06]"),
    ("disconnect:at=1e400", "at='1e400' out of range"),
    ("fault:at=-1,code=COMMS", "out of range"),
    ("drop:rate=0.1,from=inf", "from='inf' out of range"),
    ("drop:rate=0.1,from=nan", "from='nan' out of range"),
    ("drop:rate=0.1,until=2e6", "until='2e6' out of range [0, 1e+06] or inf"),
    ("stall:at=1,ms=1e9", "ms='1e9' out of range [0, 3.6e+06]"),
    ("stall:at=1,ms=inf", "ms='inf' out of range"),
    ("drop:rate=inf", "rate='inf' out of range [0, 1]"),
])
def test_malformed_fault_specs_are_refused(spec, expected):
    with pytest.raises(FaultSpecError) as info:
        parse_fault(spec, f"--fault {spec}")
    assert expected in str(info.value) and str(info.value).startswith(f"--fault {spec}: ")


def test_a_mapping_fault_with_an_infinite_time_is_refused_not_crashing_later():
    with pytest.raises(FaultSpecError, match=r"at=inf out of range"):
        parse_fault({"kind": "stall", "at": math.inf, "ms": 10}, "f.yaml: faults[0]")
    with pytest.raises(FaultSpecError, match="is not a number"):
        parse_fault({"kind": "stall", "at": True, "ms": 10}, "f.yaml: faults[0]")


def test_error_messages_quote_at_most_80_characters_of_a_value():
    long = "9" * 5000
    with pytest.raises(FaultSpecError) as info:
        load_config(faults=[f"drop:rate={long}"])
    assert len(str(info.value)) < 260 and "..." in str(info.value)
    with pytest.raises(ConfigError) as info:
        load_config(true=[f"m2={long}x"])
    assert len(str(info.value)) < 260
