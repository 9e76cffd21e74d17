"""The daemon's per-tick loop in-process: scheduled setpoints, bridging, trips."""

from __future__ import annotations

import pytest
from drive_doubles import ACK, FakeLink
from firmware_protocol import DriveState, Frame, Sensor, SensorFlag, Setpoint

from rasidctl.errors import ExitCode
from rasidctl.estimator import build_estimator
from rasidctl.method.laws import build_law
from rasidctl.runtime.loop import ControlLoop, Phase
from rasidctl.runtime.units import DeviceUnits
from rasidctl.method.trajectory import resolve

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
    expected = loop.pipeline.planned_setpoint(k + loop.delay + loop.pipeline.bridge_ticks, loop.x0)
    assert bridge.position_counts == round(expected / 1e-6)


def test_only_the_newest_frames_of_a_burst_are_answered(loop):
    feed(loop, *[sensor(t) for t in range(1000, 1010)])
    answered = {m.for_tick for m in loop.link.sent if isinstance(m, Setpoint)}
    assert answered == set(range(1010 - (loop.delay - 3), 1010))
    assert loop.counters.skipped_frames == 10 - len(answered)


def test_each_column_of_the_recorded_row_holds_what_its_name_says(default_config):
    """The row is built positionally (the tick's cost): each field checked against what it names."""
    from rasidctl.runtime.phases import PHASE_CODE

    rows = []
    control = ControlLoop(default_config, build_law(default_config, "vsc", resolve("55mm", default_config, cycles=1)),
                          build_estimator(default_config), DeviceUnits.from_hello_ack(ACK), FakeLink(), rows.append)
    control.start(sensor(1000))
    for tick in range(1000, 1030):
        frame = Sensor(tick=tick, encoder_counts=7 + tick % 3, accel_raw=11 + tick % 5, state=DriveState.ENABLED,
                       flags=SensorFlag.SETPOINT_VALID, fault_flags=0, sp_applied_tick=0, sp_for_tick=0,
                       force_mn=1000 + tick, force_mean_mn=2000 + tick)
        feed(control, frame)
        row, k = rows[-1], tick - 1000
        assert (row.tick, row.t, row.delay_ticks, row.cmd_tick) == (tick, k / 1000, control.delay, tick + control.delay)
        metres_per_count = DeviceUnits.from_hello_ack(ACK).metres_per_count
        assert (row.encoder, row.accel_raw, row.sensor_flags) == ((7 + tick % 3) * metres_per_count, 11 + tick % 5,
                                                                  int(SensorFlag.SETPOINT_VALID))
        assert (row.force, row.force_mean) == ((1000 + tick) * 1e-3, (2000 + tick) * 1e-3)
        assert row.phase == PHASE_CODE[Phase.SETTLE] and row.scored == 0
        assert (row.x1, row.x2, row.v1, row.v2) == tuple(control.estimator.state)
        setpoint = [m for m in control.link.sent if isinstance(m, Setpoint)][-2]  # the scheduled one
        assert setpoint.apply_tick == row.cmd_tick and round(row.cmd_setpoint / 1e-6) == setpoint.position_counts
        assert row.nis_encoder == control.estimator.last_nis["encoder"]


def _loop_with(config, **runtime):
    import dataclasses

    config = dataclasses.replace(config, runtime=dataclasses.replace(config.runtime, **runtime))
    control = ControlLoop(config, build_law(config, "vsc", resolve("55mm", config, cycles=1)),
                          build_estimator(config), DeviceUnits.from_hello_ack(ACK), FakeLink())
    control.start(sensor(1000))
    return control


def test_a_following_error_starts_the_controlled_stop_which_sends_no_bridge(default_config):
    loop = _loop_with(default_config, outlier_limit=1.0)  # the following-error monitor, not the estimator's
    for tick in range(1000, 1010):
        feed(loop, sensor(tick))
    # the base drifts away at a plausible 50 mm/s while the host holds it
    for tick in range(1010, 1400):
        feed(loop, sensor(tick, counts=50 * (tick - 1009)))
        if loop.trip is not None:
            break
    assert loop.trip.code == ExitCode.FOLLOWING_ERROR
    assert loop.intake.guard.counts["encoder"]["rejected"] == 0  # plausible values: none rejected
    assert loop.phase == Phase.STOPPING
    before = len(loop.link.sent)
    feed(loop, sensor(tick + 1, counts=50 * (tick - 1008)))
    after = [m for m in loop.link.sent[before:] if isinstance(m, Setpoint)]
    assert len(after) == 1  # while stopping: the stop profile only, no bridge along the plan
    assert loop.stop is not None and after[0].apply_tick == tick + 1 + loop.delay


