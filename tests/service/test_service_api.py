"""The API under hostile input and slow readers: JSON-RPC errors, bounds, drop-and-count, and it stays up."""

from __future__ import annotations

import json
import socket
import time

import pytest
from service_host import held_connections

from rasidctl.service import rpc
from rasidctl.service.server import MAX_CLIENTS, OVERFLOW_READ_TIMEOUT


BAD_LINES = [
    (b"\xff\xfe garbage\n", rpc.PARSE_ERROR, "not UTF-8"),
    (b"{not json\n", rpc.PARSE_ERROR, "parse error"),
    (b'{"jsonrpc": "2.0", "id": 1, "method": "status", "params": {"x": NaN}}\n', rpc.PARSE_ERROR, "not a finite"),
    (b"[1, 2]\n", rpc.INVALID_REQUEST, "batches"),
    (b'"status"\n', rpc.INVALID_REQUEST, "JSON object"),
    (b'{"jsonrpc": "1.0", "id": 1, "method": "status"}\n', rpc.INVALID_REQUEST, '"jsonrpc" must be "2.0"'),
    (b'{"jsonrpc": "2.0", "id": 1, "method": 5}\n', rpc.INVALID_REQUEST, "method must be"),
    (b'{"jsonrpc": "2.0", "id": {"a": 1}, "method": "status"}\n', rpc.INVALID_REQUEST, "id must be"),
    (b'{"jsonrpc": "2.0", "id": 1, "method": "launch"}\n', rpc.METHOD_NOT_FOUND, "method not found"),
    (b'{"jsonrpc": "2.0", "id": 1, "method": "status", "params": [1]}\n', rpc.INVALID_PARAMS, "by-name"),
    (b'{"jsonrpc": "2.0", "id": 1, "method": "status", "params": {"verbose": true}}\n', rpc.INVALID_PARAMS,
     "unknown parameter"),
    (b'{"jsonrpc": "2.0", "id": 1, "method": "history", "params": {"job": "one"}}\n', rpc.INVALID_PARAMS,
     "job must be int"),
    (b'{"jsonrpc": "2.0", "id": 1, "method": "history", "params": {"job": 99}}\n', rpc.NOT_FOUND, "no job 99"),
    (b'{"jsonrpc": "2.0", "id": 1, "method": "subscribe", "params": {"telemetry_hz": 7}}\n', rpc.INVALID_PARAMS,
     "telemetry_hz must be one of"),
    (b"[" * 10000 + b"]" * 10000 + b"\n", rpc.PARSE_ERROR, "parse error"),
]


def test_every_bad_request_gets_a_json_rpc_error_and_the_service_stays_up(service):
    s = service()
    for line, code, phrase in BAD_LINES:
        answers = s.raw(line)
        assert len(answers) == 1, line[:60]
        error = answers[0]["error"]
        assert error["code"] == code and phrase in error["message"], (line[:60], error)
    # a notification (no id) is not answered, even when it fails
    assert s.raw(b'{"jsonrpc": "2.0", "method": "launch"}\n') == []
    # several requests on one connection are answered in order
    answers = s.raw(b'{"jsonrpc":"2.0","id":"a","method":"status"}\n{"jsonrpc":"2.0","id":"b","method":"history"}\n')
    assert [a["id"] for a in answers] == ["a", "b"] and "result" in answers[1]
    assert s.call("status")["state"] == "idle"


def test_an_oversized_line_is_refused_and_its_connection_closed(service):
    s = service()
    answers = s.raw(b'{"jsonrpc": "2.0", "id": 1, "method": "status", "params": {"x": "' + b"x" * 200_000 + b'"}}\n')
    assert len(answers) == 1 and answers[0]["error"]["code"] == rpc.INVALID_REQUEST
    assert "longer than" in answers[0]["error"]["message"]
    assert s.call("status")["state"] == "idle"


def test_connections_beyond_the_bound_are_refused_and_a_job_still_runs(service):
    s = service()
    with held_connections(s.socket, 300) as held:
        time.sleep(OVERFLOW_READ_TIMEOUT + 1.0)  # the first 64 beyond the bound may still send estop / status
        refused = 0
        for sock in held:
            sock.settimeout(0.01)
            try:
                data = sock.recv(4096)
            except (socket.timeout, BlockingIOError):
                continue
            if data and json.loads(data.splitlines()[0])["error"]["code"] == rpc.REFUSED:
                refused += 1
        assert refused == 300 - MAX_CLIENTS
    # the bound held with 300 sockets open, and the slots come back when they close
    time.sleep(0.3)
    job = s.call("queue", cycles=1)["job"]
    assert s.wait_job(job)["state"] == "done"


