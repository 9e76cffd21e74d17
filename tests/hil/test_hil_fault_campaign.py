"""Fault campaign (issue 13): the daemon against a hostile drive on a real pty.

Each scenario runs ``rasidctl run --device <pty>`` as a subprocess against
:class:`hostile_drive.HostileDrive` (a plausible drive built on
``firmware_protocol`` only) with one fault injected, and asserts the rule of
issue 13 — a documented exit code, one line naming the cause, the drive
disabled, summary and recording complete, never a traceback or a hang:

1. the exit code of the scenario (README "Exit codes");
2. if the drive was enabled (it received ENABLE and reported ENABLED), it
   received DISABLE afterwards (not checkable once the drive hung up the pty);
3. no ``Traceback`` on stderr; stdout is exactly one JSON object whose
   ``exit_code`` is the process's and whose ``exit_reason`` names the cause;
4. the daemon exits within :data:`HANG_TIMEOUT` (a hang, not a speed limit);
5. the ``--record`` CSV exists and parses, rows of equal length (only a
   header if the drive never reported ENABLED).

Ticks named in the scenarios count from the first ENABLED SENSOR frame:
settle is ticks 0–99, the trajectory starts at 100 with a dwell
(:data:`DWELL` is in it), its first move spans ticks 300–417 (:data:`MOVING`
is in it), the final hold starts at :data:`HOLD_START`.
"""

from __future__ import annotations

import dataclasses
import math
import random
import time
from dataclasses import dataclass, field
from typing import Callable

import pytest

from firmware_protocol import ClearFault, Disable, Enable, Fault, FaultCode, FaultFlag, Sensor, Status
from hostile_drive import (CAMPAIGN_CONFIG, INT32_MAX, INT32_MIN, U32, HostileDrive, run_daemon,
                           trickle)
from rasidctl.config import load_config
from rasidctl.errors import ExitCode
from rasidctl.output.recording import read_csv
from rasidctl.method.trajectory import resolve

#: Generous bound on one run [s]: detects a hang, not slowness.
HANG_TIMEOUT = 20.0
#: Runs of a scenario at most: one more each time the drive (a thread of this test process)
#: itself paused longer than the daemon's link timeout and the daemon, rightly, saw the link
#: lost (exit 20).
ATTEMPTS = 3
#: A tick of the first move (base at ≈ 85 mm/s).
MOVING = 350
#: A tick of the trajectory's first dwell (phase run, base at rest).
DWELL = 150
_CFG = load_config(CAMPAIGN_CONFIG)
LINK_TIMEOUT = _CFG.runtime.link_timeout
SETTLE_TICKS = round(_CFG.runtime.settle * _CFG.rates.control_hz)
HOLD_START = SETTLE_TICKS + round(resolve("5mm", _CFG, cycles=1).duration * _CFG.rates.control_hz)
OVERCURRENT = int(FaultCode.OVERCURRENT)
COMPLETE = ("trajectory complete",)


# ------------------------------------------------------------------ hook makers

def at(tick: int, action: Callable) -> Callable:
    """``before_tick`` hook: ``action(drive)`` once, at run tick ``tick``."""
    def hook(drive):
        if drive.run_tick == tick:
            action(drive)
    return hook


def edit_sensor(when: Callable, **fields) -> Callable:
    """``on_frames`` hook: replace ``fields`` of the SENSOR frame of the ticks where ``when(drive)``."""
    def hook(drive, frames):
        if drive.run_tick is None or not when(drive):
            return frames
        return [dataclasses.replace(f, **fields) if isinstance(f, Sensor) else f for f in frames]
    return hook


def once(tick: int) -> Callable:
    return lambda drive: drive.run_tick == tick


def from_tick(tick: int) -> Callable:
    return lambda drive: drive.run_tick >= tick


def ack_with(**fields) -> Callable:
    """``on_hello`` hook: answer with these HELLO_ACK fields changed."""
    return lambda drive, hello, ack: dataclasses.replace(ack, **fields)


def noise(rng: random.Random, size: int) -> bytes:
    """Random bytes without 0xA5, so without a sync pair."""
    return bytes(b if b != 0xA5 else 0x5A for b in rng.randbytes(size))


def garbage_between_frames(drive, frames):
    rng = drive.__dict__.setdefault("rng", random.Random(13))
    out = []
    for f in frames:
        out += [noise(rng, 1024), f]
    return out