def _paper_filter_loop(config):
    """A loop on the paper's 4-state filter (no disturbance state)."""
    import dataclasses

    estimator = dataclasses.replace(config.estimator, disturbance_noise=0.0)
    config = dataclasses.replace(config, estimator=estimator)
    control = ControlLoop(config, build_law(config, "vsc", resolve("55mm", config, cycles=1)),
                          build_estimator(config), DeviceUnits.from_hello_ack(ACK), FakeLink())
    assert control.estimator.n == 4
    control.start(sensor(1000))
    return control


def _push_the_base_unreported(control):
    for tick in range(1000, 1010):
        feed(control, sensor(tick))
    for tick in range(1010, 1400):  # the encoder moves, the reported force says nothing could move it
        feed(control, sensor(tick, counts=50 * (tick - 1009)))
        if control.trip is not None:
            break


def test_an_estimator_trip_commands_nothing_more_the_drive_stops_itself(default_config):
    loop = _paper_filter_loop(default_config)
    _push_the_base_unreported(loop)  # without a disturbance state, nothing in the model explains it
    assert loop.trip.code == ExitCode.ESTIMATOR and "outliers" in loop.trip.detail
    assert loop.phase == Phase.DONE and loop.stop is None


def test_an_unreported_push_is_a_disturbance_force_and_trips_the_following_error_monitor(loop):
    """With the disturbance state the filter explains the same push as a force on the base
    (the encoder is not locked out as an outlier); the tip leaves its band, and a controlled
    stop follows."""
    assert loop.estimator.n == 5
    _push_the_base_unreported(loop)
    assert loop.trip.code == ExitCode.FOLLOWING_ERROR
    assert abs(loop.estimator.disturbance) > 1.0  # newtons the drive did not report
    assert loop.phase == Phase.STOPPING


def test_an_encoder_jump_beyond_the_speed_bound_is_rejected_and_counted_not_fused(loop):
    for tick in range(1000, 1010):
        feed(loop, sensor(tick))
    feed(loop, sensor(1010, counts=20000))  # 20 mm in one tick: 20 m/s, no stage moves that fast
    assert loop.intake.guard.counts["encoder"]["rejected"] == 1
    assert loop.trip is None
    assert loop.estimator.state[0] == pytest.approx(0.0, abs=1e-5)  # not pulled to 20 mm
    feed(loop, sensor(1011))  # back where it was: accepted again
    assert loop.intake.guard.counts["encoder"]["rejected"] == 1


def test_a_stuck_implausible_encoder_trips_26_naming_the_encoder(loop):
    for tick in range(1000, 1010):
        feed(loop, sensor(tick))
    for tick in range(1010, 1100):
        feed(loop, sensor(tick, counts=0x7FFFFFFF))
        if loop.trip is not None:
            break
    assert loop.trip.code == ExitCode.ESTIMATOR and "encoder failed" in loop.trip.detail
    assert "2147483647" in loop.trip.detail
    assert loop.phase == Phase.DONE  # the drive stops itself (DISABLE), nothing more commanded
    assert tick - 1010 == int(0.2 * 100)  # the 21st bad reading of the window trips


def test_one_absurd_force_reading_is_replaced_by_the_last_good_one(loop):
    for tick in range(1000, 1010):
        feed(loop, sensor(tick))
    before = loop.estimator.state
    bad = Sensor(tick=1010, encoder_counts=0, accel_raw=0, state=DriveState.ENABLED, flags=SensorFlag.SETPOINT_VALID,
                 fault_flags=0, sp_applied_tick=0, sp_for_tick=0, force_mn=0, force_mean_mn=-(1 << 31))
    feed(loop, bad)
    assert loop.intake.guard.counts["force"]["rejected"] == 1 and loop.trip is None
    assert abs(loop.estimator.state[0] - before[0]) < 1e-6  # no -2.1 MN kick in the model


