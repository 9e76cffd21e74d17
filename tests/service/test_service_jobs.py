"""The service's jobs and its safety invariants, on a real ``rasidctl serve`` with the lockstep emulator."""

from __future__ import annotations

import json
import os
import stat
import subprocess
import sys
import time

import pytest

from rasidctl.service.client import Client, ServiceRefused
from rasidctl.service.rpc import FAULT_LATCHED, REFUSED

RASIDCTL = [sys.executable, "-m", "rasidctl"]


def _client_run(service, *flags, timeout=120):
    return subprocess.run(RASIDCTL + ["run", "--socket", service.socket, "--json", *flags],
                          capture_output=True, text=True, timeout=timeout, stdin=subprocess.DEVNULL)


def test_a_job_through_the_service_prints_the_summary_and_exit_code_of_a_standalone_run_and_replays_exactly(service):
    s = service()
    done = _client_run(s, "--cycles", "1")
    assert done.returncode == 0, done.stderr
    summary = json.loads(done.stdout)
    assert summary["exit_reason"] == "trajectory complete" and summary["exit_code"] == 0
    assert summary["ticks"] > 1500 and summary["missed_ticks"] == 0 and summary["peak_force_N"] < 100
    # the same recording, frame log and summary file as run --record-dir
    record = summary["record"]
    assert record.startswith(str(s.records)) and os.path.exists(record.replace(".csv", ".frames"))
    assert json.loads(open(record.replace(".csv", ".json")).read())["ticks"] == summary["ticks"]
    replay = subprocess.run(RASIDCTL + ["replay", record, "--json"], capture_output=True, text=True, timeout=120)
    assert replay.returncode == 0, replay.stderr
    replayed = json.loads(replay.stdout)
    assert replayed["max_setpoint_diff_um"] == 0.0
    # no ground truth on a drive: the job is scored on the estimate, exactly as replay scores its frames
    assert summary["scored_on"] == "estimate" and summary["scored_ticks"] == replayed["scored_ticks"]
    assert summary["tip_mse_mm2"] == replayed["tip_mse_mm2"] and 0 < summary["max_tip_error_mm"] < 1.0
    # one canonical final line per job, with its cause and code
    ends = s.events("run end")
    assert len(ends) == 1 and ends[0]["exit_code"] == 0 and ends[0]["cause"] == "trajectory complete"
    # every line the run logs carries the job's id (bound in structlog's context, not passed by hand)
    lines = [json.loads(line) for line in s.stderr().splitlines() if line.startswith("{")]
    events = [line["event"] for line in lines]
    during = lines[events.index("job queued") + 1:events.index("run end") + 1]
    assert "enabled" in [line["event"] for line in during]
    assert {line.get("job") for line in during} == {summary["job"]}


def test_nothing_moves_without_a_run_request(service):
    s = service()
    deadline = time.monotonic() + 10  # an idle lockstep drive ticks every 2 s (it waits for answers)
    while s.call("status")["drive"]["state"] is None and time.monotonic() < deadline:
        time.sleep(0.1)
    time.sleep(1.0)
    status = s.call("status")
    assert status["state"] == "idle" and status["job"] is None and status["queue"] == []
    assert status["drive"]["state"] == "DISABLED" and status["tick"] is None
    assert s.call("history")["jobs"] == []
    assert s.events("enabled") == []


def test_one_job_moves_at_a_time_queued_jobs_wait_and_run_is_refused_while_busy(service):
    s = service()
    first = s.call("queue", cycles=1)["job"]
    second = s.call("queue", cycles=1)["job"]
    with pytest.raises(ServiceRefused) as refused:
        s.call("run", cycles=1)
    assert refused.value.rpc_code == REFUSED and "use queue" in str(refused.value)
    a, b = s.wait_job(first), s.wait_job(second)
    assert a["state"] == b["state"] == "done"
    assert b["started"] >= a["ended"]
    assert [e["job"] for e in s.events("run end")] == [first, second]