def corrupt_one_percent(drive, frames):
    rng = drive.__dict__.setdefault("rng", random.Random(13))
    out = []
    for f in frames:
        data = bytearray(drive.encoder.encode(f))
        if rng.random() < 0.01:
            data[rng.randrange(len(data))] ^= rng.randrange(1, 256)
        out.append(bytes(data))
    return out


def triple_sensors(drive, frames):
    return [g for f in frames for g in ([f] * 3 if isinstance(f, Sensor) else [f])]


def resend_previous_sensor(drive, frames):
    previous = drive.__dict__.get("previous")
    drive.previous = next((f for f in frames if isinstance(f, Sensor)), previous)
    return frames + [previous] if drive.run_tick == MOVING and previous is not None else frames


def duplicate_sensor_once(drive, frames):
    if drive.run_tick != MOVING:
        return frames
    return [g for f in frames for g in ([f, f] if isinstance(f, Sensor) else [f])]


def status_flood(drive, frames):
    return frames + [drive.status() for _ in range(50)] if drive.run_tick is not None else frames


def echo_host_frames(drive, frames):
    """The host's own frames of the last tick sent back (a loop-back)."""
    seen = drive.__dict__.get("echoed", 0)
    drive.echoed = len(drive.received)
    return frames + [r.message for r in drive.received[seen:]]


def hello_ack_again(drive, frames):
    if drive.run_tick != MOVING:
        return frames
    return frames + [dataclasses.replace(drive.ack, session=drive.session)]


def fault_frame_lost(drive, frames):
    """OVERCURRENT latched at MOVING, its FAULT frame lost, the state reported as FAULT."""
    if drive.run_tick is None or drive.run_tick < MOVING:
        return frames
    return [dataclasses.replace(f, state=2) if isinstance(f, Sensor) else f
            for f in frames if f.NAME != "FAULT"]


def faults_total_rises(drive, frames):
    """From MOVING on, STATUS counts one fault more than the drive ever reported in a FAULT frame."""
    if drive.run_tick is None or drive.run_tick < MOVING:
        return frames
    frames = [drive.status(faults_bias=1) if isinstance(f, Status) else f for f in frames]
    return frames + [drive.status(faults_bias=1)] if drive.run_tick == MOVING else frames


def unknown_fault_code(drive, frames):
    """A FAULT frame with code 99 (a newer firmware's), and the drive stops as on any fault."""
    if drive.run_tick != MOVING:
        return frames
    drive.state, drive.stop_left = 3, 20
    return [Fault(tick=drive.tick, code=99, fault_flags=0, detail="code of a newer firmware")] + frames


def refuse(*classes) -> Callable:
    return lambda drive, msg: not isinstance(msg, classes)


def hang_up(drive, hello, ack):
    drive.close()
    return None


# ------------------------------------------------------------------ scenarios

@dataclass
class Scenario:
    """One fault: the drive's behaviour and the documented outcome.

    ``reason`` lists what ``exit_reason`` must contain (case-insensitive);
    an entry that is a tuple is satisfied by any of its strings.  A sensor
    failure must name that sensor and not another one (``not_reason``):
    "encoder/accelerometer outliers" does not say which one failed.
    """

    name: str
    codes: tuple
    reason: tuple
    drive: dict = field(default_factory=dict)
    check: Callable | None = None  # (summary, drive) -> None, asserts more
    not_reason: tuple = ()  # ``exit_reason`` must not name these (another sensor: ambiguous)
    no_enable: bool = False  # the drive must never see ENABLE
    hangup: bool = False  # the drive closes the pty: nothing can reach it after


def sensors(name: str, key: str, minimum: int = 1) -> Callable:
    def check(summary, drive):
        assert summary.get("sensors", {}).get(name, {}).get(key, 0) >= minimum, \
            f"summary['sensors'][{name!r}][{key!r}] >= {minimum}; sensors = {summary.get('sensors')}"
    return check


def link(key: str) -> Callable:
    def check(summary, drive):
        assert summary["link"][key] > 0, f"summary['link'][{key!r}] > 0; link = {summary['link']}"
    return check


def cleared_limit(summary, drive):
    assert drive.times(ClearFault) and drive.cleared == [int(FaultFlag.LIMIT)]
    assert "LIMIT" in str(summary.get("cleared_faults")), f"cleared_faults = {summary.get('cleared_faults')}"


