"""The loop and the drive's plan (protocol 1.1), in-process: top-up, truncation, catch-up, re-anchoring."""

from __future__ import annotations

import dataclasses

import pytest
from firmware_protocol import PLAN_ENTRIES, DriveState, Frame, Plan, PlanFlag, Sensor, SensorFlag, Setpoint, Status
from firmware_protocol import encode_frame, plan_depth

from rasidctl.estimator import build_estimator
from rasidctl.method.laws import build_law
from rasidctl.method.trajectory import resolve
from rasidctl.runtime.loop import ControlLoop
from rasidctl.runtime.units import DeviceUnits

from drive_doubles import ACK as ACK_1_0, FakeLink

ACK = dataclasses.replace(ACK_1_0, version_minor=1, plan_blocks=32)
VALID, ON_PLAN = SensorFlag.SETPOINT_VALID, SensorFlag.ON_PLAN


def sensor(tick, flags=VALID):
    return Sensor(tick=tick, encoder_counts=0, accel_raw=0, state=DriveState.ENABLED, flags=flags,
                  fault_flags=0, sp_applied_tick=0, sp_for_tick=0, force_mn=0, force_mean_mn=0)


def make_loop(config, ack=ACK, law="vsc"):
    law = build_law(config, law, resolve("55mm", config, cycles=1))
    control = ControlLoop(config, law, build_estimator(config), DeviceUnits.from_hello_ack(ack), FakeLink(),
                          plan_depth=plan_depth(ack))
    control.start(sensor(1000))
    return control


def feed(control, *messages):
    control.on_frames([Frame(seq=i, message=m) for i, m in enumerate(messages)], 0.0)


def on_track(control, tick, flags=VALID):
    """The SENSOR frame of a base exactly on its reference (the loop keeps running through the move)."""
    (x1d, _, _, _), _ = control.pipeline.reference_at(tick - 1000)
    return dataclasses.replace(sensor(tick, flags), encoder_counts=round((x1d + control.x0) / 1e-6))


def plans(control):
    return [m for m in control.link.sent if isinstance(m, Plan)]


@pytest.fixture
def loop(default_config):
    return make_loop(default_config)


def test_a_1_1_drive_gets_a_plan_of_plan_ticks_beyond_the_lead_and_no_bridge(loop, default_config):
    feed(loop, sensor(1000))
    assert loop.plan.plan_ticks == default_config.runtime.plan_ticks == 300 and loop.pipeline.bridge_ticks == 0
    assert [m.apply_tick for m in loop.link.sent if isinstance(m, Setpoint)] == [1000 + loop.delay]
    for t in range(1001, 1010):
        feed(loop, sensor(t))
    covered = [p.first_tick + j for p in plans(loop) for j in range(p.count)]
    # contiguous from the tick after the first closed-loop setpoint, at most two frames a tick
    assert covered == list(range(1000 + loop.delay + 1, 1000 + loop.delay + 1 + len(covered)))
    assert len(covered) >= loop.plan.plan_ticks - PLAN_ENTRIES and all(p.count == PLAN_ENTRIES for p in plans(loop))


def test_the_plan_holds_the_laws_planned_setpoints_on_the_wire_grid(loop):
    for t in range(1000, 1400):
        feed(loop, sensor(t))
    for p in plans(loop)[-3:]:
        for j, counts in enumerate(p.targets()):
            k = p.first_tick + j - 1000  # our tick
            assert counts * 1e-6 == pytest.approx(loop.plan.target(k), abs=1e-12)