def test_an_accelerometer_at_full_scale_is_clipped_and_one_beyond_is_rejected(loop):
    for tick, raw in ((1000, 32767), (1001, -32767), (1002, -(1 << 31)), (1003, 100)):
        feed(loop, Sensor(tick=tick, encoder_counts=0, accel_raw=raw, state=DriveState.ENABLED,
                          flags=SensorFlag.SETPOINT_VALID, fault_flags=0, sp_applied_tick=0, sp_for_tick=0,
                          force_mn=0, force_mean_mn=0))
    assert loop.intake.guard.counts["accelerometer"] == {"clipped": 2, "rejected": 1}


@pytest.mark.parametrize("state, flags, named", [
    (DriveState.FAULT, 0x10, "OVERCURRENT"),
    (DriveState.DISABLED, 0, "DISABLED"),
    (DriveState.STOPPING, 0, "STOPPING"),
    (9, 0, "DriveState(9)"),
    (DriveState.ENABLED, 0x01, "WATCHDOG"),
])
def test_a_sensor_frame_with_the_drive_not_enabled_trips_21_at_once_naming_it(loop, state, flags, named):
    feed(loop, sensor(1000))
    sent = len(loop.link.sent)
    feed(loop, Sensor(tick=1001, encoder_counts=0, accel_raw=0, state=state, flags=SensorFlag.SETPOINT_VALID,
                      fault_flags=flags, sp_applied_tick=0, sp_for_tick=0, force_mn=0, force_mean_mn=0))
    assert loop.trip.code == ExitCode.DRIVE_FAULT and named in loop.trip.detail
    assert loop.phase == Phase.DONE and len(loop.link.sent) == sent  # not answered


@pytest.mark.parametrize("jump", [22, 63, 2_000_000, 2_000_000_000, -21, -1000])
def test_a_tick_jump_or_run_backwards_trips_29_without_filling_the_gap(loop, jump):
    feed(loop, sensor(1000))
    feed(loop, sensor((1000 + jump) & 0xFFFFFFFF))
    assert loop.trip.code == ExitCode.SENSOR_GAP and loop.phase == Phase.DONE
    assert loop.estimator.stats["missing_ticks"] == 0  # nothing was predicted through


def test_a_gap_within_max_sensor_gap_is_predicted_through_and_counted(loop):
    feed(loop, sensor(1000))
    feed(loop, sensor(1021))  # 20 ticks missing = runtime.max_sensor_gap
    assert loop.trip is None and loop.intake.counts.missed_ticks == 20


def test_a_repeated_or_older_sensor_frame_is_counted_not_fused_or_answered(loop):
    feed(loop, sensor(1000))
    feed(loop, sensor(1001))
    sent = len(loop.link.sent)
    feed(loop, sensor(1001))
    feed(loop, sensor(1000))
    assert loop.intake.counts.stale_sensors == 2 and loop.trip is None and len(loop.link.sent) == sent
    feed(loop, sensor(1002))
    assert loop.ticks == 3


def test_sensor_frames_that_never_advance_trip_29(loop):
    feed(loop, sensor(1000))
    for _ in range(25):
        feed(loop, sensor(1000))
    assert loop.trip.code == ExitCode.SENSOR_GAP and "did not advance" in loop.trip.detail


def test_a_status_counting_a_fault_without_a_fault_frame_trips_21(loop):
    from firmware_protocol import Status

    def status(total):
        return Status(tick=1000, rx_frames=0, rx_bytes_invalid=0, rx_crc_errors=0, rx_unknown_types=0,
                      rx_seq_gaps=0, late_setpoints=0, missed_setpoints=0, watchdog_trips=0,
                      rejected_commands=0, faults_total=total)

    feed(loop, status(3), sensor(1000))
    feed(loop, status(3), sensor(1001))
    assert loop.trip is None
    feed(loop, status(4))
    assert loop.trip.code == ExitCode.DRIVE_FAULT and "faults_total 3 -> 4" in loop.trip.detail


def test_a_camera_frame_farther_from_the_base_than_the_beam_is_rejected(loop):
    from firmware_protocol import Camera

    feed(loop, sensor(1000))
    feed(loop, Camera(capture_tick=999, tip_um=-(1 << 31), quality=255, frame_index=1))
    assert loop.intake.counts.camera_rejected == 1 and loop.intake.guard.counts["camera"]["rejected"] == 1