def missed_at_least(n: int) -> Callable:
    def check(summary, drive):
        assert summary["missed_ticks"] >= n, f"missed_ticks = {summary['missed_ticks']}, expected >= {n}"
    return check


def wrapped(summary, drive):
    assert drive.tick < 2**31, "the drive's tick counter wrapped past 2^32 during the run"


S = Scenario
SCENARIOS = [
    # handshake, version, constants
    S("hello_never_answered", (11,), ("handshake",), dict(on_hello=lambda d, h, a: None), no_enable=True),
    S("hello_answered_with_garbage_only", (11,), ("handshake",),
      dict(on_hello=lambda d, h, a: noise(random.Random(1), 72)), no_enable=True),
    S("hello_ack_with_wrong_session", (11,), ("handshake",),
      dict(on_hello=lambda d, h, a: dataclasses.replace(a, session=a.session ^ 1)), no_enable=True),
    S("hello_ack_major_version_2", (12,), ("version", "2.0"), dict(on_hello=ack_with(version_major=2)),
      no_enable=True),
    S("hello_ack_accepted_0", (12,), ("refused",), dict(on_hello=ack_with(accepted=0)), no_enable=True),
    S("ack_watchdog_ticks_0", (12,), ("watchdog_ticks",), dict(on_hello=ack_with(watchdog_ticks=0)),
      no_enable=True),
    S("ack_accel_range_mg_0", (12,), ("accel_range_mg",), dict(on_hello=ack_with(accel_range_mg=0)),
      no_enable=True),
    S("ack_accel_scale_x35000", (12,), ("accel_ng_per_lsb",),
      dict(on_hello=ack_with(accel_ng_per_lsb=122070 * 35000)), no_enable=True),
    S("ack_travel_inverted", (12,), ("travel",),
      dict(on_hello=ack_with(travel_min_counts=150000, travel_max_counts=-50000)), no_enable=True),
    S("ack_encoder_nm_per_count_0", (12,), ("encoder_nm_per_count",),
      dict(on_hello=ack_with(encoder_nm_per_count=0)), no_enable=True),
    S("ack_kp_nan", (12,), ("kp",), dict(on_hello=ack_with(kp_n_per_m=math.nan)), no_enable=True),
    S("ack_tick_rate_999", (12,), ("tick rate",), dict(on_hello=ack_with(tick_rate_hz=999)), no_enable=True),
    S("ack_camera_delay_1e9_us", (12,), ("camera_delay_us",), dict(on_hello=ack_with(camera_delay_us=10**9)),
      no_enable=True),
    # the drive's state is the source of truth
    S("fault_frame_overcurrent_mid_move", (21,), ("OVERCURRENT",),
      dict(before_tick=at(MOVING, lambda d: d.latch(OVERCURRENT)))),
    S("state_fault_overcurrent_fault_frame_lost", (21,), ("OVERCURRENT",),
      dict(before_tick=at(MOVING, lambda d: d.latch(OVERCURRENT)), on_frames=fault_frame_lost)),
    S("fault_frame_unknown_code_99", (21,), ("99",), dict(on_frames=unknown_fault_code)),
    S("state_disabled_for_one_frame", (21,), ("DISABLED",), dict(on_frames=edit_sensor(once(MOVING), state=0))),
    S("state_stopping_for_one_frame", (21,), ("STOPPING",), dict(on_frames=edit_sensor(once(MOVING), state=3))),
    S("state_unknown_9_for_one_frame", (21,), ("state", "9"), dict(on_frames=edit_sensor(once(MOVING), state=9))),
    S("enabled_with_watchdog_flag_set", (21,), ("WATCHDOG",),
      dict(on_frames=edit_sensor(once(MOVING), fault_flags=int(FaultFlag.WATCHDOG)))),
    S("status_faults_total_rises_without_fault_frame", (21,), (("faults_total", "STATUS"),),
      dict(on_frames=faults_total_rises)),
    # faults before the start, enable
    S("boot_fault_limit_cleared_then_run", (0,), COMPLETE, dict(boot_faults=int(FaultFlag.LIMIT)),
      check=cleared_limit),
    S("fault_that_never_clears", (28,), ("FAULT",),
      dict(boot_faults=int(FaultFlag.LIMIT), on_command=refuse(ClearFault))),
    S("never_reports_enabled", (28,), ("ENABLED",), dict(on_command=refuse(Enable))),
    S("silent_after_hello_ack", (28,), ("SENSOR",), dict(stream=False)),
    # wire values out of range: one is rejected, a persistent one trips 26
    S("force_mean_int32_min_once", (0,), COMPLETE,
      dict(on_frames=edit_sensor(once(MOVING), force_mean_mn=INT32_MIN)), check=sensors("force", "rejected")),
    S("force_int32_max_once", (0,), COMPLETE,
      dict(on_frames=edit_sensor(once(MOVING), force_mn=INT32_MAX)), check=sensors("force", "rejected")),
    S("encoder_int32_max_once", (0,), COMPLETE,
      dict(on_frames=edit_sensor(once(MOVING), encoder_counts=INT32_MAX)), check=sensors("encoder", "rejected")),
    S("accel_int32_min_once", (0,), COMPLETE,
      dict(on_frames=edit_sensor(once(MOVING), accel_raw=INT32_MIN)), check=sensors("accelerometer", "rejected")),
    S("accel_stuck_int32_min_from_50", (26,), ("accelerometer",),
      dict(on_frames=edit_sensor(from_tick(50), accel_raw=INT32_MIN)), not_reason=("encoder",)),
    S("accel_stuck_full_scale_from_50", (26,), ("accelerometer",),
      dict(on_frames=edit_sensor(from_tick(50), accel_raw=32768)), check=sensors("accelerometer", "clipped"),
      not_reason=("encoder",)),
    S("encoder_stuck_int32_max_from_50", (26,), ("encoder",),
      dict(on_frames=edit_sensor(from_tick(50), encoder_counts=INT32_MAX)), not_reason=("accelerometer",)),
    S("force_mean_stuck_int32_min_from_50", (26,), ("force",),
      dict(on_frames=edit_sensor(from_tick(50), force_mean_mn=INT32_MIN)), not_reason=("encoder", "accelerometer")),
    S("unknown_sensor_flag_bits_every_frame", (0,), COMPLETE,
      dict(on_frames=edit_sensor(from_tick(0), flags=0xF9))),
    # tick jumps and stalls
    S("tick_jump_plus_63", (29,), ("tick",), dict(before_tick=at(MOVING, lambda d: setattr(d, "tick", d.tick + 63)))),
    S("tick_jump_plus_2e6", (29,), ("tick",),
      dict(before_tick=at(MOVING, lambda d: setattr(d, "tick", d.tick + 2_000_000)))),
    S("tick_jump_plus_2e9", (29,), ("tick",),
      dict(before_tick=at(MOVING, lambda d: setattr(d, "tick", d.tick + 2_000_000_000)))),
    S("five_frames_lost", (0,), COMPLETE, dict(before_tick=at(MOVING, lambda d: d.skip(5))),
      check=missed_at_least(5)),
    S("one_sensor_duplicated", (0,), COMPLETE, dict(on_frames=duplicate_sensor_once)),
    S("older_sensor_resent_once", (0,), COMPLETE, dict(on_frames=resend_previous_sensor)),
    S("tick_jump_by_2_31_ambiguous_direction", (29,), ("tick",),
      dict(before_tick=at(MOVING, lambda d: setattr(d, "tick", (d.tick + 2**31) & U32)))),
    S("ticks_jump_back_1000", (29,), ("tick",),
      dict(before_tick=at(MOVING, lambda d: setattr(d, "tick", (d.tick - 1000) & U32)))),
    S("stall_150ms_then_tick_advanced_150", (29,), ("tick",),
      dict(before_tick=at(MOVING, lambda d: d.stall(0.150, advance=150)))),
    S("stall_400ms_beyond_link_timeout", (20,), ("link lost",),
      dict(before_tick=at(MOVING, lambda d: d.stall(0.400, advance=400)))),
    S("tick_counter_wraps_past_2_32", (0,), COMPLETE, dict(start_tick=2**32 - 100), check=wrapped),
    # trickles and floods
    S("bytes_trickled_one_per_write", (0,), COMPLETE, dict(write=trickle)),
    S("garbage_1kB_between_frames", (0,), COMPLETE, dict(on_frames=garbage_between_frames),
      check=link("bytes_invalid")),
    S("one_byte_corrupted_in_1pct_of_frames", (0,), COMPLETE, dict(on_frames=corrupt_one_percent),
      check=link("crc_errors")),
    S("every_sensor_sent_3_times", (0,), COMPLETE, dict(on_frames=triple_sensors)),
    # at rest (the dwell): in a move, 30 ms on a held target is a following error by physics alone
    S("frames_withheld_30ms_then_burst", (0,), COMPLETE, dict(before_tick=at(DWELL, lambda d: d.withhold(0.030)))),
    S("flood_of_50_status_per_tick", (0,), COMPLETE, dict(on_frames=status_flood)),
    S("host_frames_echoed_back", (0,), COMPLETE, dict(on_frames=echo_host_frames), check=link("header_errors")),
    S("hello_ack_resent_mid_run", (0,), COMPLETE, dict(on_frames=hello_ack_again)),
    # silence and disconnects
    S("silence_mid_move", (20,), ("link lost",), dict(before_tick=at(MOVING, lambda d: setattr(d, "silent", True)))),
    S("pty_closed_mid_move", (20,), ("link lost",), dict(before_tick=at(MOVING, lambda d: d.close())), hangup=True),
    S("pty_closed_before_handshake", (20, 11), (("link lost", "handshake"),), dict(on_hello=hang_up),
      no_enable=True, hangup=True),
    S("silence_in_final_hold", (20,), ("link lost",),
      dict(before_tick=at(HOLD_START + 40, lambda d: setattr(d, "silent", True)))),
    # motion refused before ENABLE
    S("start_149mm_move_leaves_travel", (2,), ("travel",), dict(start_counts=149_000), no_enable=True),
    S("start_146mm_move_ends_1mm_beyond_travel", (2,), ("travel",), dict(start_counts=146_000), no_enable=True),
    # host-side limits with a plausible drive
    S("plant_ignores_setpoints", (22,), ("following error",), dict(follow_setpoints=False)),
]