def test_once_full_the_plan_costs_one_72_byte_frame_every_28_ticks_less_than_the_bridge(default_config):
    # (the base on its reference with no accelerometer or force is no plant: the law it drives
    # returns to the force limit often, which the limit-cycle check would trip; the wire is the subject)
    config = dataclasses.replace(default_config, runtime=dataclasses.replace(default_config.runtime,
                                                                             saturation_limit=60.0))
    plan_loop, bridge_loop = make_loop(config), make_loop(config, ACK_1_0)
    counts = {}
    for control in (plan_loop, bridge_loop):
        for t in range(1000, 1800):
            if t == 1400:
                counts[id(control)] = len(plans(control))
            feed(control, on_track(control, t))
        assert control.phase.value in ("run", "hold")
    assert len(plans(plan_loop)) - counts[id(plan_loop)] == pytest.approx(400 / PLAN_ENTRIES, abs=1)
    assert plans(bridge_loop) == []

    def wire_bytes(control):
        return sum(len(encode_frame(m, 0)) for m in control.link.sent)
    # 24 B of closed-loop SETPOINT a tick either way; the plan adds 72 / 28, the bridge 24
    assert wire_bytes(plan_loop) < 0.65 * wire_bytes(bridge_loop)


def test_a_stop_truncates_the_plan_beyond_its_first_setpoint_once(loop):
    for t in range(1000, 1500):
        feed(loop, sensor(t))
    loop.request_stop("test")
    before = len(plans(loop))
    for t in range(1500, 1510):
        feed(loop, sensor(t))
    (cut,) = plans(loop)[before:]
    assert cut.flags == PlanFlag.REPLACE and cut.count == 0
    assert cut.first_tick == 1500 + loop.delay + 1 and loop.plan.truncated
    # beyond the stop's own setpoints, the plan's targets are forgotten
    assert loop.pipeline.schedule.get(1510 - 1000 + loop.delay + 5, -1.0) == -1.0


def test_a_tick_reported_on_the_plan_enters_the_schedule_as_the_plans_target(loop):
    for t in range(1000, 1100):
        feed(loop, sensor(t))
    k = 100
    loop.pipeline.schedule.put(k, 0.123)  # as if a setpoint had been sent for it that came late
    feed(loop, sensor(1000 + k, VALID | ON_PLAN))
    assert loop.pipeline.schedule.get(k, None) == loop.plan.target(k) and loop.plan.ticks_on_plan == 1


def test_a_stalls_backlog_on_the_plan_is_fused_but_not_answered_and_then_the_newest_is(loop):
    for t in range(1000, 1100):
        feed(loop, sensor(t))
    sent = len(loop.link.sent)
    feed(loop, *[sensor(t, VALID | ON_PLAN) for t in range(1100, 1150)])
    assert len(loop.link.sent) == sent and loop.plan.catch_up_reads == 1 and loop.tick == 149
    feed(loop, sensor(1150, VALID | ON_PLAN))
    (answer,) = [m for m in loop.link.sent[sent:] if isinstance(m, Setpoint)]
    assert answer.for_tick == 1150
    assert loop.plan.stalls == 0 and loop.plan.ticks_on_plan == 51
    feed(loop, sensor(1151))
    assert loop.plan.stalls == 1 and loop.plan.longest_stall == 51


def test_a_short_late_read_on_the_plan_is_still_answered(loop):
    for t in range(1000, 1100):
        feed(loop, sensor(t))
    sent = len(loop.link.sent)
    feed(loop, *[sensor(t, VALID | ON_PLAN) for t in range(1100, 1103)])
    assert any(isinstance(m, Setpoint) for m in loop.link.sent[sent:]) and loop.plan.catch_up_reads == 0


@pytest.mark.parametrize("law", ["vsc", "lqr", "ff"])
def test_after_a_gap_eq13s_history_is_the_scheduled_target_and_the_predicted_base(default_config, law):
    control = make_loop(default_config, law=law)
    for t in range(1000, 1700):  # into the move
        feed(control, on_track(control, t))
    feed(control, *[on_track(control, t, VALID | ON_PLAN) for t in range(1700, 1740)])  # a backlog: not answered
    assert control.phase.value == "run"
    pipe, D = control.pipeline, control.delay
    calls = []
    original = control.controller.reanchor
    control.controller.reanchor = lambda r, x1, ref: (calls.append((r, x1, ref)), original(r, x1, ref))
    feed(control, on_track(control, 1740, VALID | ON_PLAN))
    k = 740
    ((r_prev, x1_prev, _),) = calls
    assert r_prev == control.plan.target(k + D - 1) and pipe.reanchored == 1
    held, targets = pipe.schedule.upcoming(k, D, pipe.held_target)
    assert targets[-1] == r_prev
    est = control.estimator
    assert x1_prev == pipe.predictor.predict(est.state, targets[:-1], held, est.disturbance)[0]
    feed(control, on_track(control, 1741))
    assert len(calls) == 1  # the next tick follows on: no gap


