"""The daemon's per-tick loop in-process: scheduled setpoints, bridging, trips."""

from __future__ import annotations

import pytest
from firmware_protocol import DriveState, Frame, HelloAck, Sensor, SensorFlag, Setpoint

from rasidctl import exitcodes
from rasidctl.estimator import build_estimator
from rasidctl.laws import build_law
from rasidctl.runtime.loop import ControlLoop, Phase
from rasidctl.runtime.units import DeviceUnits
from rasidctl.trajectory import resolve

ACK = HelloAck(
    version_major=1, version_minor=0, accepted=1, session=7, device_serial=1, device_name="TEST",
    tick_rate_hz=1000, pd_rate_hz=10000, encoder_nm_per_count=1000, accel_ng_per_lsb=122070,
    accel_range_mg=4000, watchdog_ticks=5, force_limit_mn=100000, kp_n_per_m=150000.0,
    kd_ns_per_m=1200.0, travel_min_counts=-50000, travel_max_counts=150000, camera_rate_mhz=30000,
    camera_delay_us=25000,
)


class FakeLink:
    def __init__(self):
        self.sent = []

    def send(self, message):
        self.sent.append(message)
        return True

    def stats(self):
        return {}


def sensor(tick, counts=0, state=DriveState.ENABLED):
    return Sensor(tick=tick, encoder_counts=counts, accel_raw=0, state=state, flags=SensorFlag.SETPOINT_VALID,
                  fault_flags=0, sp_applied_tick=0, sp_for_tick=0, force_mn=0, force_mean_mn=0)


@pytest.fixture
def loop(default_config):
    trajectory = resolve("55mm", default_config, cycles=1)
    law = build_law(default_config, "vsc", trajectory)
    control = ControlLoop(default_config, law, build_estimator(default_config), DeviceUnits.from_hello_ack(ACK),
                          FakeLink())
    control.start(sensor(1000))
    return control


def feed(control, *messages):
    control.on_frames([Frame(seq=i, message=m) for i, m in enumerate(messages)], 0.0)


def test_every_sample_is_answered_with_a_scheduled_setpoint_and_a_bridge(loop, default_config):
    feed(loop, sensor(1000))
    lead, bridge = default_config.runtime.setpoint_lead, default_config.runtime.bridge_ticks
    setpoints = [m for m in loop.link.sent if isinstance(m, Setpoint)]
    assert [s.apply_tick for s in setpoints] == [1000 + lead, 1000 + lead + bridge]
    assert all(s.for_tick == 1000 for s in setpoints)


def test_the_bridge_carries_the_planned_setpoint_of_its_tick(loop):
    for tick in range(1000, 1400):
        feed(loop, sensor(tick))
    bridge = [m for m in loop.link.sent if isinstance(m, Setpoint)][-1]
    k = 399  # our tick of the last sample
    expected = loop._plan_setpoint(k + loop.delay + loop.bridge_ticks)
    assert bridge.position_counts == round(expected / 1e-6)


def test_only_the_newest_frames_of_a_burst_are_answered(loop):
    feed(loop, *[sensor(t) for t in range(1000, 1010)])
    answered = {m.for_tick for m in loop.link.sent if isinstance(m, Setpoint)}
    assert answered == set(range(1010 - (loop.delay - 3), 1010))
    assert loop.skipped_frames == 10 - len(answered)


def test_an_encoder_jump_trips_a_monitor_and_the_stop_sends_no_bridge(loop):
    for tick in range(1000, 1010):
        feed(loop, sensor(tick))
    # the encoder jumps 3 mm: the model disagrees (estimator monitor) and the
    # estimate leaves the reference (following-error monitor) — whichever first
    for tick in range(1010, 1200):
        feed(loop, sensor(tick, counts=3000))
        if loop.trip is not None:
            break
    assert loop.trip is not None and loop.trip.code in (exitcodes.FOLLOWING_ERROR, exitcodes.ESTIMATOR)
    assert loop.phase == Phase.STOPPING
    before = len(loop.link.sent)
    feed(loop, sensor(tick + 1, counts=3000))
    after = [m for m in loop.link.sent[before:] if isinstance(m, Setpoint)]
    assert len(after) == 1  # while stopping: the stop profile only, no bridge along the plan


def test_a_drive_fault_frame_ends_the_loop_without_commanding(loop):
    from firmware_protocol import Fault, FaultCode, FaultFlag

    feed(loop, Fault(tick=1000, code=FaultCode.OVERCURRENT, fault_flags=FaultFlag.OVERCURRENT, detail="test"))
    assert loop.trip.code == exitcodes.DRIVE_FAULT and loop.phase == Phase.DONE


def test_a_scheduled_target_of_exactly_zero_is_used_not_the_bridge(loop):
    """Regression: a 0.0 m target is falsy; the predictor must still use it."""
    loop._targets[5] = 0.0
    loop._bridge[5] = 1e-3
    assert loop._target_at(5, 2e-3) == 0.0
    assert loop._target_at(6, 2e-3) == 2e-3  # none scheduled: the held target


def test_target_bookkeeping_stays_bounded_through_bursts(loop):
    for start in range(1000, 3000, 8):
        feed(loop, *[sensor(t) for t in range(start, start + 8)])
    assert len(loop._targets) < 20 and len(loop._bridge) < 20