# ------------------------------------------------------------------ the checks

def outcome_problems(scenario: Scenario, run, drive: HostileDrive) -> list[str]:
    """Everything about the run that breaks the rule of issue 13 (empty: all good)."""
    problems = []
    if drive.error:
        problems.append(f"harness error: {drive.error}")
    if run.code is None:
        return problems + [f"hang: the daemon did not exit within {HANG_TIMEOUT:g} s (killed)"]
    summary = run.summary
    reason = summary.get("exit_reason") if summary else None
    if run.code not in scenario.codes:
        problems.append(f"exit code {run.code} ({reason!r}), expected {' or '.join(map(str, scenario.codes))}")
    if "Traceback" in run.stderr:
        start = run.stderr.index("Traceback")
        problems.append("traceback on stderr: " + run.stderr[start:start + 600])
    if summary is None:
        problems.append(f"stdout is not one JSON object: {run.stdout[:200]!r}")
    else:
        if summary.get("exit_code") != run.code:
            problems.append(f"summary exit_code {summary.get('exit_code')} != process exit code {run.code}")
        if not isinstance(reason, str):
            problems.append("summary has no exit_reason")
        else:
            for wanted in scenario.reason:
                options = wanted if isinstance(wanted, tuple) else (wanted,)
                if not any(o.lower() in reason.lower() for o in options):
                    problems.append(f"exit_reason {reason!r} does not name {' or '.join(options)!r}")
            for other in scenario.not_reason:
                if other.lower() in reason.lower():
                    problems.append(f"exit_reason {reason!r} names {other!r} too (which sensor failed?)")
        if scenario.check is not None and run.code in scenario.codes:
            try:
                scenario.check(summary, drive)
            except (AssertionError, KeyError, TypeError, AttributeError) as exc:
                problems.append(f"summary check failed: {str(exc).splitlines()[0] if str(exc) else repr(exc)}")
    enables = drive.times(Enable)
    if scenario.no_enable and enables:
        problems.append(f"the drive received ENABLE {len(enables)} times, expected none")
    if enables and drive.reported_enabled and not scenario.hangup:
        if not any(t > enables[0] for t in drive.times(Disable)):
            problems.append("the drive was enabled but never received DISABLE afterwards")
    if not run.record.exists():
        problems.append("no --record CSV")
    else:
        lines = run.record.read_text().splitlines()
        try:
            # a run that ended before the drive was enabled leaves the header alone
            rows = len(read_csv(run.record)["tick"]) if len(lines) > 1 else 0
            if not lines or lines[0].split(",")[:2] != ["t", "tick"]:
                raise ValueError(f"no header: {lines[:1]!r:.80}")
        except Exception as exc:  # RecordingError, ValueError: unparseable
            problems.append(f"recording does not parse: {exc}")
        else:
            if drive.reported_enabled and rows == 0 and summary and summary.get("ticks"):
                problems.append(f"recording has no rows after {summary.get('ticks')} ticks")
    return problems


