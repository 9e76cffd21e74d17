"""The emulated drive's plan (protocol 1.1): targets, priority, watchdog, STATUS, truth."""

from __future__ import annotations

import pytest

from firmware_protocol import (PLAN_ENTRIES, DriveState, Enable, FaultCode, Hello, Plan, PlanFlag, Sensor,
                               SensorFlag, Setpoint, Status)

from sim_device.config import load_config, with_changes
from sim_device.drive import Drive

S = 0xC0FFEE
RES = 1e-6  # the emulator's encoder: 1 um per count


def tick(d: Drive) -> list:
    out: list = []
    d.tick(out)
    return out


def sensor(frames) -> Sensor:
    (values,) = [v for c, v in frames if c is Sensor]
    return Sensor(*values)


def session(minor: int = 1, **drive) -> Drive:
    """An ENABLED drive of a session that spoke ``1.minor``; one setpoint applied."""
    cfg = load_config()
    if drive:
        cfg = with_changes(cfg, drive=drive)
    d = Drive(cfg)
    assert d.receive(Hello(version_major=1, version_minor=minor, session=S)).plan_blocks == cfg.drive.plan_depth // 16
    d.receive(Enable(session=S))
    tick(d)
    d.receive(Setpoint(for_tick=d.tick_no - 1, position_counts=0))
    tick(d)
    return d


def load(d: Drive, first_ahead: int, targets, flags: int = 0) -> None:
    for i in range(0, len(targets), PLAN_ENTRIES):
        chunk = list(targets[i:i + PLAN_ENTRIES])
        d.receive(Plan.of_targets(d.tick_no + first_ahead + i, chunk, flags))


def test_a_silent_host_leaves_the_drive_on_the_plan_tick_by_tick():
    d = session()
    plan = [10 * j for j in range(1, 101)]
    load(d, 0, plan)
    for expected in plan:
        s = sensor(tick(d))
        assert s.flags & SensorFlag.ON_PLAN and not s.flags & SensorFlag.SETPOINT_MISSED
        assert round(d.servo.r / RES) == expected  # the tick's PD target is the plan's entry
    assert d.state == DriveState.ENABLED and d.counts.ticks_on_plan == 100


def test_a_setpoint_for_a_tick_replaces_its_plan_entry_and_a_plan_never_replaces_a_setpoint():
    d = session()
    d.receive(Setpoint(for_tick=d.tick_no - 1, position_counts=777, apply_tick=d.tick_no + 2))
    load(d, 0, [5, 6, 7, 8])
    targets, flags = [], []
    for _ in range(4):
        s = sensor(tick(d))
        targets.append(round(d.servo.r / RES))
        flags.append(bool(s.flags & SensorFlag.ON_PLAN))
    assert targets == [5, 6, 777, 8] and flags == [True, True, False, True]


def test_the_plan_running_dry_latches_the_watchdog_at_once_and_starts_the_safe_stop():
    d = session()
    load(d, 0, [0] * 30)
    for _ in range(30):
        tick(d)
    assert d.state == DriveState.ENABLED
    frames = tick(d)
    assert d.state == DriveState.STOPPING and d.counts.plan_underruns == 1
    (fault,) = [v for c, v in frames if c.NAME == "FAULT"]
    assert fault[1] == FaultCode.WATCHDOG and b"plan ran dry" in fault[3]


def test_a_host_silent_for_the_limit_trips_the_watchdog_even_with_a_plan_left():
    d = session(host_silence=0.05)  # 50 ticks
    load(d, 0, [0] * 200)
    for _ in range(50):  # the 50 ticks after the last frame are within the limit
        tick(d)
    assert d.state == DriveState.ENABLED
    frames = tick(d)
    assert d.state == DriveState.STOPPING and d.counts.host_silent_trips == 1
    assert any(c.NAME == "FAULT" and b"host silent" in v[3] for c, v in frames)


def test_any_host_frame_restarts_the_host_silence_count():
    d = session(host_silence=0.05)
    load(d, 0, [0] * 200)
    for n in range(150):
        if n % 40 == 39:
            d.receive(Plan.of_targets(d.tick_no + 300, [0]))  # a frame, no matter what it says
        tick(d)
    assert d.state == DriveState.ENABLED


def test_a_1_0_session_ignores_plans_and_keeps_the_1_0_watchdog():
    d = session(minor=0)
    rejected = d.counts.rejected_commands
    load(d, 0, [0] * 28)
    assert d.counts.rejected_commands == rejected + 1
    for _ in range(d.watchdog.ticks - 1):
        assert not sensor(tick(d)).flags & SensorFlag.ON_PLAN
    tick(d)
    assert d.state == DriveState.STOPPING and d.counts.plan_underruns == 0


@pytest.mark.parametrize("case", ["beyond the depth", "outside the travel", "count above 28", "not enabled"])
def test_a_bad_plan_frame_is_rejected_whole_and_changes_nothing(case):
    d = session()
    load(d, 1, [3] * 10)
    before = (list(d.targets.plan.tags), d.targets.plan.end, d.counts.rejected_commands)
    if case == "beyond the depth":
        d.receive(Plan.of_targets(d.tick_no + d.targets.plan.depth - 2, [1, 2, 3]))
    elif case == "outside the travel":
        d.receive(Plan.of_targets(d.tick_no + 5, [1, d.tmax + 1]))
    elif case == "count above 28":
        d.receive(Plan(d.tick_no + 5, 1, 29, 0, (0,) * (PLAN_ENTRIES - 1)))
    else:
        d.state = int(DriveState.DISABLED)
        d.receive(Plan.of_targets(d.tick_no + 5, [1]))
    assert (list(d.targets.plan.tags), d.targets.plan.end) == before[:2] and d.counts.rejected_commands == before[2] + 1


def test_replace_truncates_the_plan_and_the_scheduled_setpoints_from_its_first_tick():
    d = session()
    d.receive(Setpoint(for_tick=d.tick_no - 1, position_counts=55, apply_tick=d.tick_no + 8))
    load(d, 0, list(range(1, 21)))
    d.receive(Plan.of_targets(d.tick_no + 5, [], flags=PlanFlag.REPLACE))
    onplan = [bool(sensor(tick(d)).flags & SensorFlag.ON_PLAN) for _ in range(5)]
    assert onplan == [True] * 5
    tick(d)
    assert d.state == DriveState.STOPPING and d.counts.plan_underruns == 1  # entry 6 on: gone, the setpoint too


def test_status_reports_the_ticks_the_plan_covers_without_a_gap():
    d = session(status_every=1)
    load(d, 1, [0] * 56)
    d.receive(Plan.of_targets(d.tick_no + 80, [0] * 10))  # a gap after 56
    (status,) = [Status(*v) for c, v in tick(d) if c is Status]
    assert status.plan_fill == 56


def test_the_truth_row_says_which_ticks_were_on_the_plan():
    d = session()
    load(d, 0, [0, 0])
    d.receive(Setpoint(for_tick=d.tick_no - 1, position_counts=0, apply_tick=d.tick_no + 2))
    rows = []
    for _ in range(3):
        tick(d)
        rows.append(d.row.on_plan)
    assert rows == [1, 1, 0]
