"""What a review of the service found, each pinned: faults at a job's start are never cleared by it,
an estop at any stage ends the job with 21, the event loop never plans a move, a full house still
answers estop, the latch survives a restart, and the configuration is the one that was validated."""

from __future__ import annotations

import socket
import threading
import time

import pytest
from service_host import held_connections, until

from rasidctl.service.client import ServiceRefused
from rasidctl.service.jobs import Job
from rasidctl.service.rpc import FAULT_LATCHED, INVALID_REQUEST, REFUSED
from rasidctl.service.service import MAX_HISTORY, MAX_QUEUED, MotionService

REALTIME = ["--clock", "realtime"]


def test_an_estop_while_a_job_is_being_built_ends_it_with_21_before_anything_moves(service):
    s = service()
    with s.client() as client:
        job = client.call("queue", cycles=20)["job"]  # its build takes a while in the worker
        assert client.call("estop")["sent"] is True
    record = s.wait_job(job)
    assert record["state"] == "failed" and record["exit_code"] == 21, record
    assert s.events("enabled") == []
    status = s.call("status")
    assert status["state"] == "fault" and "estop" in status["latched_fault"]


def test_an_estop_in_the_settle_phase_ends_the_job_with_21_and_latches(service, tmp_path):
    slow = tmp_path / "slow.yaml"
    slow.write_text("runtime:\n  settle: 3.0\n")
    s = service(["--config", str(slow)])
    job = s.call("queue", cycles=1)["job"]
    s.wait_phase("settle")
    s.call("estop")
    record = s.wait_job(job)
    assert record["state"] == "failed" and record["exit_code"] == 21
    assert "cleared_faults" not in (s.call("history", job=job)["jobs"][0]["summary"] or {})
    assert s.call("status")["state"] == "fault"


def test_a_drive_fault_is_latched_and_never_cleared_by_a_jobs_start(service):
    # the drive latches OVERCURRENT by itself, 0.3 s after it starts ticking, while idle
    s = service(REALTIME + ["--sim-fault", "fault:at=0.3,code=OVERCURRENT"])
    until(lambda: s.call("status")["state"] == "fault")
    with pytest.raises(ServiceRefused) as refused:
        s.call("queue", cycles=1)
    assert refused.value.rpc_code == FAULT_LATCHED and "OVERCURRENT" in str(refused.value)
    assert s.events("enabled") == [] and s.call("status")["drive"]["state"] == "FAULT"
    # only clear_fault clears it, and then a job runs
    assert "OVERCURRENT" in s.call("clear_fault")["cleared"]
    job = s.call("queue", cycles=1)["job"]
    record = s.wait_job(job)
    assert record["state"] == "done", record


def test_checking_a_long_job_never_blocks_the_event_loop(service):
    s = service()
    answer = {}

    def submit():
        with s.client(timeout=120) as client:
            answer["job"] = client.call("queue", cycles=60)["job"]

    worker = threading.Thread(target=submit)
    worker.start()
    seen_checking = until(lambda: s.call("status")["checking"] == 1 or "job" in answer)
    # status (and so estop) is answered while the worker plans the 60 cycles
    assert seen_checking is True and "job" not in answer
    worker.join(120)
    assert s.call("stop", job=answer["job"])["state"] in ("cancelled", "stopping")
    assert s.wait_job(answer["job"], timeout=120)["exit_code"] in (0, None)


def test_a_job_longer_than_the_bound_is_refused(service):
    s = service()
    with pytest.raises(ServiceRefused, match="queue it as several jobs"):
        s.call("queue", cycles=200)


def test_a_law_with_other_pd_gains_runs_on_the_emulator_set_up_for_them(service):
    s = service()
    job = s.call("queue", cycles=1, controller="pd")["job"]
    record = s.wait_job(job)
    assert record["state"] == "done" and record["exit_code"] == 0, record
    assert s.call("status")["drive"]["connects"] == 2  # the emulated drive restarted with the law's gains


def test_estop_and_status_are_answered_when_every_connection_is_taken(service):
    s = service()
    with held_connections(s.socket, 32):
        time.sleep(0.3)
        assert s.call("status")["state"] == "idle"
        assert s.call("estop")["sent"] is True
        with pytest.raises(ServiceRefused) as refused:
            s.call("history")
        assert refused.value.rpc_code == REFUSED and "connections already" in str(refused.value)


def test_the_latch_survives_a_restart_until_clear_fault(service):
    s = service()
    s.call("estop")
    assert s.stop() == 0
    again = service()
    status = again.call("status")
    assert status["state"] == "fault" and "estop request" in status["latched_fault"]
    with pytest.raises(ServiceRefused):
        again.call("queue", cycles=1)
    again.call("clear_fault")
    assert not (again.records / "latched-fault").exists()
    assert again.call("status")["state"] == "idle"


