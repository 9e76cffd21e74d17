"""The drive without a pty: state machine, setpoint rules, watchdog, limits,
SENSOR semantics, camera schedule and framing (pure per-tick function)."""

from __future__ import annotations

import math

import pytest

from firmware_protocol import (REGISTRY, Camera, ClearFault, Disable, DriveState, Enable,
                               Estop, Fault, FaultCode, FaultFlag, Hello, Sensor, SensorFlag,
                               Setpoint, Status, decode_frame, encode_frame)
from firmware_protocol.golden_vectors import build_cases

from sim_device.config import load_config, with_changes
from sim_device.drive import Drive
from sim_device.link import FrameWriter
from sim_device.sensors import is_capture_tick

S = 0xC0FFEE


def make(**sections) -> Drive:
    cfg = load_config()
    if sections:
        cfg = with_changes(cfg, **sections)
    return Drive(cfg)


def as_msg(cls, values):
    """Message instance from (class, wire values) as the drive emits them."""
    return cls(*[v.decode() if isinstance(v, bytes) else v for v in values])


def tick(d: Drive) -> list:
    out = []
    d.tick(out)
    return out


def sensor(frames) -> Sensor:
    (cls, values), = [f for f in frames if f[0] is Sensor]
    return Sensor(*values)


def opened(**sections) -> Drive:
    d = make(**sections)
    assert d.receive(Hello(version_major=1, version_minor=0, session=S)).accepted == 1
    return d


def enabled(**sections) -> Drive:
    d = opened(**sections)
    d.receive(Enable(session=S))
    tick(d)
    assert d.state == DriveState.ENABLED
    return d


def test_nothing_is_sent_before_a_session_and_hello_ack_announces_the_constants():
    d = make()
    assert tick(d) == []
    ack = d.receive(Hello(version_major=1, version_minor=0, session=S))
    assert (ack.accepted, ack.session, ack.tick_rate_hz, ack.pd_rate_hz) == (1, S, 1000, 10000)
    assert (ack.encoder_nm_per_count, ack.accel_ng_per_lsb, ack.force_limit_mn) == (1000, 122070, 100000)
    assert (ack.kp_n_per_m, ack.kd_ns_per_m, ack.watchdog_ticks) == (150000.0, 1200.0, 5)
    assert (ack.camera_rate_mhz, ack.camera_delay_us) == (30000, 25000)
    assert [f[0] for f in tick(d)] == [Sensor]


def test_incompatible_major_is_refused_and_opens_no_session():
    d = make()
    assert d.receive(Hello(version_major=2, version_minor=0, session=S)).accepted == 0
    assert not d.session_open
    d.receive(Enable(session=S))
    assert d.state == DriveState.DISABLED and d.counts.rejected_commands == 1


def test_enable_needs_the_session_id_and_takes_the_encoder_position_as_target():
    d = opened(plant={"x1_0": 0.0123456})
    d.receive(Enable(session=S + 1))
    assert d.state == DriveState.DISABLED and d.counts.rejected_commands == 1
    d.receive(Enable(session=S))
    s = sensor(tick(d))
    assert s.state == DriveState.ENABLED and s.encoder_counts == 12346   # round to nearest
    assert s.force_mn == 0 and not s.flags & SensorFlag.SETPOINT_VALID
    assert (s.sp_applied_tick, s.sp_for_tick) == (0, 0)


def test_setpoint_is_applied_at_the_next_tick_and_reported_with_its_for_tick():
    d = enabled()
    for _ in range(3):
        tick(d)
    now = d.tick_no
    d.receive(Setpoint(for_tick=now - 3, position_counts=20))
    s = sensor(tick(d))
    assert (s.sp_applied_tick, s.sp_for_tick) == (now, now - 3)
    assert s.flags & SensorFlag.SETPOINT_VALID and not s.flags & SensorFlag.SETPOINT_MISSED
    # force_mn is F_1: kp (r_1 - x1q) + kd/T (r_1 - r_0 - 0), r_1 = 2 um
    assert s.force_mn == round((150000 * 2e-6 + 1200 / 1e-4 * 2e-6) * 1000)
    assert d.row.setpoint == pytest.approx(2e-6)   # truth setpoint = r_1


def test_setpoint_rules_future_late_duplicate():
    d = enabled()
    for _ in range(10):
        d.receive(Setpoint(for_tick=d.tick_no - 3, position_counts=0))
        tick(d)
    now = d.tick_no
    d.receive(Setpoint(for_tick=now + 1, position_counts=5))       # from the future
    assert d.counts.rejected_commands == 1
    d.receive(Setpoint(for_tick=now - 6, position_counts=5))       # older than watchdog_ticks
    assert d.counts.late_setpoints == 1
    d.receive(Setpoint(for_tick=now - 2, position_counts=5))
    d.receive(Setpoint(for_tick=now - 3, position_counts=7))       # out of order
    assert d.counts.late_setpoints == 2
    s = sensor(tick(d))
    assert s.sp_for_tick == now - 2
    d.receive(Setpoint(for_tick=now - 2, position_counts=9))       # duplicate
    assert d.counts.late_setpoints == 3


def test_force_is_clamped_and_flagged():
    d = enabled()
    d.receive(Setpoint(for_tick=d.tick_no - 1, position_counts=5000))
    s = sensor(tick(d))
    assert s.force_mn == 100000 and s.flags & SensorFlag.FORCE_SATURATED


