"""The whole planned motion is checked before ENABLE: travel with worst-case stops,
speed, acceleration, force and the wire's int32 range (rasidctl.method.motion_check)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from rasidctl.cli import main
from rasidctl.method.motion_check import MotionError, check_motion, model_reference
from rasidctl.method.reference import Reference
from rasidctl.method.stopping import plan_stop
from rasidctl.method.trajectory import resolve


def runtime(config, **changes):
    return dataclasses.replace(config, runtime=dataclasses.replace(config.runtime, **changes))


def reference(config, name="55mm", cycles=1):
    return model_reference(config, resolve(name, config, cycles=cycles))


def test_the_55mm_move_passes_and_its_envelope_contains_every_worst_case_stop(default_config):
    ref = reference(default_config)
    report = check_motion(default_config, ref)
    rt = default_config.runtime
    assert rt.travel[0] < report.low < 0.0 and 0.055 < report.high < rt.travel[1]
    assert report.peak_speed == pytest.approx(0.414, abs=0.01) and report.peak_force < 100.0
    # brute force: the tip stop planned from every 25th tick, as the daemon plans it
    # (rasidctl.runtime.controlled_stop), stays inside the envelope with the base's offset
    x1, x2, _, v2 = ref.state.T
    offset = np.max(np.abs(x1 - x2))
    for j in range(0, len(v2), 25):
        stop = plan_stop(x2[j], v2[j], ref.tip_accel[j], rt.stop_deceleration, rt.stop_jerk)
        lo, hi = stop.extent()
        assert report.low <= lo - offset and hi + offset <= report.high


def test_100mm_is_refused_at_the_first_tick_whose_stop_leaves_the_travel(default_config):
    with pytest.raises(MotionError) as info:
        check_motion(default_config, reference(default_config, "100mm"))
    text = str(info.value)
    assert "at tick 347 (0.347 s into the move)" in text and "travel limit +80 mm" in text
    assert "nothing was enabled" in text


def test_the_drives_own_travel_is_checked_from_where_the_base_is(default_config):
    ref = reference(default_config)
    check_motion(default_config, ref, start=0.0, drive_travel=(-0.05, 0.15))
    with pytest.raises(MotionError, match="beyond the drive's travel limit 150.00 mm"):
        check_motion(default_config, ref, start=0.1, drive_travel=(-0.05, 0.15))
    with pytest.raises(MotionError, match="beyond the drive's travel limit -50.00 mm"):
        check_motion(default_config, ref, start=-0.045, drive_travel=(-0.05, 0.15))


@pytest.mark.parametrize("changes, message", [
    ({"speed_limit": 0.3}, "exceeds runtime.speed_limit 0.3 m/s"),
    ({"accel_limit": 2.0}, "exceeds runtime.accel_limit 2 m/s^2"),
    ({"travel": (-0.002, 0.3)}, "travel limit -2 mm"),
    # a stop whose duration leaves the float range (found by the file fuzzer): named, not a crash
    ({"stop_deceleration": 5e-300}, "beyond the float range .*runtime.stop_deceleration, runtime.stop_jerk"),
    ({"drive_stop_jerk": 1e-300, "drive_stop_deceleration": 1e-300},
     "beyond the float range .*runtime.drive_stop_deceleration, runtime.drive_stop_jerk"),
])
def test_each_limit_is_named_when_the_plan_breaks_it(default_config, changes, message):
    with pytest.raises(MotionError, match=message.replace("^", r"\^")):
        check_motion(runtime(default_config, **changes), reference(default_config))


def test_a_move_needing_more_force_than_the_amplifier_has_is_refused(default_config):
    config = dataclasses.replace(default_config, actuator=dataclasses.replace(default_config.actuator,
                                                                              force_limit=40.0))
    with pytest.raises(MotionError, match="beyond the amplifier's 40 N"):
        check_motion(config, reference(default_config))


def test_a_reference_far_beyond_the_wire_or_not_finite_is_refused(default_config):
    config = runtime(default_config, travel=(-1e9, 1e9), speed_limit=1e9, accel_limit=1e12)
    config = dataclasses.replace(config, actuator=dataclasses.replace(config.actuator, force_limit=1e12))
    n = 10
    far = Reference(np.arange(n) / 1000, np.tile([1e6, 1e6, 0.0, 0.0], (n, 1)), np.zeros(n), "model")
    with pytest.raises(MotionError, match="int32"):
        check_motion(config, far)
    state = np.zeros((n, 4))
    state[3, 1] = np.nan
    with pytest.raises(MotionError, match="not finite"):
        check_motion(config, Reference(np.arange(n) / 1000, state, np.zeros(n), "model"))


def test_check_config_runs_the_same_check_as_run_with_the_same_flags(capsys):
    assert main(["check-config", "--trajectory", "100mm"]) == 2
    assert "at tick 347 (0.347 s into the move)" in capsys.readouterr().err
    assert main(["check-config", "--trajectory", "55mm", "--cycles", "1"]) == 0
    assert "with worst-case stops" in capsys.readouterr().out


def test_the_identified_friction_counts_in_the_force_the_move_needs(default_config):
    ref = reference(default_config)
    bare = check_motion(default_config, ref)
    drive = dataclasses.replace(default_config.drive, friction_coulomb=4.0, friction_viscous=15.0)
    report = check_motion(dataclasses.replace(default_config, drive=drive), ref)
    assert bare.peak_force < report.peak_force <= bare.peak_force + 4.0 + 15.0 * bare.peak_speed + 1e-9
    heavy = dataclasses.replace(drive, friction_coulomb=100.0 - bare.peak_force + 1.0, friction_viscous=0.0)
    with pytest.raises(MotionError, match=r"beyond the amplifier's 100 N \(actuator.force_limit\)"):
        check_motion(dataclasses.replace(default_config, drive=heavy), ref)