def test_a_restart_mid_job_replays_neither_the_job_nor_the_queue(service):
    s = service()
    running = s.call("queue", cycles=20)["job"]
    s.in_background("queue", cycles=1)  # queued, or still being checked, when the service stops
    s.wait_phase("run", job=running)
    assert s.stop() == 0
    assert [e["job"] for e in s.events("run end")] == [running]
    again = service()
    time.sleep(1.5)
    assert again.call("history")["jobs"] == [] and again.events("enabled") == []
    assert again.call("status")["state"] == "idle"


def test_a_client_that_disconnects_while_its_job_moves_does_not_stop_it(service):
    s = service()
    client = s.client()
    job = client.call("queue", cycles=3)["job"]
    s.wait_phase("run")
    client.close()  # gone in the middle of the move
    record = s.wait_job(job)
    assert record["state"] == "done" and record["exit_reason"] == "trajectory complete"


def test_jobs_use_the_configuration_that_was_validated_not_the_file_as_it_is_now(service, tmp_path):
    path = tmp_path / "c.yaml"
    path.write_text("runtime:\n  settle: 0.3\n")
    s = service(["--config", str(path)])
    path.write_text("plant:\n  m1: -8\n")  # a bad edit after the start changes nothing until reload
    job = s.call("queue", cycles=1)["job"]
    assert s.wait_job(job)["state"] == "done"
    with pytest.raises(ServiceRefused, match="plant.m1"):
        s.call("reload")
    job = s.call("queue", cycles=1)["job"]
    assert s.wait_job(job)["state"] == "done"


def test_realtime_settings_cannot_come_from_a_job(service):
    s = service()
    with pytest.raises(ServiceRefused, match="runtime.realtime is the service's own"):
        s.call("queue", cycles=1, config={"runtime": {"realtime": {"sched_priority": 99}}})


def test_more_api_refusals(service):
    s = service(["--api-idle-timeout", "1"])
    answers = s.raw(b'{"jsonrpc": "2.0", "id": 1, "method": "status", "extra": 1}\n')
    assert answers[0]["error"]["code"] == INVALID_REQUEST and "unknown member" in answers[0]["error"]["message"]
    # too many subscribers
    subscribers = [s.client() for _ in range(17)]
    try:
        for client in subscribers[:16]:
            client.call("subscribe", telemetry_hz=10)
        with pytest.raises(ServiceRefused, match="16 subscribers already"):
            subscribers[16].call("subscribe", telemetry_hz=10)
    finally:
        for client in subscribers:
            client.close()
    # a full queue: a long job runs, 16 wait (or are being checked), the 17th is refused. The 16 are
    # sent at once, each from its own thread: a check may wait for the running job (the worker runs
    # below it), but the refusal counts the checks under way and needs no worker.
    s.call("queue", cycles=40)
    s.wait_phase("settle")
    waiting = [s.in_background("queue", cycles=1) for _ in range(MAX_QUEUED)]
    until(lambda: len(s.call("status")["queue"]) + s.call("status")["checking"] == MAX_QUEUED, timeout=120)
    with pytest.raises(ServiceRefused, match="jobs are waiting already"):
        s.call("queue", cycles=1)
    s.call("estop")
    for pending in waiting:  # each was queued (then cancelled by the latch) or refused by it
        outcome = pending.result()
        assert isinstance(outcome, dict) or "fault latched" in str(outcome), outcome
    # a silent connection is closed after the idle timeout (1 s here; the default is 300 s)
    silent = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    silent.settimeout(120)
    silent.connect(s.socket)
    started = time.monotonic()
    assert silent.recv(100) == b""
    assert 1.0 <= time.monotonic() - started < 120
    silent.close()


def test_the_history_forgets_finished_jobs_first_and_keeps_the_waiting_ones(tmp_path):
    service = MotionService(None, str(tmp_path / "nodrive"), None, None)
    waiting = Job(1, {}, "vsc", "55mm", 1.0)
    service.jobs[1] = waiting
    for job_id in range(2, MAX_HISTORY + 10):
        service.jobs[job_id] = Job(job_id, {}, "vsc", "55mm", 1.0, state="done")
    service._forget_old_jobs()
    assert len(service.jobs) == MAX_HISTORY and 1 in service.jobs and 2 not in service.jobs


def test_clear_fault_after_an_idle_estop_clears_the_drives_estop_and_a_job_then_runs(service):
    s = service()
    s.call("estop")  # the idle drive latches ESTOP (its state is then unknown to the service until it ticks)
    cleared = s.call("clear_fault")
    assert cleared["cleared"] == "estop request" and cleared["drive_state"] == "DISABLED"
    job = s.call("queue", cycles=1)["job"]
    record = s.wait_job(job)
    assert record["state"] == "done", record
