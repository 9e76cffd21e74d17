"""The one job runner: planned before anything connects, refused with its exit code, run to its outcome."""

from __future__ import annotations

import dataclasses
import io
import json
import math
import os

import pytest

from rasidctl.errors import ExitCode, RasidctlError
from rasidctl.output.plain import print_json
from rasidctl.runtime.connection import Emulated
from rasidctl.runtime.job import (SUMMARY_KEYS, Execution, RunHooks, execute, open_recording, plan_job,
                                  summary_defaults, unstarted)
from drive_doubles import ACK


class SilentNotifier:
    """No systemd here: what a run notifies, kept."""

    def __init__(self):
        self.lines = []

    def ready(self, status=""):
        self.lines.append(("ready", status))

    def status(self, text):
        self.lines.append(("status", text))

    def watchdog(self):
        pass

    def stopping(self, status=None):
        self.lines.append(("stopping", status))

    def barrier(self):
        self.lines.append(("barrier", None))


def test_plan_job_designs_the_law_and_checks_the_whole_motion_before_anything_connects(default_config):
    planned = plan_job(default_config, "55mm", "vsc", cycles=1)
    assert planned.law.name == "vsc" and planned.trajectory_text == "55mm" and planned.cycles == 1
    assert planned.report is not None and planned.motion is not None
    assert planned.metadata()["controller"] == "vsc" and planned.metadata()["trajectory"] == "55mm"


def test_plan_job_refuses_a_move_longer_than_a_job_may_take_with_exit_2(default_config):
    with pytest.raises(RasidctlError) as refused:
        plan_job(default_config, "55mm", "vsc", cycles=10, max_duration=1.0)
    assert refused.value.code == ExitCode.USAGE and "queue it as several jobs" in str(refused.value)


def test_plan_job_refuses_zero_cycles_and_a_drive_whose_constants_differ(default_config):
    with pytest.raises(RasidctlError) as cycles:
        plan_job(default_config, "55mm", "vsc", cycles=0)
    assert cycles.value.code == ExitCode.USAGE
    other_gains = dataclasses.replace(ACK, kp_n_per_m=ACK.kp_n_per_m * 2)
    with pytest.raises(RasidctlError) as drive:
        plan_job(default_config, "55mm", "vsc", cycles=1, drive=other_gains)
    assert drive.value.code == ExitCode.INCOMPATIBLE and "kp" in str(drive.value)


def test_plan_job_with_the_embedded_emulator_gives_it_its_link_timeout(default_config):
    planned = plan_job(default_config, "55mm", "vsc", cycles=1, embedded=True)
    assert planned.config != default_config  # with_embedded_link_timeout's
    assert plan_job(default_config, "55mm", "vsc", cycles=1).config == default_config


def test_summary_defaults_has_every_documented_key_and_no_nan():
    summary = summary_defaults({"tip_mse_mm2": math.nan, "exit_code": 0})
    assert all(key in summary for key in SUMMARY_KEYS)
    assert summary["tip_mse_mm2"] is None and summary["faults"] == [] and summary["exit_reason"] == "unknown"


def test_a_job_that_never_started_has_the_documented_summary_and_its_extra_keys():
    outcome = unstarted(ExitCode.DRIVE_FAULT, "estop: before the start; nothing moved", {"job": 7})
    assert outcome.code == ExitCode.DRIVE_FAULT and outcome.record is None
    assert outcome.summary["job"] == 7 and outcome.summary["exit_code"] == ExitCode.DRIVE_FAULT
    assert all(key in outcome.summary for key in SUMMARY_KEYS)


def test_open_recording_claims_a_new_name_in_the_directory_and_refuses_to_overwrite(default_config, tmp_path):
    planned = plan_job(default_config, "55mm", "vsc", cycles=1)
    first = open_recording(planned, record_dir=str(tmp_path), stamp="same")
    first.recorder.close()
    assert first.json_path.parent == tmp_path and first.json_fd is not None
    with pytest.raises(RasidctlError) as taken:
        open_recording(planned, record=str(first.recorder.path))
    assert taken.value.code == ExitCode.USAGE
    assert open_recording(planned) is None


