"""The daemon under systemd's notification protocol, against the emulator over a real pty.

Each test binds a real AF_UNIX datagram socket (a path, or an abstract
``@name``), starts ``rasidctl run`` as a subprocess with ``NOTIFY_SOCKET``
and ``WATCHDOG_USEC`` set, as systemd would, and checks the sequence it
receives: STATUS at each step, READY=1 only once the drive is enabled and
holding, WATCHDOG=1 at half the watchdog period while the loop is healthy
and never after a trip, STOPPING=1 before the exit, BARRIER=1 last.
"""

from __future__ import annotations

import json
import os
import signal
import statistics
import subprocess
import sys
import time
import uuid

import pytest
from notify_listener import Listener

from rasidctl.errors import ExitCode

LOCKSTEP = ("--clock", "lockstep")
#: Watchdog period given to the daemon [µs]; pings are due every half of it.
WATCHDOG_USEC = 600_000  # half of it (300 ms) between pings: a VM freeze of up to 300 ms still passes


@pytest.fixture
def listener(tmp_path):
    made = []

    def make(kind: str = "path") -> Listener:
        address = str(tmp_path / "notify") if kind == "path" else f"@rasidctl-hil-{uuid.uuid4().hex}"
        made.append(Listener(address))
        return made[-1]

    yield make
    for item in made:
        item.sock.close()


def run_notified(listener: Listener, *args, watchdog_usec=WATCHDOG_USEC, timeout=180):
    env = {**os.environ, "NOTIFY_SOCKET": listener.address, "WATCHDOG_USEC": str(watchdog_usec)}
    proc = subprocess.run([sys.executable, "-m", "rasidctl", "run", "--json", *args], env=env,
                          capture_output=True, text=True, timeout=timeout, stdin=subprocess.DEVNULL)
    listener.close()
    return proc


def test_a_complete_run_reports_status_ready_watchdog_and_stopping_in_order(listener):
    notify = listener("path")
    proc = run_notified(notify, *LOCKSTEP, "--cycles", "20")  # ~2.5 s wall in lockstep: 8 or more pings
    assert proc.returncode == 0, proc.stderr[-2000:]
    tags = notify.tags()
    handshake = notify.index(lambda t: t.startswith("STATUS=handshake with /dev/pts/"))
    enabling = notify.index(lambda t: t.startswith("STATUS=enabling the drive RASIDSIM"))
    ready = notify.index(lambda t: t == "READY")
    run = notify.index(lambda t: t.startswith("STATUS=phase run"))
    hold = notify.index(lambda t: t.startswith("STATUS=phase hold"))
    stopping = notify.index(lambda t: t == "STOPPING")
    assert handshake < enabling < ready < run < hold < stopping
    assert tags.count("READY") == 1 and tags.count("STOPPING") == 1
    assert tags[ready + 1] == "STATUS=phase settle: enabled, holding at the start position"  # same datagram
    assert tags[-1] == "STATUS=exit: trajectory complete (code 0)"
    assert notify.messages[-1][1] == {"BARRIER": "1"}  # sd_notify_barrier: the exit line is not lost
    # pings only between READY and STOPPING, at half the watchdog period
    pings = [i for i, t in enumerate(tags) if t == "WATCHDOG"]
    assert pings and ready < pings[0] and pings[-1] < stopping
    times = [t for t, fields in notify.messages if "WATCHDOG" in fields]
    ready_time = next(t for t, fields in notify.messages if "READY" in fields)
    stop_time = next(t for t, fields in notify.messages if "STOPPING" in fields)
    half = WATCHDOG_USEC / 2e6
    gaps = [b - a for a, b in zip(times, times[1:])]
    assert len(gaps) >= 4, (times, stop_time - ready_time)
    assert statistics.median(gaps) == pytest.approx(half, rel=0.25)
    assert min(gaps) > 0.8 * half  # rate-limited, although the timer runs every 5 ms
    assert max(gaps + [times[0] - ready_time, stop_time - times[-1]]) < 2 * half  # systemd would not kill it
    assert len(times) >= int((stop_time - ready_time) / half) - 1


def test_the_abstract_namespace_socket_gets_the_same_protocol(listener):
    notify = listener("abstract")
    proc = run_notified(notify, *LOCKSTEP, "--cycles", "1")
    assert proc.returncode == 0, proc.stderr[-2000:]
    tags = notify.tags()
    assert "READY" in tags and "STOPPING" in tags and "WATCHDOG" in tags
    assert '"notify": "' + notify.address + '"' in proc.stderr  # the start-up log names the socket


def test_after_a_drive_fault_no_watchdog_ping_follows_and_stopping_names_the_trip(listener):
    notify = listener("path")
    proc = run_notified(notify, *LOCKSTEP, "--cycles", "2", "--sim-fault", "fault:at=0.7,code=OVERCURRENT")
    assert proc.returncode == ExitCode.DRIVE_FAULT, proc.stderr[-2000:]
    tags = notify.tags()
    ready = notify.index(lambda t: t == "READY")
    stopping = notify.index(lambda t: t == "STOPPING")
    assert ready < stopping
    assert "OVERCURRENT" in tags[stopping + 1]  # STOPPING=1 carries the cause
    assert "WATCHDOG" in tags[ready:stopping]  # it was pinging while healthy
    assert "WATCHDOG" not in tags[stopping:]
    assert tags[-1].startswith("STATUS=exit: drive fault: OVERCURRENT") and tags[-1].endswith("(code 21)")