def test_stop_is_the_controlled_stop_with_exit_0_and_latches_nothing(service):
    s = service()
    job = s.call("queue", cycles=3)["job"]
    s.wait_phase("run", job=job)
    assert s.call("stop")["state"] == "stopping"
    record = s.wait_job(job)
    assert record["state"] == "done" and record["exit_code"] == 0
    assert record["exit_reason"] == "stopped by stop request"
    assert s.call("status")["latched_fault"] is None


def test_an_estop_latches_until_clear_fault_ends_what_waits_and_nothing_starts_before(service):
    s = service()
    job = s.call("queue", cycles=3)["job"]
    behind = s.in_background("queue", cycles=1)
    s.wait_phase("run", job=job)
    assert s.call("estop")["sent"] is True
    record = s.wait_job(job)
    assert record["state"] == "failed" and record["exit_code"] == 21, record
    waiting = behind.result()
    if isinstance(waiting, ServiceRefused):  # its check ended after the latch: refused, never queued
        assert waiting.rpc_code == FAULT_LATCHED, waiting
    else:  # queued behind the job: the estop cancelled it
        assert s.call("history", job=waiting["job"])["jobs"][0]["state"] == "cancelled"
    status = s.call("status")
    assert status["state"] == "fault" and "estop" in status["latched_fault"]
    with pytest.raises(ServiceRefused) as refused:
        s.call("queue", cycles=1)
    assert refused.value.rpc_code == FAULT_LATCHED
    time.sleep(0.5)
    assert s.call("status")["job"] is None  # still nothing running: a latch is never cleared by itself
    assert [e["job"] for e in s.events("run end")] == [job]
    cleared = s.call("clear_fault")
    assert "estop" in cleared["cleared"] and cleared["drive_state"] == "DISABLED"
    again = s.call("queue", cycles=1)["job"]
    assert s.wait_job(again)["state"] == "done"


def test_a_trip_in_a_job_latches_a_fault(service):
    # the emulator's drive faults mid-move: the job fails with the daemon's code, the service latches
    s = service(["--sim-fault", "fault:at=1.2,code=OVERCURRENT"])
    job = s.call("queue", cycles=3)["job"]
    record = s.wait_job(job)
    assert record["state"] == "failed" and record["exit_code"] == 21
    assert s.call("status")["state"] == "fault"
    assert [e["exit_code"] for e in s.events("run end")] == [21]
    assert any(e["level"] == "error" for e in s.events("run end"))


def test_a_bad_job_is_refused_up_front_naming_the_cause_and_nothing_is_queued(service):
    s = service()
    cases = [
        ({"trajectory": "999mm"}, "travel"),
        ({"controller": "magic"}, "controller must be one of"),
        ({"cycles": 0}, "cycles must be 1 to"),
        ({"cycles": "3"}, "cycles must be int"),
        ({"config": {"plant": {"m1": -8}}}, "plant.m1: expected a number > 0"),
        ({"colour": "red"}, "unknown parameter 'colour'"),
        ({"trajectory": "/nonexistent.csv"}, "nonexistent"),
    ]
    for params, phrase in cases:
        with pytest.raises(ServiceRefused) as refused:
            s.call("queue", **params)
        assert phrase in str(refused.value), (params, str(refused.value))
    assert s.call("history")["jobs"] == [] and s.call("status")["state"] == "idle"


def test_reload_is_validated_and_refused_during_a_job(service, tmp_path):
    s = service()
    bad = tmp_path / "bad.yaml"
    bad.write_text("plant:\n  m1: -1\n")
    with pytest.raises(ServiceRefused, match="plant.m1"):
        s.call("reload", config=str(bad))
    good = tmp_path / "good.yaml"
    good.write_text("runtime:\n  settle: 0.2\n")
    assert s.call("reload", config=str(good))["reloaded"] == str(good)
    job = s.call("queue", cycles=1)["job"]
    with pytest.raises(ServiceRefused, match="between jobs"):
        s.call("reload")
    assert s.wait_job(job)["state"] == "done"


def test_the_socket_is_0660_and_a_second_service_on_it_is_refused(service):
    s = service()
    assert stat.S_IMODE(os.stat(s.socket).st_mode) == 0o660
    second = subprocess.run(RASIDCTL + ["serve", "--emulator", "--socket", s.socket], capture_output=True,
                            text=True, timeout=60)
    assert second.returncode == 2 and "another service answers on it" in second.stderr
    assert s.call("status")["state"] == "idle"