def test_a_drive_fault_frame_ends_the_loop_without_commanding(loop):
    from firmware_protocol import Fault, FaultCode, FaultFlag

    feed(loop, Fault(tick=1000, code=FaultCode.OVERCURRENT, fault_flags=FaultFlag.OVERCURRENT, detail="test"))
    assert loop.trip.code == ExitCode.DRIVE_FAULT and loop.phase == Phase.DONE


def test_a_scheduled_target_of_exactly_zero_is_used_not_the_held_one(loop):
    """Regression: a 0.0 m target is falsy; the predictor must still use it."""
    loop.schedule.put(5, 0.0)
    assert loop.schedule.get(5, 2e-3) == 0.0
    assert loop.schedule.get(6, 2e-3) == 2e-3  # none scheduled: the held target


def test_after_bursts_the_schedule_holds_exactly_the_targets_last_sent(loop):
    for start in range(1000, 3000, 8):
        feed(loop, *[sensor(t) for t in range(start, start + 8)])
    k = loop.tick
    sent = {}
    for m in loop.link.sent:  # later setpoints for a tick replace earlier ones, as on the drive
        sent[m.apply_tick - 1000] = m.position_counts * 1e-6
    for tick in range(k - 1, k + loop.delay + loop.pipeline.bridge_ticks + 1):
        assert loop.schedule.get(tick, -1.0) == pytest.approx(sent.get(tick, -1.0), abs=1e-12)


def test_no_setpoint_is_scheduled_for_tick_zero_after_the_counter_wraps(default_config):
    """apply_tick 0 means "unscheduled" on the wire: that tick gets no setpoint."""
    trajectory = resolve("55mm", default_config, cycles=1)
    control = ControlLoop(default_config, build_law(default_config, "vsc", trajectory),
                          build_estimator(default_config), DeviceUnits.from_hello_ack(ACK), FakeLink())
    start = 0xFFFFFFFF - 20
    control.start(sensor(start))
    for i in range(40):
        feed(control, sensor((start + i) & 0xFFFFFFFF))
    applies = [m.apply_tick for m in control.link.sent]
    assert 0 not in applies
    assert 1 in applies and 0xFFFFFFFF in applies  # its neighbours are scheduled
    zero = 0x100000000 - start  # our tick (0 at the first frame) of device tick 0
    assert control.schedule.get(zero - 1, -1.0) != -1.0
    assert control.schedule.get(zero, -1.0) == -1.0  # the drive holds: nothing scheduled


def test_a_write_that_fails_is_not_entered_in_the_schedule(loop):
    loop.link.send_values = lambda cls, *values: 0
    feed(loop, sensor(1000))
    assert loop.schedule.get(loop.tick + loop.delay, -1.0) == -1.0


def test_a_non_finite_command_trips_without_reaching_the_wire_or_raising(loop):
    feed(loop, sensor(1000))
    sent = len(loop.link.sent)
    loop.controller.step = lambda *args: (float("nan"), float("nan"))
    feed(loop, sensor(1001))  # must not raise inside the reader callback
    assert loop.trip is not None and loop.trip.code == ExitCode.ESTIMATOR
    assert "non-finite" in loop.trip.detail
    assert loop.phase == Phase.DONE  # nothing more is commanded; the daemon disables
    assert len(loop.link.sent) == sent


def test_the_estimator_health_check_sees_nan_and_a_non_positive_variance(loop):
    est = loop.estimator
    assert est.healthy
    x, P = est.x, est.P
    est.x = (x[0], float("nan")) + x[2:]
    assert not est.healthy
    est.x = x
    p11 = est._k.SYM[1][1]  # the variance of the tip position
    est.P = P[:p11] + (0.0,) + P[p11 + 1:]
    assert not est.healthy
    est.P = P[:-1] + (float("inf"),)
    assert not est.healthy
    est.P = P
    assert est.healthy


def test_an_exception_inside_the_tick_trips_internal_and_stops_the_health_signal(loop):
    feed(loop, sensor(1000))
    done_before = loop.watch.last_tick_done

    def broken(*args):
        raise ZeroDivisionError("a bug")

    loop.controller.step = broken
    feed(loop, sensor(1001))  # must not raise out of the reader callback
    assert loop.trip is not None and loop.trip.code == ExitCode.INTERNAL
    assert "ZeroDivisionError" in loop.trip.detail and "Traceback" in loop.internal_error
    assert loop.phase == Phase.DONE
    assert loop.watch.last_tick_done == done_before  # the daemon's watchdog pings stop
    feed(loop, sensor(1002))  # later frames are ignored, not re-raised
    assert loop.ticks == 2


