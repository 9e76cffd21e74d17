"""The service under systemd's notification protocol (a real AF_UNIX datagram socket), its restarts,
and Ctrl-C in its clients."""

from __future__ import annotations

import json
import signal
import subprocess
import threading
import time

from service_host import RASIDCTL
from notify_listener import Listener

WATCHDOG_USEC = 600_000


def test_ready_once_listening_watchdog_while_idle_and_in_a_job_and_no_job_ever_says_ready_or_stopping(service,
                                                                                                      tmp_path):
    notify = Listener(str(tmp_path / "notify"))
    s = service(env={"NOTIFY_SOCKET": notify.address, "WATCHDOG_USEC": str(WATCHDOG_USEC)})
    time.sleep(1.0)
    job = s.call("queue", cycles=2)["job"]
    assert s.wait_job(job)["state"] == "done"
    time.sleep(0.5)
    assert s.stop() == 0
    notify.close()
    tags = notify.tags()
    assert tags.count("READY") == 1 and tags.count("STOPPING") == 1  # the service's own, at SIGTERM
    assert tags[-1] == "STATUS=exit: service stopped"
    ready = tags.index("READY")
    assert tags.index("STOPPING") > max(i for i, t in enumerate(tags) if t.startswith(f"STATUS=job {job}: "))
    assert any(t.startswith("STATUS=idle, drive RASIDSIM connected") for t in tags[:ready + 1])
    assert any(t.startswith(f"STATUS=job {job}: phase run") for t in tags)
    # pings all along: between READY and the first job status, during the job, after it
    pings = [at for at, fields in notify.messages if "WATCHDOG" in fields]
    assert len(pings) >= 5
    gaps = [b - a for a, b in zip(pings, pings[1:])]
    assert max(gaps) < WATCHDOG_USEC / 1e6, gaps


def test_ctrl_c_in_run_socket_is_the_jobs_controlled_stop_and_ctrl_c_in_watch_leaves_cleanly(service):
    s = service()
    client = subprocess.Popen(RASIDCTL + ["run", "--socket", s.socket, "--cycles", "20", "--json"],
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    s.wait_phase("run")
    watch = subprocess.Popen(RASIDCTL + ["watch", "--socket", s.socket], stdout=subprocess.PIPE,
                             stderr=subprocess.PIPE, text=True)
    first = watch.stdout.readline()  # watch is up and drawing (its imports take a while on a busy machine)
    drawn: list = []
    reader = threading.Thread(target=lambda: drawn.extend(watch.stdout), daemon=True)
    reader.start()  # watch's pipe is read all along, as a terminal would
    client.send_signal(signal.SIGINT)
    out, err = client.communicate(timeout=60)
    assert client.returncode == 0, err
    summary = json.loads(out)
    assert summary["exit_reason"] == "stopped by stop request" and summary["exit_code"] == 0
    watch.send_signal(signal.SIGINT)
    assert watch.wait(timeout=30) == 0
    reader.join(10)
    problems = watch.stderr.read()
    assert "Traceback" not in problems
    assert "tip error" in first and "phase" in first and len(drawn) > 0


def _children(pid: int) -> list[int]:
    """The live (not zombie) children of ``pid``."""
    import os

    out = []
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                fields = open(f"/proc/{entry}/stat").read().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[1]) == pid and fields[0] != "Z":
                out.append(int(entry))
    return out


def _alive(pid: int) -> bool:
    try:
        return open(f"/proc/{pid}/stat").read().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def test_a_killed_service_takes_its_job_checker_and_its_resource_tracker_along(service):
    from service_host import until

    s = service()
    s.call("queue", cycles=1)  # the checker has run (it starts with the service, is surely up now)
    helpers = until(lambda: [p for p in _children(s.proc.pid)
                             if "multiprocessing" in open(f"/proc/{p}/cmdline").read()], timeout=60)
    assert any("spawn_main" in open(f"/proc/{p}/cmdline").read() for p in helpers)
    s.proc.kill()  # SIGKILL: its pool can tell the worker nothing
    s.proc.wait(30)
    until(lambda: not any(_alive(p) for p in helpers), timeout=30)