def test_sigterm_mid_job_stops_the_job_and_the_service_exits_0(service):
    s = service()
    job = s.call("queue", cycles=3)["job"]
    s.wait_phase("run")
    assert s.stop() == 0
    ends = s.events("run end")
    assert [e["job"] for e in ends] == [job] and ends[0]["exit_code"] == 0
    assert "SIGTERM" in ends[0]["cause"]
    assert not os.path.exists(s.socket)


def test_clients_without_a_service_exit_14_with_one_line(tmp_path, capsys):
    from rasidctl.cli import main

    for command in (["status"], ["history"], ["stop"], ["estop"], ["clear-fault"], ["watch", "--for", "1"],
                    ["run", "--cycles", "1"]):
        code = main(command + ["--socket", str(tmp_path / "none.sock")])
        err = capsys.readouterr().err
        assert code == 14, (command, err)
        lines = err.strip().splitlines()
        assert len(lines) == 1 and "no service on" in lines[0] and "Traceback" not in err


def test_run_with_socket_refuses_the_standalone_only_flags(service):
    s = service()
    done = _client_run(s, "--device", "/dev/null")
    assert done.returncode == 2 and "--device applies to a standalone run" in done.stderr
    assert s.call("history")["jobs"] == []


def test_status_and_history_cli_print_and_json(service):
    s = service()
    job = s.call("queue", cycles=1)["job"]
    s.wait_job(job)
    text = subprocess.run(RASIDCTL + ["history", "--socket", s.socket], capture_output=True, text=True, timeout=60)
    assert text.returncode == 0 and f"job    {job}  done" in text.stdout
    data = subprocess.run(RASIDCTL + ["status", "--socket", s.socket, "--json"], capture_output=True, text=True,
                          timeout=60)
    status = json.loads(data.stdout)
    assert status["api"] == "1.2" and status["state"] == "idle" and status["tick"]["phase"] in ("hold", "done")
    with Client(s.socket) as client:
        one = client.call("history", job=job)["jobs"][0]
    assert one["summary"]["ticks"] > 1500


def test_a_job_recorded_as_mcap_is_one_file_beside_its_summary_and_replays_exactly(service):
    s = service(["--record-format", "mcap"])
    first = s.call("queue", cycles=1)["job"]
    second = s.call("queue", cycles=1, record_format="csv")["job"]  # a job's own choice wins
    for job in (first, second):
        assert s.wait_job(job)["state"] == "done"
    records = [s.call("history", job=job)["jobs"][0]["summary"]["record"] for job in (first, second)]
    assert records[0].endswith(".mcap") and records[1].endswith(".csv")
    assert not os.path.exists(records[0].replace(".mcap", ".frames"))
    summary = json.loads(open(records[0].replace(".mcap", ".json")).read())
    assert summary["telemetry"]["frame_log"]["path"] == records[0] and summary["telemetry"]["lost_rows"] == 0
    replay = subprocess.run(RASIDCTL + ["replay", records[0], "--json"], capture_output=True, text=True, timeout=120)
    assert replay.returncode == 0 and json.loads(replay.stdout)["setpoints_differing"] == 0, replay.stderr
    with pytest.raises(ServiceRefused, match="record_format must be one of csv, mcap"):
        s.call("queue", record_format="bag")


def test_a_job_without_a_controller_runs_the_configurations_control_law_and_its_own_layer_may_change_it(
        service, tmp_path):
    config = tmp_path / "commissioned.yaml"
    config.write_text("control:\n  law: lqr\n")
    s = service(["--config", str(config)])
    plain = s.wait_job(s.call("queue", cycles=1)["job"])
    layered = s.wait_job(s.call("queue", cycles=1, config={"control": {"law": "ff"}})["job"])
    named = s.wait_job(s.call("queue", cycles=1, controller="pd")["job"])
    assert [job["controller"] for job in (plain, layered, named)] == ["lqr", "ff", "pd"]
    assert plain["state"] == layered["state"] == named["state"] == "done"