def test_a_trip_on_the_tick_the_trajectory_starts_keeps_the_stop(default_config):
    """Regression: the phase change to RUN after the monitors used to undo a
    trip on that very tick (the trajectory then started with a trip recorded)."""
    import dataclasses

    runtime = dataclasses.replace(default_config.runtime, settle=0.0, travel=(0.01, 0.02))  # start outside
    config = dataclasses.replace(default_config, runtime=runtime)
    control = ControlLoop(config, build_law(config, "vsc", resolve("55mm", config, cycles=1)),
                          build_estimator(config), DeviceUnits.from_hello_ack(ACK), FakeLink())
    phases = []
    control.on_phase = phases.append
    control.start(sensor(1000))
    assert control.run_start == 0
    feed(control, sensor(1000))  # tick 0 = run_start: the travel monitor trips
    assert control.trip is not None and control.trip.code == ExitCode.TRAVEL_LIMIT
    assert control.phase == Phase.STOPPING
    assert Phase.RUN not in phases


def test_only_whole_frames_of_a_partial_write_enter_the_schedule(loop):
    loop.link.send_values = lambda cls, *values: 1  # the closed-loop frame left, the bridge did not
    feed(loop, sensor(1000))
    k = loop.tick
    assert loop.schedule.get(k + loop.delay, -1.0) != -1.0
    assert loop.schedule.get(k + loop.delay + loop.pipeline.bridge_ticks, -1.0) == -1.0


def test_a_link_lost_during_a_signalled_stop_is_reported_not_hidden(loop):
    feed(loop, sensor(1000))
    loop.request_stop("SIGTERM")
    loop.link_lost("the device closed the connection")
    assert loop.trip is not None and loop.trip.code == ExitCode.LINK_LOST
    assert loop.phase == Phase.DONE


def test_the_speed_monitor_trips_24_on_an_estimated_base_speed_beyond_the_limit(default_config):
    import dataclasses

    config = dataclasses.replace(default_config, runtime=dataclasses.replace(default_config.runtime, speed_limit=0.2))
    control = ControlLoop(config, build_law(config, "vsc", resolve("55mm", config, cycles=1)),
                          build_estimator(config), DeviceUnits.from_hello_ack(ACK), FakeLink())
    control.start(sensor(1000))
    for i in range(5):
        feed(control, sensor(1000 + i))
    x = control.estimator.x
    control.estimator.x = (x[0], x[1], 0.3, 0.3) + x[4:]  # the estimate says the base runs at 0.3 m/s
    feed(control, sensor(1005, counts=300))
    assert control.trip.code == ExitCode.SPEED_LIMIT and "beyond ±0.2 m/s" in control.trip.detail
    assert control.phase == Phase.STOPPING  # a controlled stop follows


def _fresh_loop(config):
    return ControlLoop(config, build_law(config, "vsc", resolve("55mm", config, cycles=1)),
                       build_estimator(config), DeviceUnits.from_hello_ack(ACK), FakeLink())


@pytest.mark.parametrize("first, detail", [
    (Sensor(tick=500, encoder_counts=0, accel_raw=0, state=DriveState.ENABLED, flags=0, fault_flags=0,
            sp_applied_tick=0, sp_for_tick=0, force_mn=-(1 << 31), force_mean_mn=-(1 << 31)), "force"),
    (Sensor(tick=500, encoder_counts=150000, accel_raw=0, state=DriveState.ENABLED, flags=0, fault_flags=0,
            sp_applied_tick=0, sp_for_tick=0, force_mn=0, force_mean_mn=0), "from the 0 the motion check"),
    (Sensor(tick=500, encoder_counts=0x7FFFFFFF, accel_raw=0, state=DriveState.ENABLED, flags=0, fault_flags=0,
            sp_applied_tick=0, sp_for_tick=0, force_mn=0, force_mean_mn=0), "encoder 2147483647"),
])
def test_an_implausible_hand_over_frame_ends_the_loop_before_anything_is_commanded(default_config, first, detail):
    """Review finding: the first ENABLED frame was trusted unchecked (x0 at 150 mm, or a -2.1 MN force)."""
    control = _fresh_loop(default_config)
    checked = Sensor(tick=490, encoder_counts=0, accel_raw=0, state=DriveState.DISABLED, flags=0, fault_flags=0,
                     sp_applied_tick=0, sp_for_tick=0, force_mn=0, force_mean_mn=0)
    control.start(first, checked)
    feed(control, first)
    assert control.trip.code == ExitCode.ESTIMATOR and detail in control.trip.detail
    assert control.phase == Phase.DONE and control.link.sent == []