def test_watchdog_trips_after_n_missed_ticks_stops_then_latches_fault():
    d = enabled()
    d.receive(Setpoint(for_tick=d.tick_no - 1, position_counts=0))  # arms the watchdog
    tick(d)
    frames = []
    for _ in range(5):
        frames += tick(d)
    faults = [as_msg(c, v) for c, v in frames if c is Fault]
    assert len(faults) == 1 and faults[0].code == FaultCode.WATCHDOG
    assert faults[0].detail == "no setpoint for 5 ticks"
    assert d.state == DriveState.STOPPING and d.fault_flags == FaultFlag.WATCHDOG
    for _ in range(200):
        tick(d)
    assert d.state == DriveState.FAULT and d.counts.watchdog_trips == 1
    d.receive(Enable(session=S))                      # ENABLE refused while FAULT
    assert d.state == DriveState.FAULT
    d.receive(ClearFault(session=S))
    assert d.state == DriveState.DISABLED and d.fault_flags == 0


def test_estop_latches_at_once_and_disable_stops_without_fault():
    d = enabled()
    d.receive(Disable())
    tick(d)
    assert d.state == DriveState.STOPPING
    for _ in range(100):
        tick(d)
    assert d.state == DriveState.DISABLED and d.fault_flags == 0
    d.receive(Estop())
    frames = tick(d)
    assert d.state == DriveState.FAULT and [c for c, _ in frames][:2] == [Fault, Sensor]


def test_travel_limit_latches_limit_and_clear_waits_until_inside():
    d = opened(plant={"x1_0": 0.0}, drive={"travel_max": 0.001})
    d.plant.set_state(0.0015, 0.0, 0.0, 0.0)     # pushed past the limit by hand
    frames = tick(d)
    f = [as_msg(c, v) for c, v in frames if c is Fault][0]
    assert f.code == FaultCode.LIMIT and f.detail == "encoder 1500 > max 1000"
    assert d.state == DriveState.FAULT
    d.receive(ClearFault(session=S))
    assert d.state == DriveState.FAULT            # cause persists
    d.plant.set_state(0.0005, 0.0, 0.0, 0.0)
    tick(d)
    d.receive(ClearFault(session=S))
    assert d.state == DriveState.DISABLED


def test_camera_capture_rule_and_delay():
    caps = [k for k in range(0, 210) if is_capture_tick(k, 30000, 1000)]
    assert caps == [0, 34, 67, 100, 134, 167, 200]
    assert all(k == math.ceil(i * 1000 / 30) for i, k in enumerate(caps))
    d = opened()
    cams = []
    for _ in range(120):
        cams += [Camera(*v) for c, v in tick(d) if c is Camera]
    assert [(c.capture_tick, c.frame_index, c.quality) for c in cams] == [
        (0, 0, 255), (34, 1, 255), (67, 2, 255)]


def test_status_every_100_ticks_carries_drive_counters():
    d = opened()
    statuses = []
    for _ in range(201):
        statuses += [Status(*v) for c, v in tick(d) if c is Status]
    assert [s.tick for s in statuses] == [0, 100, 200]


def test_frame_writer_is_byte_identical_to_firmware_protocol_encode_frame():
    for _case, seq, msg in build_cases():
        if msg.DIRECTION == 1:
            w = FrameWriter(seq)
            assert w.encode(type(msg), msg.wire_values()) == encode_frame(msg, seq)
    d = opened()
    w = FrameWriter(7)
    for cls, values in tick(d):
        frame = w.encode(cls, values)
        assert decode_frame(frame).message == as_msg(cls, values)
    assert len(REGISTRY) == 12


def test_watchdog_gives_a_grace_before_the_first_setpoint():
    d = enabled()  # one tick already ran without a setpoint
    for _ in range(d.watchdog.grace - 2):
        tick(d)
    assert d.state == DriveState.ENABLED  # the host's round trip is not a fault
    frames = tick(d)
    assert any(c is Fault for c, _ in frames)


def test_a_scheduled_setpoint_acts_exactly_at_its_apply_tick():
    d = enabled()
    target = d.tick_no + 3
    d.receive(Setpoint(for_tick=d.tick_no - 1, position_counts=40, apply_tick=target))
    applied = []
    for _ in range(5):
        k = d.tick_no
        s = sensor(tick(d))
        applied.append((k, s.sp_applied_tick, s.sp_for_tick))
    assert [a for k, a, f in applied if a] == [target, target]  # first used at target, then held
    assert applied[2][1] == 0 and applied[3][1] == target


def test_a_scheduled_setpoint_for_a_past_tick_is_discarded_as_late():
    d = enabled()
    tick(d)
    before = d.counts.late_setpoints
    d.receive(Setpoint(for_tick=d.tick_no - 2, position_counts=40, apply_tick=d.tick_no - 1))
    assert d.counts.late_setpoints == before + 1
    d.receive(Setpoint(for_tick=d.tick_no - 2, position_counts=40, apply_tick=d.tick_no + 40))
    assert d.counts.rejected_commands >= 1  # too far ahead


def test_sensor_reports_the_mean_force_of_the_last_interval():
    d = enabled()
    d.receive(Setpoint(for_tick=d.tick_no - 1, position_counts=50))
    tick(d)  # the interval with the new target: sub-step forces vary
    s = sensor(tick(d))
    assert s.force_mean_mn != 0
    assert s.force_mean_mn != s.force_mn  # the derivative kick of sub-step 1 is not the mean


def test_a_later_setpoint_for_the_same_apply_tick_replaces_the_provisional_one():
    d = enabled()
    target = d.tick_no + 4
    d.receive(Setpoint(for_tick=d.tick_no - 1, position_counts=10, apply_tick=target))   # provisional
    tick(d)
    closed_for = d.tick_no - 1
    d.receive(Setpoint(for_tick=closed_for, position_counts=25, apply_tick=target))   # closed loop
    while d.tick_no < target:
        tick(d)
    s = sensor(tick(d))
    assert s.sp_applied_tick == target and s.sp_for_tick == closed_for
    assert d.servo.r_end == pytest.approx(25e-6)