def test_execute_runs_a_planned_job_on_the_emulator_and_writes_its_summary_beside_the_recording(
        default_config, tmp_path):
    planned = plan_job(default_config, "55mm", "vsc", cycles=1, embedded=True)
    recording = open_recording(planned, record_dir=str(tmp_path), stamp="job")
    notifier = SilentNotifier()
    outcome = execute(planned, Emulated(clock="lockstep"), recording,
                      RunHooks(notifier=notifier, handle_signals=False))
    assert outcome.code == ExitCode.OK, outcome.summary["exit_reason"]
    assert outcome.summary["exit_reason"] == "trajectory complete"
    assert outcome.summary["scored_on"] == "emulator ground truth" and outcome.summary["sim_profile"] == "ideal"
    text = recording.json_path.read_text()
    printed = io.StringIO()
    print_json(outcome.summary, printed)
    assert text == printed.getvalue()  # the file holds what --json prints, byte for byte
    written = json.loads(text)
    assert written["ticks"] == outcome.summary["ticks"] > 1500 and written["record"] == outcome.record
    assert notifier.lines[-2] == ("stopping", "exit: trajectory complete (code 0)")
    assert notifier.lines[-1] == ("barrier", None)


def test_a_stop_requested_before_the_start_ends_the_run_with_exit_0_and_nothing_enabled(default_config):
    import asyncio

    planned = plan_job(default_config, "55mm", "vsc", cycles=1, embedded=True)
    execution = Execution(planned, Emulated(clock="lockstep"), None,
                          RunHooks(notifier=SilentNotifier(), handle_signals=False), extra={"job": 3})

    async def stopped_at_once():
        task = asyncio.ensure_future(execution.run())
        await asyncio.sleep(0)  # the run has begun its start
        execution.request_stop("stop request")
        return await task

    outcome = asyncio.run(stopped_at_once())
    assert outcome.code == ExitCode.OK and not execution.enable_sent
    assert "nothing moved" in outcome.summary["exit_reason"] and outcome.summary["job"] == 3


def test_a_run_that_cannot_be_built_closes_its_recording_and_writes_why_into_its_summary(
        default_config, tmp_path, monkeypatch):
    import rasidctl.runtime.daemon as daemon_module

    def broken(*args, **kwargs):
        raise RuntimeError("a bug in the daemon's construction")

    monkeypatch.setattr(daemon_module, "Daemon", broken)
    planned = plan_job(default_config, "55mm", "vsc", cycles=1, embedded=True)
    recording = open_recording(planned, record_dir=str(tmp_path), stamp="broken")
    fd = recording.json_fd
    with pytest.raises(RuntimeError):
        Execution(planned, Emulated(clock="lockstep"), recording, RunHooks(handle_signals=False), extra={"job": 4})
    assert recording.json_fd is None
    with pytest.raises(OSError):
        os.fstat(fd)  # the summary file's descriptor is closed, not leaked
    written = json.loads(recording.json_path.read_text())
    assert written["exit_code"] == ExitCode.INTERNAL and written["job"] == 4
    assert "a bug in the daemon's construction" in written["exit_reason"]
    assert all(key in written for key in SUMMARY_KEYS)


def test_a_summary_that_cannot_be_completed_still_ends_the_run_with_its_files_closed(
        default_config, tmp_path, monkeypatch):
    import rasidctl.runtime.job as job_module

    planned = plan_job(default_config, "55mm", "vsc", cycles=1, embedded=True)
    recording = open_recording(planned, record_dir=str(tmp_path), stamp="summary")
    calls = []

    def failing_log(log, summary):
        calls.append(summary["exit_reason"])
        if len(calls) == 1:
            raise ValueError("the log line failed")

    monkeypatch.setattr(job_module, "log_run_end", failing_log)
    outcome = execute(planned, Emulated(clock="lockstep"), recording,
                      RunHooks(notifier=SilentNotifier(), handle_signals=False))
    assert outcome.code == ExitCode.INTERNAL and "the log line failed" in outcome.summary["exit_reason"]
    assert recording.json_fd is None
    written = json.loads(recording.json_path.read_text())  # written once, by the completed run's summary
    assert written["exit_reason"] == "trajectory complete" and written["ticks"] > 1500


def test_a_stop_asked_for_between_two_runs_stops_the_next_before_it_enables_the_drive(default_config):
    from rasidctl.runtime import stop_requests

    planned = plan_job(default_config, "10mm", "lqr", cycles=1, embedded=True)
    stop_requests.note("SIGTERM")
    try:
        outcome = execute(planned, Emulated(clock="lockstep"), None, RunHooks(notifier=SilentNotifier()))
    finally:
        stop_requests.clear()
    assert outcome.code == ExitCode.OK
    assert outcome.summary["exit_reason"] == "signal: SIGTERM before the drive was enabled; nothing moved"