def run_scenario(drive_options: dict, tmp_path, expected_codes) -> tuple:
    """The daemon against a :class:`HostileDrive` made with ``drive_options``: ``(run, drive)``.

    A run whose drive paused, unasked, longer than the daemon's link timeout and that then
    ended in link lost (20) where the scenario expects otherwise tested the machine's load,
    not the daemon: it runs again, :data:`ATTEMPTS` times at most (the last run is judged
    whatever happened)."""
    for attempt in range(1, ATTEMPTS + 1):
        attempt_dir = tmp_path / f"attempt{attempt}"
        attempt_dir.mkdir()
        with HostileDrive(**drive_options) as drive:
            run = run_daemon(drive, attempt_dir, timeout=HANG_TIMEOUT)
        link_lost = int(ExitCode.LINK_LOST)
        drive_paused = drive.max_pause > LINK_TIMEOUT and run.code == link_lost and link_lost not in expected_codes
        if not drive_paused:
            break
    return run, drive


@pytest.mark.parametrize("scenario", [pytest.param(s, id=s.name) for s in SCENARIOS])
def test_fault_campaign(scenario: Scenario, tmp_path, record_property):
    run, drive = run_scenario(scenario.drive, tmp_path, scenario.codes)
    problems = outcome_problems(scenario, run, drive)
    # for the campaign's report (--junitxml): what happened, whatever was expected
    record_property("exit_code", "hang" if run.code is None else run.code)
    record_property("exit_reason", (run.summary or {}).get("exit_reason"))
    record_property("seconds", round(run.seconds, 2))
    assert not problems, "\n".join(problems) + "\n--- stderr tail ---\n" + run.stderr[-1500:]