def test_a_monitor_trip_stops_the_pings_at_the_trip(listener, tmp_path):
    config = tmp_path / "limits.yaml"
    # a base heavier than the model: the plan passes, the force saturates in the run
    config.write_text("runtime:\n  saturation_limit: 0.005\n  tip_error_limit: 0.05\n  base_error_limit: 0.01\n")
    notify = listener("path")
    proc = run_notified(notify, *LOCKSTEP, "--cycles", "1", "--config", str(config), "--true", "m1=20")
    assert proc.returncode == ExitCode.SATURATION, proc.stderr[-2000:]
    tags = notify.tags()
    stopping = notify.index(lambda t: t == "STOPPING")
    assert tags[stopping + 1].startswith("STATUS=phase stopping: force saturation: force at the 100 N limit")
    assert "WATCHDOG" not in tags[stopping:]
    assert tags.count("READY") == 1


def test_a_bad_start_never_reports_ready_and_says_why(listener):
    notify = listener("path")
    proc = run_notified(notify, "--device", "/dev/does-not-exist")
    assert proc.returncode == ExitCode.DEVICE
    tags = notify.tags()
    assert "READY" not in tags and "WATCHDOG" not in tags
    assert tags == ["STATUS=connecting to /dev/does-not-exist", "STOPPING",
                    "STATUS=exit: device: /dev/does-not-exist: no such device (code 10)"]


def test_sigterm_mid_move_reports_stopping_at_once_and_exits_0(listener, tmp_path):
    notify = listener("path")
    record = tmp_path / "run.csv"
    env = {**os.environ, "NOTIFY_SOCKET": notify.address, "WATCHDOG_USEC": str(WATCHDOG_USEC)}
    proc = subprocess.Popen([sys.executable, "-m", "rasidctl", "run", "--json", *LOCKSTEP, "--cycles", "40",
                             "--record", str(record)], env=env, stdin=subprocess.DEVNULL,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and "STATUS=phase run: following the trajectory" not in notify.tags():
        time.sleep(0.02)
    signalled = time.monotonic()
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    notify.close()
    assert proc.returncode == 0, err[-2000:]
    stop_time = next(t for t, fields in notify.messages if "STOPPING" in fields)
    assert stop_time - signalled < 1.0  # systemd sees "deactivating" while the stop is controlled
    tags = notify.tags()
    stopping = notify.index(lambda t: t == "STOPPING")
    assert tags[stopping + 1] == "STATUS=phase stopping: SIGTERM"
    assert "WATCHDOG" not in tags[stopping:]
    assert tags[-1] == "STATUS=exit: stopped by SIGTERM (code 0)"


def test_without_notify_socket_the_daemon_runs_as_before(daemon):
    code, _, err = daemon("--cycles", "1", *LOCKSTEP, env={"NOTIFY_SOCKET": ""})
    assert code == 0, err[-2000:]
    assert "systemd notify" not in err


# ------------------------------------------------------- real-time hardening

def _realtime_config(tmp_path, text):
    path = tmp_path / "realtime.yaml"
    path.write_text("runtime:\n  realtime:\n" + text)
    return str(path)


def test_real_time_measures_not_permitted_are_warned_and_the_run_completes(tmp_path):
    config = _realtime_config(tmp_path, "    sched_priority: 50\n    lock_memory: true\n")
    command = [sys.executable, "-m", "rasidctl", "run", "--json", *LOCKSTEP, "--cycles", "1", "--config", config]
    if os.geteuid() == 0:  # an unprivileged process: without the two capabilities root would use
        command = ["setpriv", "--bounding-set=-sys_nice,-ipc_lock", "--inh-caps=-sys_nice,-ipc_lock", "--", *command]
    proc = subprocess.run(command, capture_output=True, text=True, timeout=180, stdin=subprocess.DEVNULL)
    assert proc.returncode == 0, proc.stderr[-2000:]
    summary = json.loads(proc.stdout)
    assert summary["exit_reason"] == "trajectory complete"
    realtime = summary["realtime"]
    assert realtime["applied"] == [] and realtime["scheduling"] == "SCHED_OTHER"
    fifo, memory = realtime["refused"]
    assert fifo.startswith("SCHED_FIFO priority 50 not permitted") and memory.startswith("memory locking not permitted")
    warnings = [json.loads(line) for line in proc.stderr.splitlines() if '"realtime not applied"' in line]
    assert [w["detail"] for w in warnings] == [fifo, memory] and {w["level"] for w in warnings} == {"warning"}
    assert "Traceback" not in proc.stderr


def test_cpu_affinity_is_applied_and_reported_at_start(daemon, tmp_path):
    config = _realtime_config(tmp_path, "    cpu_affinity: [0]\n")
    code, summary, err = daemon("--cycles", "1", *LOCKSTEP, "--config", config)
    assert code == 0, err[-2000:]
    assert summary["realtime"]["applied"] == ["CPU affinity [0] for the control thread"]
    assert summary["realtime"]["cpus"] == [0]
    start = json.loads(next(line for line in err.splitlines() if '"event": "realtime"' in line))
    assert start["cpus"] == [0] and start["applied"] == summary["realtime"]["applied"]