def test_a_subscriber_that_never_reads_loses_messages_counted_and_never_stalls_the_job(service):
    s = service()
    stalled = s.client()
    stalled.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    stalled.call("subscribe", telemetry_hz=1000)
    # from here on nobody reads this socket
    job = s.call("queue", cycles=3)["job"]
    record = s.wait_job(job, timeout=120)
    assert record["state"] == "done" and record["exit_code"] == 0
    subscribers = s.call("status")["subscribers"]
    assert len(subscribers) == 1 and subscribers[0]["dropped"] > 0 and subscribers[0]["sent"] > 0
    summary = s.call("history", job=job)["jobs"][0]["summary"]
    assert summary["missed_ticks"] == 0
    stalled.close()


def test_subscribe_streams_decimated_telemetry_and_the_job_events(service):
    s = service()
    watcher = s.client(timeout=30)
    assert watcher.call("subscribe", telemetry_hz=100)["subscribed"] is True
    job = s.call("queue", cycles=1)["job"]
    ticks, events = [], []
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        message = watcher.notification()
        if message["method"] == "telemetry":
            ticks.append(message["params"])
        else:
            events.append(message["params"])
            if message["params"].get("kind") == "job" and message["params"].get("state") == "done":
                break
    watcher.close()
    assert events[0] == {"kind": "job", "job": job, "state": "queued"}
    assert {"kind": "job", "job": job, "state": "running"} in events
    phases = [e["phase"] for e in events if e["kind"] == "phase"]
    assert phases[:3] == ["settle", "run", "hold"]
    assert len(ticks) > 100 and all(t["tick"] % 10 == 0 for t in ticks) and all(t["job"] == job for t in ticks)
    assert max(abs(t["tip_error_mm"]) for t in ticks) < 5.0 and {"force", "x_d", "x2", "phase"} <= set(ticks[0])


@pytest.mark.parametrize("hz", [1000])
def test_watch_draws_at_10_hz_and_leaves_cleanly(service, hz):
    import subprocess
    import sys

    s = service()
    job = s.call("queue", cycles=2)["job"]
    done = subprocess.run([sys.executable, "-m", "rasidctl", "watch", "--socket", s.socket, "--hz", str(hz),
                           "--for", "1.5"], capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    frames = done.stdout.strip().splitlines()
    assert 5 <= len(frames) <= 17  # one view per 0.1 s for 1.5 s (fewer only if this machine starves it)
    assert any("tip error" in frame and "phase" in frame for frame in frames)
    s.wait_job(job)


def test_a_job_that_learns_sends_each_update_as_an_event(service):
    s = service()
    watcher = s.client(timeout=30)
    watcher.call("subscribe", telemetry_hz=10)
    job = s.call("queue", cycles=3, controller="lqr", config={"control": {"learning": {"enabled": True}}})["job"]
    learned = []
    deadline = time.monotonic() + 90
    while time.monotonic() < deadline:
        params = watcher.notification()["params"]
        if params.get("kind") == "learning":
            learned.append(params)
        if params.get("kind") == "job" and params.get("job") == job and params.get("state") in ("done", "failed"):
            break
    watcher.close()
    # one per cycle: after cycles 1 and 2, and the last one's after the run (for the next job of the move)
    assert [(e["job"], e["cycle"], e["state"]) for e in learned] == [(job, c, "learning") for c in (1, 2, 3)]
    assert all(abs(e["correction_N"]) <= 20.0 for e in learned)
    summary = s.wait_job(job)
    assert [u["theta_N"] for u in summary["summary"]["learning"]["updates"]] == [e["correction_N"] for e in learned]


def test_the_service_carries_a_moves_learning_from_job_to_job_and_a_replay_starts_where_the_job_did(service):
    import subprocess
    import sys

    s = service()
    learn = {"control": {"learning": {"enabled": True}}}
    first = s.wait_job(s.call("queue", cycles=2, controller="lqr", config=learn)["job"])["summary"]["learning"]
    assert first["started_from"] is None and first["learned"]["cycles"] == 2  # both cycles measured (the last after)
    kept = s.call("status")["learned"]
    assert kept == [{"controller": "lqr", "trajectory": "55mm", **first["learned"]}]
    second_job = s.wait_job(s.call("queue", cycles=2, controller="lqr", config=learn)["job"])
    second = second_job["summary"]["learning"]
    assert second["started_from"] == first["learned"] and second["learned"]["cycles"] == 4
    other = s.wait_job(s.call("queue", cycles=2, controller="ff", config=learn)["job"])["summary"]["learning"]
    assert other["started_from"] is None  # another law: from the model
    unlearned = s.wait_job(s.call("queue", cycles=2, controller="lqr")["job"])["summary"]
    assert "learning" not in unlearned and len(s.call("status")["learned"]) == 2
    frames = second_job["record"].rsplit(".", 1)[0] + ".frames"
    done = subprocess.run([sys.executable, "-m", "rasidctl", "replay", frames, "--json"], capture_output=True,
                          text=True, timeout=120)
    assert done.returncode == 0, done.stderr[-2000:]
    replayed = json.loads(done.stdout)
    assert replayed["setpoints_compared"] > 1500 and replayed["setpoints_differing"] == 0