def test_harness_unperturbed_run_ends_with_disable_and_the_drive_followed(tmp_path):
    """Self-test of the harness: a plain run completes, the drive saw HELLO,
    ENABLE before the first SETPOINT, DISABLE after the last one, its base
    reached the 5 mm end of the move, and it reported DISABLED at the end."""
    run, drive = run_scenario({}, tmp_path, (0,))
    assert drive.error is None, drive.error
    assert run.code == 0, run.stderr[-2000:]
    assert run.summary["exit_reason"] == "trajectory complete"
    kinds = [type(r.message).__name__ for r in drive.received]
    setpoints = [i for i, k in enumerate(kinds) if k == "Setpoint"]
    assert kinds[0] == "Hello"
    # the whole move ran (settle, the move, into the final hold); a tick the daemon fell behind on
    # (a loaded machine) is fused but not answered and not recorded: every other one is both
    summary = run.summary
    answered = summary["ticks"] - summary["skipped_frames"]
    assert summary["ticks"] >= HOLD_START and answered > 0.5 * summary["ticks"]
    assert len(setpoints) >= answered
    assert kinds.index("Enable") < setpoints[0] < setpoints[-1] < len(kinds) - 1 - kinds[::-1].index("Disable")
    assert max(s.encoder_counts for s in drive.sensors_sent) == pytest.approx(5000, abs=50)
    assert drive.sensors_sent[-1].state == 0  # DISABLED after the controlled stop
    assert len(read_csv(run.record)["tick"]) == summary["telemetry_rows"] == answered


def test_harness_measures_a_pause_of_its_own_and_the_daemon_sees_the_link_lost(tmp_path):
    """The drive thread sleeps 1.5 link timeouts mid-move without being asked to (as a loaded
    machine would pause it): it measures that pause, and the daemon ends with link lost (20) —
    the case :func:`run_scenario` runs again."""
    def pause(drive, frames):
        if drive.run_tick == MOVING:
            time.sleep(1.5 * LINK_TIMEOUT)
        return frames

    with HostileDrive(on_frames=pause) as drive:
        run = run_daemon(drive, tmp_path, timeout=HANG_TIMEOUT)
    assert drive.max_pause >= 1.5 * LINK_TIMEOUT
    assert run.code == ExitCode.LINK_LOST and "link lost" in run.summary["exit_reason"], run.stderr[-1500:]