def test_a_setpoint_beyond_the_drives_travel_never_reaches_the_wire(loop):
    feed(loop, sensor(1000))
    sent = len(loop.link.sent)
    loop.controller.step = lambda *args: (0.0, 1.0)  # 1 m: far beyond the drive's 150 mm
    feed(loop, sensor(1001))
    assert loop.trip.code == ExitCode.TRAVEL_LIMIT and "beyond the drive's travel" in loop.trip.detail
    assert loop.phase == Phase.DONE and len(loop.link.sent) == sent


def test_a_repeated_frame_is_stale_whatever_state_it_reports(loop):
    feed(loop, sensor(1000))
    feed(loop, sensor(1001))
    feed(loop, sensor(1000, state=DriveState.DISABLED))  # an old frame from before ENABLE, reordered
    assert loop.trip is None and loop.intake.counts.stale_sensors == 1


@pytest.mark.parametrize("law, cancels", [("vsc", True), ("lqr", True), ("vsc-paper", False), ("pd", False)])
def test_the_closed_loop_laws_take_the_estimated_disturbance_off_their_feed_forward(default_config, law, cancels):
    """The same tick with d̂ = 0 and d̂ = 6 N before it: vsc and lqr are handed a feed-forward
    lower by the d̂ of the tick (the drive's force then makes the base's total the law's);
    the others get the same feed-forward."""
    seen = {}
    for d in (0.0, 6.0):
        control = ControlLoop(default_config, build_law(default_config, law, resolve("55mm", default_config, cycles=1)),
                              build_estimator(default_config), DeviceUnits.from_hello_ack(ACK), FakeLink())
        control.start(sensor(1000))
        for tick in range(1000, 1005):
            feed(control, sensor(tick))
        control.estimator.x = control.estimator.x[:4] + (d,)
        calls = []
        step = control.controller.step
        est = control.estimator
        control.controller.step = lambda state, ref, f_ff, x1, _step=step: (
            calls.append((f_ff, est.disturbance)) or _step(state, ref, f_ff, x1))
        feed(control, sensor(1005))
        seen[d] = calls
    assert len(seen[0.0]) == len(seen[6.0]) == 1
    (f_a, d_a), (f_b, d_b) = seen[0.0][0], seen[6.0][0]
    assert d_b - d_a > 3.0  # the estimate still holds most of the 6 N after the tick's update
    assert f_a - f_b == pytest.approx(d_b - d_a if cancels else 0.0, abs=1e-9)


@pytest.mark.parametrize("bias", [0.0, 0.1076, -2.5])
def test_the_identified_accelerometer_bias_is_subtracted_before_the_reading_is_fused(default_config, bias):
    import dataclasses

    config = dataclasses.replace(default_config, drive=dataclasses.replace(default_config.drive, accel_bias=bias))
    control = ControlLoop(config, build_law(config, "vsc", resolve("55mm", config, cycles=1)),
                          build_estimator(config), DeviceUnits.from_hello_ack(ACK), FakeLink())
    control.start(sensor(1000))
    fused, fuse = [], control.intake._fuse
    control.intake._fuse = lambda tick, x1, accel, *rest: (fused.append(accel), fuse(tick, x1, accel, *rest))
    feed(control, Sensor(tick=1001, encoder_counts=0, accel_raw=1234, state=DriveState.ENABLED,
                         flags=SensorFlag.SETPOINT_VALID, fault_flags=0, sp_applied_tick=0, sp_for_tick=0,
                         force_mn=0, force_mean_mn=0))
    per_lsb = DeviceUnits.from_hello_ack(ACK).accel_per_lsb
    assert fused == [1234 * per_lsb - bias]