def test_without_a_gap_nothing_is_re_anchored(loop):
    for t in range(1000, 1400):
        feed(loop, sensor(t))
    assert loop.pipeline.reanchored == 0


def test_on_plan_with_a_setpoint_applied_at_the_same_tick_is_a_contradiction_ignored_and_counted(loop):
    for t in range(1000, 1100):
        feed(loop, sensor(t))
    lie = dataclasses.replace(sensor(1100, VALID | ON_PLAN), sp_applied_tick=1100, sp_for_tick=1094)
    before = loop.pipeline.schedule.get(100, None)
    feed(loop, lie)
    assert loop.plan.contradictory_flags == 1 and loop.plan.ticks_on_plan == 0
    assert loop.pipeline.schedule.get(100, None) == before


def test_a_1_0_drive_never_has_its_bit_3_read_as_on_the_plan(default_config):
    control = make_loop(default_config, ACK_1_0)
    for t in range(1000, 1100):
        feed(control, sensor(t, VALID | ON_PLAN))
    assert control.plan.ticks_on_plan == 0 and control.plan.catch_up_reads == 0 and control.plan.plan_ticks == 0


def test_across_the_counter_wrap_every_sample_is_answered_once_and_the_plan_covers_tick_zero(default_config):
    law = build_law(default_config, "vsc", resolve("55mm", default_config, cycles=1))
    control = ControlLoop(default_config, law, build_estimator(default_config), DeviceUnits.from_hello_ack(ACK),
                          FakeLink(), plan_depth=plan_depth(ACK))
    start = 0xFFFFFFFF - 20
    control.start(sensor(start))
    for i in range(40):
        feed(control, sensor((start + i) & 0xFFFFFFFF))
    setpoints = [m for m in control.link.sent if isinstance(m, Setpoint)]
    # one SETPOINT per SENSOR (a lockstep drive waits for it), none "unscheduled"
    assert [m.for_tick for m in setpoints] == [(start + i) & 0xFFFFFFFF for i in range(40)]
    assert 0 not in [m.apply_tick for m in setpoints]
    covered = {(p.first_tick + j) & 0xFFFFFFFF for p in plans(control) for j in range(p.count)}
    assert 0 in covered  # the tick no setpoint can name is the plan's


def test_the_stats_line_carries_the_drives_plan_fill_from_status(loop):
    for t in range(1000, 1050):
        feed(loop, sensor(t))
    status = Status(tick=1050, rx_frames=0, rx_bytes_invalid=0, rx_crc_errors=0, rx_unknown_types=0, rx_seq_gaps=0,
                    late_setpoints=0, missed_setpoints=0, watchdog_trips=0, rejected_commands=0, faults_total=0,
                    plan_fill=301)
    feed(loop, status)
    stats = loop.take_stats()
    assert stats["drive_plan_fill"] == 301 and stats["ticks_on_plan"] == 0


def test_the_schedules_written_out_lookahead_is_its_loop():
    """``upcoming_for(D)`` (no loop) against the rule: the target of each tick, or the one before held."""
    import random

    from rasidctl.tick.schedule import TargetSchedule

    rng = random.Random(5)
    schedule = TargetSchedule(400)
    for tick in range(2000):
        if rng.random() < 0.8:
            schedule.put(tick, rng.random())
    for count in (0, 1, 6, 16):
        upcoming = schedule.upcoming_for(count)
        for k in range(1, 1990):
            held = -1.0
            current = schedule.get(k - 1, held)
            expected = []
            for j in range(k, k + count):
                current = schedule.get(j, current)
                expected.append(current)
            assert upcoming(k, held) == (schedule.get(k - 1, held), expected)
